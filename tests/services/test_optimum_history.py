"""The optimum carries the descent that found z*: cost never increasing, ending at z*, bounded (no bus)."""

from __future__ import annotations

import itertools

import numpy as np

from app.bus.schemas import MAX_OPTIMUM_HISTORY
from app.optimiser import DescentResult
from app.services.optimiser import OptimumTracker, descent_history


def test_global_and_warm_optima_carry_their_descent() -> None:
    tracker = OptimumTracker("paper-exp1")
    solution = tracker.solve_global()
    optimum = solution.optimum
    assert optimum.feasible and optimum.z_star is not None and len(optimum.history) >= 2
    H = [it.H for it in optimum.history]
    assert all(b <= a for a, b in itertools.pairwise(H))  # Armijo: the cost never increases
    assert optimum.history[-1].z == optimum.z_star and H[-1] == optimum.H
    moved = np.eye(4)
    moved[:3, 3] = [0.002, 0.0, 0.0]
    warm = tracker.solve_moved(moved)
    assert warm is not None and warm.optimum.history and warm.optimum.history[-1].z == warm.optimum.z_star


def test_a_long_descent_is_thinned_keeping_its_ends() -> None:
    steps = 400
    descent = DescentResult(
        z0=np.zeros(2), H0=float(steps), z=np.zeros(2), H=0.0, iterations=steps, converged=True, stop_reason="",
        branch=None, wall_time_s=0.0, evaluations=steps,
        history_z=[[0.0, k / steps] for k in range(steps + 1)], history_H=[float(steps - k) for k in range(steps + 1)],
    )  # fmt: skip
    history = descent_history(descent)
    assert len(history) == MAX_OPTIMUM_HISTORY
    first, last = history[0], history[-1]
    assert (first.H, last.H, last.z) == (float(steps), 0.0, (0.0, 1.0))
