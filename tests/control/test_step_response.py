"""Closed loop (plant + eqs. 20–21 at 1 kHz) against the analytic eq. (22) response."""

from __future__ import annotations

import math

import pytest

from app.control import InvalidGuidanceInput, run_step_response

CONTRACT = {"overshoot", "settling_time_s", "natural_frequency", "damping_ratio", "analytic"}
CONTRACT |= {"max_deviation_from_analytic", "t_s", "response"}


@pytest.fixture(scope="module", params=["x", "z", "rx", "rz"])
def exact(request: pytest.FixtureRequest) -> dict:
    return run_step_response(axis=request.param)


def test_exact_model_follows_eq22_within_one_percent(exact: dict) -> None:
    assert exact.keys() >= CONTRACT
    assert exact["max_deviation_from_analytic"] < 0.01
    assert exact["natural_frequency"] == pytest.approx(exact["analytic"]["natural_frequency"], rel=0.01)
    assert exact["damping_ratio"] == pytest.approx(exact["analytic"]["damping_ratio"], rel=0.01)
    assert exact["overshoot"] == pytest.approx(exact["analytic"]["overshoot"], abs=0.003)
    assert exact["settling_time_s"] == pytest.approx(exact["analytic"]["settling_time_s"], abs=0.01)
    assert exact["response"][0] == pytest.approx(exact["offset"], rel=1e-9)
    assert abs(exact["response"][-1]) < 1e-4 * abs(exact["offset"])
    assert len(exact["t_s"]) == len(exact["response"]) == 2001
    assert exact["max_cross_axis_error"] < 0.02  # decoupled: the other axes barely move


def test_analytic_numbers_are_table_i() -> None:
    analytic = run_step_response(axis="y", duration_s=0.1)["analytic"]
    assert analytic["damping_ratio"] == pytest.approx(0.816, abs=5e-4)
    assert analytic["natural_frequency"] == pytest.approx(8.165, abs=5e-4)
    assert analytic["overshoot"] == pytest.approx(math.exp(-math.pi * 0.8165 / math.sqrt(1 - 0.8165**2)), rel=1e-3)
    assert analytic["settling_time_envelope_s"] == pytest.approx(0.6, abs=1e-3)


def test_twenty_percent_model_error_departs_measurably() -> None:
    heavy = run_step_response(axis="x", model_error=0.2, gravity_error=False)
    assert 0.01 < heavy["max_deviation_from_analytic"] < 0.1
    # A 20 % heavier arm under the same torques: omega_n falls by about sqrt(1.2).
    assert heavy["natural_frequency"] == pytest.approx(8.165 / math.sqrt(1.2), rel=0.02)


def test_bad_arguments_raise_typed_errors() -> None:
    with pytest.raises(InvalidGuidanceInput, match="axis must be one of"):
        run_step_response(axis="w")
    with pytest.raises(InvalidGuidanceInput, match="offset"):
        run_step_response(axis="x", offset=float("nan"))
