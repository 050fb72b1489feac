"""Projected gradient descent on the grasp box (eqs. 12-13).

z_{k+1} = P(z_k - gamma_k grad H(z_k)), P the projection onto the box. The step gamma_k starts from
a Barzilai-Borwein estimate and is halved until the Armijo condition
H(z_{k+1}) <= H(z_k) - c1 grad H . (z_k - z_{k+1}) holds, so the cost never increases and, since an
infeasible grasp costs +inf, the iterates never leave the feasible set. Stopping rule: the
projected gradient ||z - P(z - grad H)|| falls below ``grad_tol``, or an accepted step changes H
by less than ``cost_rtol`` relative or z by less than ``step_tol``, or no step of at least
``min_step`` decreases H; reaching ``max_iterations`` first is reported as not converged.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.cost import Branch, GraspCost
from app.kinematics.se3 import Array

__all__ = ["DescentOptions", "DescentResult", "projected_gradient_descent"]


@dataclass(frozen=True)
class DescentOptions:
    max_iterations: int = 200
    grad_tol: float = 1e-6
    cost_rtol: float = 1e-12
    step_tol: float = 1e-10
    armijo_c1: float = 1e-4
    initial_step: float = 1e-3
    min_step: float = 1e-14
    max_step: float = 10.0


@dataclass
class DescentResult:
    z0: Array
    H0: float
    z: Array
    H: float
    iterations: int
    converged: bool
    stop_reason: str
    branch: Branch | None
    wall_time_s: float
    evaluations: int
    history_z: list[list[float]] = field(default_factory=list)
    history_H: list[float] = field(default_factory=list)

    @property
    def time_per_step_s(self) -> float:
        return self.wall_time_s / max(self.iterations, 1)


def projected_gradient_descent(cost: GraspCost, z0: ArrayLike, options: DescentOptions | None = None) -> DescentResult:
    """Descend H from z0; a z0 whose cost is +inf returns at once with ``converged`` False."""
    opt = options or DescentOptions()
    start = time.perf_counter()
    lo, hi = cost.manifold.lower, cost.manifold.upper
    z = cost.manifold.check(np.asarray(z0, dtype=float).reshape(2))
    batch = cost.evaluate(z, grad=True)
    evaluations = 1
    H0 = H = float(batch.H[0])
    result = DescentResult(z.copy(), H0, z.copy(), H, 0, False, "", batch.branch(0), 0.0, 1, [z.tolist()], [H])
    if not np.isfinite(H):
        result.stop_reason = f"initial grasp is infeasible: {batch.reason(0)}"
        result.wall_time_s = time.perf_counter() - start
        return result
    assert batch.grad is not None
    g = batch.grad[0]
    gamma = opt.initial_step / max(float(np.linalg.norm(g)), 1e-12) * 100.0
    gamma = float(np.clip(gamma, opt.min_step, opt.max_step))
    stop = f"reached {opt.max_iterations} iterations"
    converged = False
    steps = 0
    while steps < opt.max_iterations:
        if np.linalg.norm(z - np.clip(z - g, lo, hi)) < opt.grad_tol:
            stop, converged = "projected gradient below tolerance", True
            break
        accepted = False
        while gamma >= opt.min_step:
            z_new = np.clip(z - gamma * g, lo, hi)
            new = cost.evaluate(z_new, grad=True)
            evaluations += 1
            H_new = float(new.H[0])
            if np.isfinite(H_new) and H_new <= H - opt.armijo_c1 * float(g @ (z - z_new)):
                accepted = True
                break
            gamma *= 0.5
        if not accepted:
            stop, converged = "no step decreases the cost", True
            break
        assert new.grad is not None
        steps += 1
        g_new = new.grad[0]
        s, yv = z_new - z, g_new - g
        dH = H - H_new
        z, H, g, result.branch = z_new, H_new, g_new, new.branch(0)
        result.history_z.append(z.tolist())
        result.history_H.append(H)
        if dH <= opt.cost_rtol * max(1.0, abs(H)) or np.linalg.norm(s) <= opt.step_tol:
            stop, converged = "step or cost change below tolerance", True
            break
        sy = float(s @ yv)
        gamma = float(s @ s) / sy if sy > 0 else gamma * 2.0
        gamma = float(np.clip(gamma, opt.min_step, opt.max_step))
    result.z, result.H = z, H
    result.iterations, result.converged, result.stop_reason = steps, converged, stop
    result.evaluations = evaluations
    result.wall_time_s = time.perf_counter() - start
    return result
