"""Would this grasp force a re-grasp? Judged by executing the stitch with CLIK (:mod:`app.sim.clik`).

A grasp needs a re-grasp when any of these holds:

* the planned stitch is infeasible (eq. 4 has no continuous IK branch inside the joint limits);
* the executed stitch clips a joint at its limit (the paper's saturation, experiment 1);
* a revolute joint exceeds the dVRK PSM's joint-speed maximum
  (:data:`app.sim.stitch_execution.DVRK_PSM_MAX_JOINT_SPEED`): the real arm would not follow;
* the needle leaves the planned path by more than :data:`MAX_PATH_DEVIATION_M`: the grasp point's
  error, bounded by the tool tip's position error plus d times its orientation error (d the grasp
  distance along the jaws; the run records the tip only).

No bus and no services: a study may call :func:`regrasp_needed` on thousands of grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.cost import Branch
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array
from app.sim.clik import ClikOptions
from app.sim.stitch_execution import DVRK_PSM_MAX_JOINT_SPEED, GraspExecution, execute_grasp

__all__ = ["MAX_PATH_DEVIATION_M", "RegraspVerdict", "execute_and_judge", "judge_execution", "regrasp_needed"]

MAX_PATH_DEVIATION_M = 0.001  # [m] needle (grasp point) tracking error beyond which the stitch has left its path


@dataclass(frozen=True)
class RegraspVerdict:
    """What executing the stitch from grasp z showed, and whether a re-grasp is needed (and why)."""

    z: Array  # (2,)
    feasible: bool  # the planned stitch (IK along it) stays inside the joint limits
    reason: str | None  # why the plan is infeasible (None if feasible)
    joint_limit_hit: bool | None  # None when the stitch could not even start
    peak_joint_speed_rad_s: float | None
    speed_limit_exceeded_joint: int | None  # 1-based joint faster than the dVRK maximum, else None
    max_tracking_error_m: float | None  # of the grasp point (bound), see the module docstring
    needed: bool
    why: tuple[str, ...]

    def as_dict(self) -> dict[str, object]:
        return {
            "z": [float(v) for v in self.z],
            "feasible": self.feasible,
            "reason": self.reason,
            "joint_limit_hit": self.joint_limit_hit,
            "peak_joint_speed_rad_s": self.peak_joint_speed_rad_s,
            "speed_limit_exceeded_joint": self.speed_limit_exceeded_joint,
            "max_tracking_error_m": self.max_tracking_error_m,
            "regrasp_needed": self.needed,
            "regrasp_why": list(self.why),
        }


def judge_execution(
    execution: GraspExecution,
    *,
    grasp_distance_m: float,
    max_deviation_m: float = MAX_PATH_DEVIATION_M,
    max_speed: ArrayLike | None = None,
) -> RegraspVerdict:
    """The verdict on one executed stitch (see the module docstring for the four rules); ``grasp_distance_m``
    the manifold's d."""
    plan, run = execution.plan, execution.run
    limit = np.asarray(DVRK_PSM_MAX_JOINT_SPEED if max_speed is None else max_speed, dtype=float)
    peak = np.max(np.abs(run.qdot), axis=0)
    ratio = np.where(run.limits.revolute, peak / limit, 0.0)
    fast = int(np.argmax(ratio)) + 1 if np.max(ratio) > 1.0 else None
    error = float(np.max(run.error_m + grasp_distance_m * run.error_rad))
    why = []
    if not plan.feasible:
        why.append(f"infeasible: {plan.reason}")
    if run.joint_limit_hit:
        why.append(f"joint limit hit (joints {run.saturated_joints} clipped)")
    if fast is not None:
        why.append(
            f"joint {fast} at {peak[fast - 1]:.2f} rad/s exceeds the dVRK PSM maximum {limit[fast - 1]:.2f} rad/s"
        )
    if error > max_deviation_m:
        why.append(f"the needle leaves the path by {error * 1e3:.2f} mm (> {max_deviation_m * 1e3:.1f} mm)")
    return RegraspVerdict(
        z=np.asarray(plan.z, dtype=float).copy(),
        feasible=plan.feasible,
        reason=plan.reason,
        joint_limit_hit=run.joint_limit_hit,
        peak_joint_speed_rad_s=run.peak_revolute_speed[0],
        speed_limit_exceeded_joint=fast,
        max_tracking_error_m=error,
        needed=bool(why),
        why=tuple(why),
    )


def execute_and_judge(
    problem: GraspProblem,
    z: ArrayLike,
    *,
    branch: Branch | None = None,
    options: ClikOptions | None = None,
    max_deviation_m: float = MAX_PATH_DEVIATION_M,
) -> tuple[RegraspVerdict, GraspExecution | None]:
    """:func:`regrasp_needed` with the executed stitch (None when it could not start)."""
    z_arr = np.asarray(z, dtype=float)
    plan = problem.cost.trajectory(z_arr, branch)
    if not np.all(np.isfinite(plan.q[0])):
        why = (f"infeasible: {plan.reason}",)
        return RegraspVerdict(z_arr.copy(), False, plan.reason, None, None, None, None, True, why), None
    execution = execute_grasp(problem, z_arr, branch=plan.branch, options=options)
    verdict = judge_execution(
        execution, grasp_distance_m=problem.manifold.grasp_distance_m, max_deviation_m=max_deviation_m
    )
    return verdict, execution


def regrasp_needed(
    problem: GraspProblem,
    z: ArrayLike,
    *,
    branch: Branch | None = None,
    options: ClikOptions | None = None,
    max_deviation_m: float = MAX_PATH_DEVIATION_M,
) -> RegraspVerdict:
    """Execute the stitch from grasp z (on ``branch``, default the one the robot would follow) and judge it:
    ``.needed`` says whether a re-grasp is needed, ``.why`` which rules it broke.

    A grasp whose stitch cannot even start (no IK solution at s = 0) needs a re-grasp without execution.
    z must lie in the problem's box of eq. (12) (:class:`app.errors.InvalidGraspError` otherwise)."""
    verdict, _ = execute_and_judge(problem, z, branch=branch, options=options, max_deviation_m=max_deviation_m)
    return verdict
