"""MTM -> PSM following as the dVRK teleoperation does it: scale, clutch, alignment, jaw from gripper.

Position is incremental. When following starts (alignment reached, or the clutch released) the MTM
tip position p_m0 and the PSM tool position p_s0 are latched; afterwards

    p_psm = p_s0 + scale R_c^T (p_mtm - p_m0),        R_psm = R_c^T R_mtm R_align^T

so the PSM moves by ``scale`` times the MTM's translation since following last started, and its
orientation is the MTM's through the mapping of eq. (18) (absolute, as on the dVRK). The latched pair
is the offset x_c of eq. (18): :meth:`Teleoperation.mapping` returns the :class:`MasterSlaveMapping`
with p_c = p_m0 - R_c p_s0 / scale, which maps any PSM pose (the optimal grasp) to the MTM pose that
would command it — the target the guidance must pull to.

Alignment. Following starts only when the orientation the MTM would command is within
``alignment_tolerance_rad`` of the PSM's measured orientation (the dVRK waits for the operator to
align the master; 10 degrees here); until then the PSM holds and the misalignment is reported.
Once following, orientation errors do not stop it (the PSM is driven to the MTM's orientation).

Clutch. While pressed the PSM holds the pose it had and the MTM moves freely; on release the
alignment check runs again and, once aligned, new references are latched, so the MTM travel made
while clutched does not move the PSM.

Jaw. A linear map of the MTM gripper angle, clipped to the PSM jaw limits (:class:`JawMap`).
Pure: no I/O, no clock; one :meth:`Teleoperation.update` per 1 kHz period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.control.errors import InvalidTeleoperationInput
from app.control.master_slave import MasterSlaveMapping
from app.kinematics.se3 import Array

__all__ = [
    "DEFAULT_ALIGNMENT_TOLERANCE_RAD",
    "JawMap",
    "Teleoperation",
    "TeleoperationCommand",
    "TeleoperationState",
    "rotation_angle",
]

# The dVRK console starts following once the master is within about 10 degrees of the tool.
DEFAULT_ALIGNMENT_TOLERANCE_RAD = math.radians(10.0)

# MTM gripper: about 0 (pinched) to 60 degrees (open) on the dVRK's calibrated gripper.
GRIPPER_CLOSED_RAD = 0.0
GRIPPER_OPEN_RAD = math.radians(60.0)
# PSM jaw: a pinched gripper commands the jaw below zero so the jaws squeeze (the dVRK does the same);
# an open gripper opens the jaws to 60 degrees. Limits: the large needle driver, -40 .. 80 degrees.
JAW_AT_GRIPPER_CLOSED_RAD = math.radians(-20.0)
JAW_AT_GRIPPER_OPEN_RAD = math.radians(60.0)
JAW_LOWER_RAD = math.radians(-40.0)
JAW_UPPER_RAD = math.radians(80.0)


def rotation_angle(R: Array) -> float:
    """Angle [rad] of a rotation matrix, in [0, pi]."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


@dataclass(frozen=True)
class JawMap:
    """jaw = jaw_closed + (gripper - gripper_closed) (jaw_open - jaw_closed) / (gripper_open - gripper_closed),
    clipped to [jaw_lower, jaw_upper] [rad]."""

    gripper_closed_rad: float = GRIPPER_CLOSED_RAD
    gripper_open_rad: float = GRIPPER_OPEN_RAD
    jaw_closed_rad: float = JAW_AT_GRIPPER_CLOSED_RAD
    jaw_open_rad: float = JAW_AT_GRIPPER_OPEN_RAD
    jaw_lower_rad: float = JAW_LOWER_RAD
    jaw_upper_rad: float = JAW_UPPER_RAD

    def __post_init__(self) -> None:
        values = (self.gripper_closed_rad, self.gripper_open_rad, self.jaw_closed_rad, self.jaw_open_rad)
        if not all(math.isfinite(v) for v in (*values, self.jaw_lower_rad, self.jaw_upper_rad)):
            raise InvalidTeleoperationInput("jaw map angles must be finite [rad]")
        if not self.gripper_open_rad > self.gripper_closed_rad:
            raise InvalidTeleoperationInput(
                f"gripper_open_rad ({self.gripper_open_rad:g}) must exceed "
                f"gripper_closed_rad ({self.gripper_closed_rad:g})"
            )
        if not self.jaw_upper_rad > self.jaw_lower_rad:
            raise InvalidTeleoperationInput("jaw_upper_rad must exceed jaw_lower_rad")

    @property
    def gain(self) -> float:
        """d jaw / d gripper [rad/rad]."""
        return (self.jaw_open_rad - self.jaw_closed_rad) / (self.gripper_open_rad - self.gripper_closed_rad)

    def jaw_from_gripper(self, gripper_rad: float) -> float:
        if not math.isfinite(gripper_rad):
            raise InvalidTeleoperationInput(f"gripper angle must be finite [rad], got {gripper_rad!r}")
        jaw = self.jaw_closed_rad + (gripper_rad - self.gripper_closed_rad) * self.gain
        return float(np.clip(jaw, self.jaw_lower_rad, self.jaw_upper_rad))


class TeleoperationState(StrEnum):
    ALIGNING = "aligning"  # waiting for the MTM orientation to match the PSM's
    FOLLOWING = "following"
    CLUTCHED = "clutched"


@dataclass(frozen=True)
class TeleoperationCommand:
    """One period's output. ``servo_cp`` is None while the PSM must simply hold (nothing sent)."""

    state: TeleoperationState
    servo_cp: Array | None  # T_psmbase_psmtip target (4x4)
    jaw_rad: float | None  # jaw target; None while not following (the jaw holds)
    misalignment_rad: float  # angle between the orientation the MTM commands and the PSM's measured one


def _pose(name: str, T: Array) -> Array:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidTeleoperationInput(f"{name} must be a finite 4x4 transform")
    return T


class Teleoperation:
    """The teleoperation state machine (module docstring). ``mapping`` gives R_c, R_align and the scale;
    its offset is ignored: the offset is the one latched whenever following starts."""

    def __init__(
        self,
        mapping: MasterSlaveMapping | None = None,
        *,
        alignment_tolerance_rad: float = DEFAULT_ALIGNMENT_TOLERANCE_RAD,
        jaw_map: JawMap | None = None,
    ) -> None:
        if not (math.isfinite(alignment_tolerance_rad) and 0.0 < alignment_tolerance_rad <= math.pi):
            raise InvalidTeleoperationInput(
                f"alignment_tolerance_rad must be in (0, pi], got {alignment_tolerance_rad!r}"
            )
        self.mapping_base = mapping if mapping is not None else MasterSlaveMapping()
        self.alignment_tolerance_rad = alignment_tolerance_rad
        self.jaw_map = jaw_map if jaw_map is not None else JawMap()
        self.state = TeleoperationState.ALIGNING
        self._p_mtm0: Array | None = None
        self._p_psm0: Array | None = None
        self._T_hold: Array | None = None

    @property
    def scale(self) -> float:
        return self.mapping_base.scale

    def commanded_rotation(self, T_mtmbase_mtmtip: Array) -> Array:
        """R_psm = R_c^T R_mtm R_align^T: the tool orientation an MTM orientation commands."""
        m = self.mapping_base
        return m.R_mtmbase_psmbase.T @ T_mtmbase_mtmtip[:3, :3] @ m.R_align_psmtip_mtmtip.T

    def misalignment(self, T_mtmbase_mtmtip: Array, T_psmbase_psmtip: Array) -> float:
        R = self.commanded_rotation(T_mtmbase_mtmtip)
        return rotation_angle(T_psmbase_psmtip[:3, :3].T @ R)

    def mapping(self) -> MasterSlaveMapping | None:
        """Eq. (18) with the offset latched when following started (None before it first started)."""
        if self._p_mtm0 is None or self._p_psm0 is None:
            return None
        m = self.mapping_base
        p_c = self._p_mtm0 - m.R_mtmbase_psmbase @ self._p_psm0 / m.scale
        return MasterSlaveMapping(m.R_mtmbase_psmbase, p_c, m.R_align_psmtip_mtmtip, m.scale)

    def update(
        self,
        *,
        T_mtmbase_mtmtip: Array,
        gripper_rad: float,
        clutch_pressed: bool,
        T_psmbase_psmtip_measured: Array,
    ) -> TeleoperationCommand:
        T_mtm = _pose("T_mtmbase_mtmtip", T_mtmbase_mtmtip)
        T_psm = _pose("T_psmbase_psmtip_measured", T_psmbase_psmtip_measured)
        misalignment = self.misalignment(T_mtm, T_psm)
        if clutch_pressed:
            if self.state is not TeleoperationState.CLUTCHED:
                self._T_hold = T_psm.copy() if self._T_hold is None else self._T_hold
                self.state = TeleoperationState.CLUTCHED
            return TeleoperationCommand(self.state, self._hold_pose(T_psm), None, misalignment)
        if self.state is not TeleoperationState.FOLLOWING:
            self.state = TeleoperationState.ALIGNING
            if misalignment > self.alignment_tolerance_rad:
                return TeleoperationCommand(self.state, self._hold_pose(T_psm), None, misalignment)
            self._p_mtm0 = T_mtm[:3, 3].copy()
            self._p_psm0 = (self._hold_pose(T_psm))[:3, 3].copy()
            self.state = TeleoperationState.FOLLOWING
        assert self._p_mtm0 is not None and self._p_psm0 is not None
        m = self.mapping_base
        target = np.eye(4)
        target[:3, :3] = self.commanded_rotation(T_mtm)
        target[:3, 3] = self._p_psm0 + m.scale * (m.R_mtmbase_psmbase.T @ (T_mtm[:3, 3] - self._p_mtm0))
        self._T_hold = target
        return TeleoperationCommand(self.state, target, self.jaw_map.jaw_from_gripper(gripper_rad), misalignment)

    def _hold_pose(self, T_psm_measured: Array) -> Array:
        """The pose the PSM holds: the last target sent, or where it is if nothing was sent yet."""
        return (T_psm_measured if self._T_hold is None else self._T_hold).copy()
