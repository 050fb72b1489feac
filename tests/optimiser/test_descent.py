"""Projected gradient descent: never increases the cost, stays in the box, stops at an optimum."""

from __future__ import annotations

import numpy as np
import pytest

from app.optimiser import DescentOptions, projected_gradient_descent


def _starts(problem, rng, count: int) -> np.ndarray:
    m = problem.manifold
    z = rng.uniform(m.lower, m.upper, size=(3000, 2))
    return z[problem.cost.evaluate(z).feasible][:count]


@pytest.mark.parametrize("scenario", ["exp1", "port"])
def test_cost_never_increases_and_iterates_stay_in_the_box(scenario: str, request, rng) -> None:
    problem = request.getfixturevalue(scenario)
    for z0 in _starts(problem, rng, 8):
        res = projected_gradient_descent(problem.cost, z0)
        H = np.array(res.history_H)
        assert np.all(np.diff(H) <= 1e-12 * np.abs(H[:-1]))
        z = np.array(res.history_z)
        assert np.all(z >= problem.manifold.lower - 1e-15) and np.all(z <= problem.manifold.upper + 1e-15)
        assert res.converged, res.stop_reason
        assert res.H <= res.H0


def test_zero_step_at_the_optimum(port, rng) -> None:
    z0 = _starts(port, rng, 1)[0]
    first = projected_gradient_descent(port.cost, z0)
    again = projected_gradient_descent(port.cost, first.z)
    assert again.iterations <= 2
    np.testing.assert_allclose(again.z, first.z, atol=1e-5)  # the stopping rule leaves z within ~1e-6
    assert pytest.approx(first.H, rel=1e-9) == again.H


def test_converges_to_a_stationary_point(port, rng) -> None:
    z0 = _starts(port, rng, 1)[0]
    res = projected_gradient_descent(port.cost, z0)
    g = port.cost.evaluate(res.z, grad=True).grad[0]
    projected = res.z - np.clip(res.z - g, port.manifold.lower, port.manifold.upper)
    assert np.linalg.norm(projected) < 1e-4 * max(1.0, np.linalg.norm(g))


def test_infeasible_start_returns_at_once_with_the_reason(exp1) -> None:
    res = projected_gradient_descent(exp1.cost, [0.15, 0.0])
    assert not res.converged
    assert res.iterations == 0
    assert "infeasible" in res.stop_reason and "joint" in res.stop_reason


def test_iteration_cap_is_reported_as_not_converged(port, rng) -> None:
    z0 = _starts(port, rng, 1)[0]
    res = projected_gradient_descent(port.cost, z0, DescentOptions(max_iterations=1, grad_tol=0.0))
    assert res.iterations == 1
    assert not res.converged
