"""Eq. (18): the master–slave mapping between the PSM tool pose and the MTM tip pose.

The paper writes x_m,d = R̄_c x_g,d + x_c. With poses as transforms and the teleoperation scale made
explicit (PSM motion = scale × MTM motion, as the dVRK teleoperation does):

    p_mtm = R_c p_psm / scale + p_c,       R_mtm = R_c R_psm R_align

R_c (``R_mtmbase_psmbase``) turns PSM-base axes into MTM-base axes, p_c (``p_offset_mtm_m``) is the
position offset in the MTM base, R_align is the fixed tip-to-tip orientation offset set when the
operator's hand is aligned with the tool. The inverse is what teleoperation sends to the PSM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.control.errors import InvalidGuidanceInput
from app.kinematics.se3 import Array

__all__ = ["DEFAULT_TELEOPERATION_SCALE", "MasterSlaveMapping"]

# dVRK teleoperation scale: 0.2–0.5 typical; 0.2 is the default of the dVRK console.
DEFAULT_TELEOPERATION_SCALE = 0.2


def _rotation(name: str, R: Array) -> Array:
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0.0:
        raise InvalidGuidanceInput(f"{name} must be a 3x3 proper rotation matrix")
    return R


@dataclass(frozen=True)
class MasterSlaveMapping:
    """Coupling rotation R_c, offset p_c, tip alignment R_align and teleoperation scale (eq. 18)."""

    R_mtmbase_psmbase: Array = field(default_factory=lambda: np.eye(3))
    p_offset_mtm_m: Array = field(default_factory=lambda: np.zeros(3))
    R_align_psmtip_mtmtip: Array = field(default_factory=lambda: np.eye(3))
    scale: float = DEFAULT_TELEOPERATION_SCALE

    def __post_init__(self) -> None:
        object.__setattr__(self, "R_mtmbase_psmbase", _rotation("R_mtmbase_psmbase", self.R_mtmbase_psmbase))
        object.__setattr__(
            self, "R_align_psmtip_mtmtip", _rotation("R_align_psmtip_mtmtip", self.R_align_psmtip_mtmtip)
        )
        p = np.asarray(self.p_offset_mtm_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidGuidanceInput("p_offset_mtm_m must be 3 finite numbers [m]")
        object.__setattr__(self, "p_offset_mtm_m", p)
        if not (math.isfinite(self.scale) and 0.0 < self.scale <= 10.0):
            raise InvalidGuidanceInput(f"scale must be in (0, 10], got {self.scale!r} (dVRK uses 0.2–0.5)")

    @classmethod
    def latched(
        cls, T_mtmbase_mtmtip: Array, T_psmbase_psmtip: Array, scale: float, R_mtmbase_psmbase: Array | None = None
    ) -> MasterSlaveMapping:
        """Eq. (18) latched so that the MTM position now maps to the PSM position now: R_align = I,
        p_c = p_mtm - R_c p_psm / scale (what teleoperation latches when it starts following, seen from
        outside: from the two measured poses). ``R_mtmbase_psmbase`` is the registration R_c of the bases,
        which a session does not change; None takes it from the two orientations now, R_c = R_mtm R_psm^T,
        right only while the PSM holds the orientation the MTM commands (at the start, not necessarily at a
        re-latch: a wrist at its limit or a lagging tool would turn every later target and, through R_c,
        every position)."""
        R_c = T_mtmbase_mtmtip[:3, :3] @ T_psmbase_psmtip[:3, :3].T if R_mtmbase_psmbase is None else R_mtmbase_psmbase
        p_c = T_mtmbase_mtmtip[:3, 3] - R_c @ T_psmbase_psmtip[:3, 3] / scale
        return cls(R_c, p_c, np.eye(3), scale)

    def mtm_from_psm(self, T_psmbase_psmtip: Array) -> Array:
        """T_mtmbase_mtmtip, the desired MTM pose of eq. (18), from a PSM tool pose."""
        T = np.eye(4)
        T[:3, :3] = self.R_mtmbase_psmbase @ T_psmbase_psmtip[:3, :3] @ self.R_align_psmtip_mtmtip
        T[:3, 3] = self.R_mtmbase_psmbase @ T_psmbase_psmtip[:3, 3] / self.scale + self.p_offset_mtm_m
        return T

    def psm_from_mtm(self, T_mtmbase_mtmtip: Array) -> Array:
        """The inverse map: the PSM tool pose an MTM pose commands."""
        T = np.eye(4)
        T[:3, :3] = self.R_mtmbase_psmbase.T @ T_mtmbase_mtmtip[:3, :3] @ self.R_align_psmtip_mtmtip.T
        T[:3, 3] = self.scale * (self.R_mtmbase_psmbase.T @ (T_mtmbase_mtmtip[:3, 3] - self.p_offset_mtm_m))
        return T
