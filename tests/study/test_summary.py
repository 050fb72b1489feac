"""The study's summary: Wilson intervals, rates on oracle-solvable stitches, H against the grid's best."""

from __future__ import annotations

import pytest

from app.study.summary import summarise, wilson_interval


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [(0, 10, 0.0, 0.27754), (5, 10, 0.23659, 0.76341), (1, 100, 0.00177, 0.05449), (10, 10, 0.72246, 1.0)],
)
def test_wilson_interval_matches_the_published_values(k: int, n: int, lo: float, hi: float) -> None:
    interval = wilson_interval(k, n)
    assert interval is not None
    assert interval == pytest.approx((lo, hi), abs=1e-5)


def test_no_trials_no_interval() -> None:
    assert wilson_interval(0, 0) is None


def _row(strategy: str, needed: bool, H: float | None, speed: float | None, t: float | None) -> dict:
    return {
        "strategy": strategy, "z": [0.3, 0.0], "H": H, "regrasp_needed": needed, "why": [],
        "peak_joint_speed_rad_s": speed, "min_limit_margin": 0.1, "planning_time_s": t,
    }  # fmt: skip


def test_summary_per_strategy() -> None:
    outcomes = [
        {"index": 0, "needle": "a", "oracle": {"solvable": True, "executions": 1, "plan_rejected": 0},
         "rows": [_row("surgeon_rule", True, 20.0, 3.0, None), _row("grid64", False, 10.0, 2.0, 0.5)]},
        {"index": 1, "needle": "b", "oracle": {"solvable": False, "executions": 3, "plan_rejected": 2},
         "rows": [_row("surgeon_rule", True, None, None, None), _row("grid64", True, None, None, 0.7)]},
    ]  # fmt: skip
    summary = summarise(outcomes)
    rule, grid = summary["strategies"]
    assert rule["strategy"] == "surgeon_rule" and rule["rate"] == 1.0 and rule["on_solvable"]["rate"] == 1.0
    assert grid["rate"] == 0.5 and grid["on_solvable"] == {
        "regrasps": 0,
        "stitches": 1,
        "rate": 0.0,
        "ci95": [0.0, pytest.approx(0.79345, abs=1e-5)],
    }
    assert rule["H_over_grid64"] == {"median": 2.0, "p95": 2.0, "stitches": 1}
    assert rule["planning_time_s"] == {"median": None, "p95": None}
    assert grid["planning_time_s"]["median"] == pytest.approx(0.6)
    assert rule["per_needle"]["b"]["rate"] == 1.0 and grid["per_needle"]["a"]["rate"] == 0.0
    assert summary["oracle"] == {
        "stitches": 2, "solvable": 1, "unsolvable": 1, "undecided": 0, "executions": 4, "plan_rejected": 2,
    }  # fmt: skip
