"""Global search, cost map and warm restart."""

from __future__ import annotations

import numpy as np
import pytest

from app.grasp import GraspProblem
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import make_transform
from app.models.registry import list_scenarios
from app.optimiser import WarmOptimiser, compute_cost_map, global_optimise, projected_gradient_descent


def test_cost_map_layout_mask_and_reasons(port) -> None:
    cmap = compute_cost_map(port.cost, (12, 9))
    assert cmap.H.shape == (12, 9)
    i, j = 4, 7
    direct = port.cost.evaluate([cmap.n[i], cmap.alpha[j]])
    assert cmap.H[i, j] == pytest.approx(direct.H[0]) or (np.isinf(cmap.H[i, j]) and np.isinf(direct.H[0]))
    infeasible = np.argwhere(~cmap.feasible & cmap.in_range)
    assert len(infeasible) > 0 and np.any(cmap.feasible)
    for a, b in infeasible[:10]:
        assert "joint" in cmap.reason(a, b) or "unreachable" in cmap.reason(a, b)
    for a, b in np.argwhere(cmap.feasible)[:10]:
        assert cmap.reason(a, b) is None


def test_cost_map_spans_the_whole_needle_and_marks_cells_outside_the_usable_range(port) -> None:
    cmap = compute_cost_map(port.cost, (21, 5))
    assert cmap.n[0] == 0.0 and cmap.n[-1] == 1.0
    lo, hi = port.manifold.n_min, port.manifold.n_max
    outside = (cmap.n < lo - 1e-9) | (cmap.n > hi + 1e-9)
    assert np.array_equal(~cmap.in_range[:, 0], outside) and outside.sum() == 3 + 6  # n < 0.15 and n > 0.7
    assert not np.any(cmap.feasible[outside])
    for i in np.flatnonzero(outside):
        side = "swage" if cmap.n[i] < lo else "point"
        assert f"outside the usable grasp range n in [{lo:g}, {hi:g}]" in str(cmap.reason(i, 0))
        assert f"too close to the {side}" in str(cmap.reason(i, 0))


def test_global_minimum_beats_every_cell_of_a_fine_map(port) -> None:
    result = global_optimise(port.cost, grid=24)
    fine = compute_cost_map(port.cost, 64)
    assert result.best is not None
    for minimum in result.minima:  # never outside the usable range (the box of eq. 12)
        assert port.manifold.n_min <= minimum.z[0] <= port.manifold.n_max
    assert np.min(fine.H) + 1e-9 >= result.best.H
    H = [m.H for m in result.minima]
    assert sorted(H) == H
    z = np.array([m.z for m in result.minima])
    span = port.manifold.upper - port.manifold.lower
    for a in range(len(z)):
        for b in range(a + 1, len(z)):
            assert np.linalg.norm((z[a] - z[b]) / span) > 2e-2  # distinct minima


def test_global_search_reports_several_minima_when_they_exist(port) -> None:
    result = global_optimise(port.cost, grid=24)
    assert len(result.minima) >= 2


def test_warm_restart_follows_a_small_needle_move(port) -> None:
    cold = projected_gradient_descent(port.cost, port.z0 if np.isfinite(port.cost.value(port.z0)) else [0.1, -0.44])
    warm = WarmOptimiser(port.cost, cold.z)
    c = port.stitch.centre_world
    R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(5.0))
    T_delta = make_transform(R, c + np.array([0.002, 0.0, 0.0]) - R @ c)
    update = warm.update(port.stitch.moved(T_delta))
    assert update.warm
    assert update.result.converged
    fresh = projected_gradient_descent(port.cost.with_stitch(port.stitch.moved(T_delta)), cold.z)
    np.testing.assert_allclose(update.result.z, fresh.z, atol=1e-6)
    assert np.linalg.norm(update.result.z - cold.z) > 1e-4  # the optimum did move


@pytest.mark.parametrize("scenario", [s.name for s in list_scenarios() if not s.name.startswith("paper-")])
def test_on_every_realistic_scenario_the_optimum_lies_in_the_usable_range(scenario: str) -> None:
    problem = GraspProblem.from_name(scenario)
    assert problem.manifold.n_min > 0.0 and problem.manifold.n_max < 1.0  # a real needle's range
    result = global_optimise(problem.cost, grid=16)
    assert result.minima
    for minimum in result.minima:
        assert problem.manifold.n_min <= minimum.z[0] <= problem.manifold.n_max
