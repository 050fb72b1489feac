"""What the trainee touches, as pure functions: browser poses checked, the hand gizmo mapped onto the MTM,
needle moves cut into bounded nudges, jogs, and a rate limit. No viser, no bus.

The hand. The hand gizmo sits in the scene's world frame at the PSM tool tip: it is where the trainee
wants the *tool*. The simulated operator's hand (``needleguide/sim/hand``, ``SimHand.mtm_pose``) takes
an MTM tip pose in the MTM base frame. The gizmo is mapped there through the inverse of teleoperation,
which is eq. (18) itself (:meth:`~app.control.master_slave.MasterSlaveMapping.mtm_from_psm`):

    T_psmbase_tip    = T_world_psmbase^-1 T_world_gizmo
    T_mtmbase_mtmtip : p_m = R_c p_s / scale + p_c,   R_m = R_c R_s   (R_align = I, as app.sim.dvrk)

latched when the hand takes hold of the master (:meth:`HandCoupling.latch`) from the MTM's measured
pose and the PSM's measured tool pose, as :class:`~app.control.teleoperation.Teleoperation` latches
when it starts following. Teleoperation maps MTM motion incrementally with the same R_c and scale, so
moving the gizmo by d moves the MTM target by R_c d / scale and the commanded tool by d. The simulated
hand is a spring-damper about that target (:mod:`app.sim.operator`), so the guidance's pull displaces
the MTM, and the tool, from the gizmo: the gap between the gizmo and the tool is the pull.

The needle. The simulated tracker takes relative moves (``NeedleNudge``: translation added, rotation
about the needle's origin, world axes, each bounded by the schema). :func:`needle_step` turns "from
the pose last sent to the gizmo's pose" into one bounded nudge and the pose it reaches; a long drag
between two messages is sent over several.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydantic import ValidationError

from app.bus.schemas import MAX_NUDGE_ROTATION_RAD, MAX_NUDGE_TRANSLATION_M, NeedleNudge, Pose, SimHand
from app.control.master_slave import MasterSlaveMapping
from app.dashboard.errors import DashboardError
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import (
    Array,
    log_so3,
    make_transform,
    matrix_from_quaternion_xyzw,
    quaternion_xyzw_from_matrix,
    transform_inverse,
)
from app.sim.operator import HandParameters

__all__ = [
    "GRAB_TIMEOUT_S",
    "HAND_GRIPPER_RAD",
    "HAND_RATE_HZ",
    "HAND_REACH_S",
    "JOG_STEP_M",
    "MAX_HAND_FROM_RCM_M",
    "MAX_NEEDLE_OFFSET_M",
    "MAX_NEEDLE_TURN_RAD",
    "NEEDLE_RATE_HZ",
    "HandCoupling",
    "RateLimit",
    "browser_pose",
    "check_hand_reach",
    "check_needle_offset",
    "jogged",
    "needle_nudge",
    "needle_step",
    "pose_payload",
    "sim_hand",
    "wxyz_from_transform",
]

HAND_RATE_HZ = 30.0  # SimHand messages per second while dragging, at most (the brief's bound)
HAND_REACH_S = 0.1  # [s] each message's minimum-jerk reach: three periods at 30 Hz, smooth but prompt
HAND_GRIPPER_RAD = HandParameters().gripper_open_rad  # the gizmo's hand holds the gripper open (Accept judges)
MAX_HAND_FROM_RCM_M = 0.30  # [m] the gizmo within 30 cm of the RCM (the PSM's insertion is < 0.25 m)
NEEDLE_RATE_HZ = 10.0  # needle nudges per second, at most: the optimiser re-solves at <= 30 Hz
MAX_NEEDLE_OFFSET_M = 0.05  # [m] the needle gizmo within 5 cm of the scenario's start pose
MAX_NEEDLE_TURN_RAD = math.pi / 2  # [rad] and within a quarter turn of it
GRAB_TIMEOUT_S = 1.0  # [s] to hear the MTM's pose when the hand takes hold (the sim publishes at 1 kHz)
JOG_STEP_M = 0.001  # [m] one key press moves the tool 1 mm along one of its own axes
_QUATERNION_TOLERANCE = 1e-2  # |q| = 1 +- 1e-2 from a browser (three.js sends unit quaternions)


def browser_pose(position: ArrayLike, wxyz: ArrayLike) -> Array:
    """A gizmo's pose from a browser (viser's [w, x, y, z]) as a 4x4 transform; DashboardError if malformed.

    Refuses anything but 3 and 4 finite numbers and a quaternion of norm 1 +- 1e-2 (then normalised)."""
    try:
        p = np.asarray(position, dtype=float).reshape(-1)
        q = np.asarray(wxyz, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DashboardError(f"a gizmo pose must be numbers, got {position!r}, {wxyz!r}") from exc
    if p.shape != (3,) or q.shape != (4,):
        raise DashboardError(f"a gizmo pose needs 3 position and 4 quaternion values, got {p.size} and {q.size}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise DashboardError("a gizmo pose must be finite (no NaN or infinity)")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUATERNION_TOLERANCE:
        raise DashboardError(f"a gizmo orientation must be a unit quaternion (norm 1 +- 0.01), got norm {norm:.4g}")
    w, x, y, z = q / norm
    return make_transform(matrix_from_quaternion_xyzw([x, y, z, w]), p)


def wxyz_from_transform(T: ArrayLike) -> Array:
    """viser's quaternion order [w, x, y, z] of a transform (the bus uses [x, y, z, w])."""
    x, y, z, w = quaternion_xyzw_from_matrix(np.asarray(T, dtype=float)[:3, :3])
    return np.array([w, x, y, z])


def pose_payload(T: ArrayLike) -> Pose:
    """A 4x4 transform as the JSON :class:`~app.bus.schemas.Pose` (quaternion through app.kinematics.se3)."""
    T = np.asarray(T, dtype=float)
    q = quaternion_xyzw_from_matrix(T[:3, :3])
    return Pose(position_m=tuple(float(v) for v in T[:3, 3]), quaternion_xyzw=tuple(float(v) for v in q))  # type: ignore[arg-type]


def _schema_error(what: str, exc: ValidationError) -> DashboardError:
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or what
    return DashboardError(f"{what} refused by its schema: {where}: {first['msg']}")


def check_hand_reach(T_world_gizmo: Array, rcm_world: ArrayLike, *, limit_m: float = MAX_HAND_FROM_RCM_M) -> None:
    """DashboardError if the hand gizmo is farther than ``limit_m`` from the RCM."""
    distance = float(np.linalg.norm(T_world_gizmo[:3, 3] - np.asarray(rcm_world, dtype=float)))
    if distance > limit_m:
        raise DashboardError(
            f"the hand gizmo is {distance * 100:.1f} cm from the RCM; it must stay within {limit_m * 100:.0f} cm"
        )


def check_needle_offset(
    T_world_needle: Array,
    T_world_needle_start: Array,
    *,
    limit_m: float = MAX_NEEDLE_OFFSET_M,
    limit_rad: float = MAX_NEEDLE_TURN_RAD,
) -> None:
    """DashboardError if the needle gizmo left the box around the scenario's start pose."""
    offset = float(np.linalg.norm(T_world_needle[:3, 3] - T_world_needle_start[:3, 3]))
    turn = float(np.linalg.norm(log_so3(T_world_needle[:3, :3] @ T_world_needle_start[:3, :3].T)))
    if offset > limit_m:
        raise DashboardError(
            f"the needle would be {offset * 1e3:.1f} mm from its start; at most {limit_m * 1e3:.0f} mm allowed"
        )
    if turn > limit_rad:
        raise DashboardError(
            f"the needle would be turned {math.degrees(turn):.0f} deg from its start; "
            f"at most {math.degrees(limit_rad):.0f} deg allowed"
        )


@dataclass(frozen=True)
class HandCoupling:
    """Eq. (18) latched when the hand took hold, and where the PSM base sits in the world."""

    mapping: MasterSlaveMapping
    T_world_psmbase: Array

    @classmethod
    def latch(
        cls,
        T_mtmbase_mtmtip: Array,
        T_world_tip: Array,
        T_world_psmbase: Array,
        scale: float,
        R_mtmbase_psmbase: Array | None = None,
    ) -> HandCoupling:
        """The MTM position now maps to the tool position now (both measured), through the registration
        ``R_mtmbase_psmbase`` (None: from the two orientations now; see :meth:`MasterSlaveMapping.latched`)."""
        T_psmbase_tip = transform_inverse(T_world_psmbase) @ T_world_tip
        mapping = MasterSlaveMapping.latched(T_mtmbase_mtmtip, T_psmbase_tip, scale, R_mtmbase_psmbase)
        return cls(mapping, T_world_psmbase.copy())

    def mtm_from_gizmo(self, T_world_gizmo: Array) -> Array:
        """The MTM tip pose (MTM base frame) that commands the tool to the gizmo."""
        return self.mapping.mtm_from_psm(transform_inverse(self.T_world_psmbase) @ T_world_gizmo)

    def gizmo_from_mtm(self, T_mtmbase_mtmtip: Array) -> Array:
        """The tool pose (world frame) an MTM tip pose commands: the round trip of :meth:`mtm_from_gizmo`."""
        return self.T_world_psmbase @ self.mapping.psm_from_mtm(T_mtmbase_mtmtip)


def sim_hand(
    T_mtmbase_mtmtip: Array,
    *,
    stamp: float | None = None,
    reach_duration_s: float = HAND_REACH_S,
    gripper_rad: float = HAND_GRIPPER_RAD,
) -> SimHand:
    """The ``sim/hand`` message that sends the hand to an MTM pose; DashboardError if the schema refuses it."""
    try:
        return SimHand(
            stamp=time.time() if stamp is None else stamp,
            mtm_pose=pose_payload(T_mtmbase_mtmtip),
            gripper_rad=gripper_rad,
            reach_duration_s=reach_duration_s,
        )
    except ValidationError as exc:
        raise _schema_error("sim/hand", exc) from exc


def needle_step(T_world_from: Array, T_world_to: Array) -> tuple[Array, Array, Array]:
    """(translation [m], rotation vector [rad], pose reached) of one nudge from ``T_world_from`` towards
    ``T_world_to``: each part clipped to the schema's bounds (a translation axis by axis)."""
    translation = np.clip(T_world_to[:3, 3] - T_world_from[:3, 3], -MAX_NUDGE_TRANSLATION_M, MAX_NUDGE_TRANSLATION_M)
    rotvec = log_so3(T_world_to[:3, :3] @ T_world_from[:3, :3].T)
    angle = float(np.linalg.norm(rotvec))
    if angle > MAX_NUDGE_ROTATION_RAD:
        rotvec = rotvec * (MAX_NUDGE_ROTATION_RAD / angle)
        angle = MAX_NUDGE_ROTATION_RAD
    R = axis_angle_matrix(rotvec / angle, angle) if angle > 0.0 else np.eye(3)
    reached = make_transform(R @ T_world_from[:3, :3], T_world_from[:3, 3] + translation)
    return translation, rotvec, reached


def needle_nudge(translation_m: ArrayLike, rotation_rad: ArrayLike, *, stamp: float | None = None) -> NeedleNudge:
    """The ``needle_nudge`` command; DashboardError if the schema refuses it (range, NaN)."""
    try:
        return NeedleNudge(
            stamp=time.time() if stamp is None else stamp,
            translation_m=tuple(float(v) for v in np.asarray(translation_m).reshape(3)),  # type: ignore[arg-type]
            rotation_rad=tuple(float(v) for v in np.asarray(rotation_rad).reshape(3)),  # type: ignore[arg-type]
        )
    except ValidationError as exc:
        raise _schema_error("needle_nudge", exc) from exc


def jogged(T_world: Array, axis: int, sign: float, *, step_m: float = JOG_STEP_M) -> Array:
    """``T_world`` moved by ``sign * step_m`` along its own axis ``axis`` (0 x, 1 y, 2 z)."""
    if axis not in (0, 1, 2):
        raise DashboardError(f"jog axis must be 0, 1 or 2, got {axis!r}")
    out = np.array(T_world, dtype=float)
    out[:3, 3] += float(np.sign(sign)) * step_m * out[:3, axis]
    return out


class RateLimit:
    """At most one event per ``period_s``: :meth:`ready` says whether one may go now; :meth:`mark` records it."""

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be positive and finite, got {period_s!r}")
        self.period_s = period_s
        self._last_s = -math.inf

    def ready(self, now_s: float) -> bool:
        return now_s - self._last_s >= self.period_s

    def mark(self, now_s: float) -> None:
        self._last_s = now_s
