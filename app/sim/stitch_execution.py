"""Execute the post-grasp stitch of a grasp z with CLIK (see :mod:`app.sim.clik`), and the figures of the
training records: limit contact, the minimum joint-limit margin, the peak joint speed and a resampled trace."""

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

__all__ = [
    "DEFAULT_TRACE_SAMPLES",
    "DVRK_PSM_MAX_JOINT_SPEED",
    "GraspExecution",
    "StitchFigures",
    "execute_grasp",
    "stitch_figures",
]

DEFAULT_TRACE_SAMPLES = 101  # samples of the trace a stitch outcome carries (app.bus.schemas.MAX_TRACE_SAMPLES)
# [rad/s, rad/s, m/s, rad/s, rad/s, rad/s] The dVRK's own joint-speed maxima for the PSM, from its joint
# trajectory generator (jhu-dvrk/sawIntuitiveResearchKit, mtsIntuitiveResearchKitPSM.cpp, Init():
# VelocityMaximum 180 deg/s for yaw and pitch, 0.2 m/s for the insertion, 3 x 360 deg/s for roll and the
# wrist). A stitch whose CLIK needs a revolute joint faster than this is passing near a singularity (J^-1
# amplifies the tip's twist): the real arm would not follow. Joint 3 is prismatic and is not judged.
DVRK_PSM_MAX_JOINT_SPEED = np.array([np.pi, np.pi, 0.2, 6.0 * np.pi, 6.0 * np.pi, 6.0 * np.pi])


@dataclass(frozen=True)
class StitchFigures:
    """What the records keep of one executed stitch (joints numbered from 1, as in the DH tables).

    ``min_limit_margin``: min over the stitch and the joints of min(q - q-, q+ - q) / (q+ - q-), in [0, 0.5].
    ``peak_joint_speed_rad_s``: max over the stitch of |qdot| of the revolute joints [rad/s] (joint 3 is
    prismatic, in m/s, and is left out). ``near_singular_joint``: of the revolute joints whose peak exceeds its
    maximum (:data:`DVRK_PSM_MAX_JOINT_SPEED`), the one with the largest peak / maximum; None when none does,
    with its peak and maximum in ``near_singular_speed_rad_s`` and ``near_singular_limit_rad_s`` (else the
    joint nearest its maximum). The trace keeps ``samples`` instants evenly spread over the stitch
    (the first and the last included); its speeds are the largest |qdot| of each joint since the previous
    kept instant, so no peak falls between two samples."""

    joint_limit_hit: bool
    min_limit_margin: float
    min_limit_margin_joint: int
    peak_joint_speed_rad_s: float
    peak_joint_speed_joint: int
    near_singular_joint: int | None
    near_singular_speed_rad_s: float
    near_singular_limit_rad_s: float
    t_s: Array  # (K,)
    q: Array  # (K, 6)
    speed: Array  # (K, 6) >= 0
    lower: Array  # (6,)
    upper: Array  # (6,)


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


def stitch_figures(
    run: StitchExecution, *, samples: int = DEFAULT_TRACE_SAMPLES, max_speed: ArrayLike = DVRK_PSM_MAX_JOINT_SPEED
) -> StitchFigures:
    """The record figures and the resampled trace of one CLIK run (see :class:`StitchFigures`)."""
    if samples < 2:
        raise ValueError(f"samples must be at least 2, got {samples}")
    limit = np.asarray(max_speed, dtype=float)
    if limit.shape != (6,) or not np.all(np.isfinite(limit) & (limit > 0.0)):
        raise ValueError(f"max_speed must be 6 finite speeds > 0, got {limit.tolist()}")
    lo, hi = np.asarray(run.limits.lower, dtype=float), np.asarray(run.limits.upper, dtype=float)
    margin = np.clip(np.minimum(run.q - lo, hi - run.q) / (hi - lo), 0.0, 0.5)  # (T, 6)
    k_margin, j_margin = np.unravel_index(int(np.argmin(margin)), margin.shape)
    speed = np.abs(run.qdot)
    revolute = np.asarray(run.limits.revolute, dtype=bool)
    peak_per_joint = np.where(revolute, np.max(speed, axis=0), -1.0)
    j_speed = int(np.argmax(peak_per_joint))
    ratio = np.where(revolute, np.max(speed, axis=0) / limit, -1.0)
    j_fast = int(np.argmax(ratio))
    keep = np.unique(np.rint(np.linspace(0, len(run.t_s) - 1, min(samples, len(run.t_s)))).astype(int))
    envelope = np.empty((len(keep), 6))
    envelope[0] = speed[keep[0]]
    for i in range(1, len(keep)):
        envelope[i] = np.max(speed[keep[i - 1] + 1 : keep[i] + 1], axis=0)
    return StitchFigures(
        joint_limit_hit=run.joint_limit_hit,
        min_limit_margin=float(margin[k_margin, j_margin]),
        min_limit_margin_joint=int(j_margin) + 1,
        peak_joint_speed_rad_s=float(max(peak_per_joint[j_speed], 0.0)),
        peak_joint_speed_joint=j_speed + 1,
        near_singular_joint=j_fast + 1 if ratio[j_fast] > 1.0 else None,
        near_singular_speed_rad_s=float(max(peak_per_joint[j_fast], 0.0)),
        near_singular_limit_rad_s=float(limit[j_fast]),
        t_s=run.t_s[keep].copy(),
        q=run.q[keep].copy(),
        speed=envelope,
        lower=lo.copy(),
        upper=hi.copy(),
    )
