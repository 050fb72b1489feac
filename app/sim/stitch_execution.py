"""Execute the post-grasp stitch of a grasp z with CLIK (see :mod:`app.sim.clik`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.cost import Branch, GraspTrajectory
from app.grasp.manifold import R_JAW_FLIP
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, cross
from app.models.pinocchio_models import build_psm_model
from app.sim.clik import ClikOptions, StitchExecution, min_jerk, run_clik

__all__ = ["GraspExecution", "execute_grasp"]


@dataclass
class GraspExecution:
    plan: GraspTrajectory  # the planned joint path (IK along the stitch) and its branch
    run: StitchExecution  # what CLIK with saturation did

    def summary(self) -> dict[str, object]:
        return {
            "grasp": [float(v) for v in self.plan.z],
            "branch": self.plan.branch.as_dict(),
            "planned_feasible": self.plan.feasible,
            "planned_infeasible_reason": self.plan.reason,
            "H": None if not np.isfinite(self.plan.H) else self.plan.H,
            **self.run.summary(),
        }


def execute_grasp(
    problem: GraspProblem, z: ArrayLike, *, branch: Branch | None = None, options: ClikOptions | None = None
) -> GraspExecution:
    """Grasp at z (on ``branch``, default the one the robot would follow) and run the stitch."""
    z = np.asarray(z, dtype=float)
    plan = problem.cost.trajectory(z, branch)
    stitch = problem.stitch
    T_needle_tip = problem.manifold.T_needle_tip(z)
    if plan.branch.jaw_flipped:
        T_needle_tip[:3, :3] = T_needle_tip[:3, :3] @ R_JAW_FLIP

    def desired(t: Array) -> tuple[Array, Array]:
        s, ds = min_jerk(t, stitch.duration_s)
        T_bn = stitch.T_base_needle_at(s)
        T = T_bn @ T_needle_tip
        v_c, w = stitch.twist_base_at(s)
        v = v_c + cross(w, T[:, :3, 3] - T_bn[:, :3, 3])
        return T, np.concatenate((v, w), axis=-1) * ds[:, None]

    model = build_psm_model(problem.psm)
    run = run_clik(model, problem.limits, desired, plan.q[0], stitch.duration_s, options)
    return GraspExecution(plan, run)
