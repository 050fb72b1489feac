"""The PSM drawn as the instrument a surgeon recognises: shaft through the RCM, wrist, two jaws.

Everything comes from the joint values through :meth:`app.kinematics.PsmKinematics.frames`: the shaft
is the line from the RCM (the PSM base origin) to the wrist-pitch point P_w (origin of DH frames 4 and
5), extended outside the body by ``SHAFT_OUTSIDE_M``; the wrist runs from P_w to the wrist-yaw axis
(origin of frame 6, the tool tip of this model); each jaw leaves the hinge along the approach axis
z_tip, turned by +-jaw/2 about the hinge axis x_tip (the needle lies along x_tip when grasped, see
:mod:`app.grasp.manifold`). The same gripper drawing serves the ghost grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.kinematics.psm import PsmKinematics
from app.kinematics.se3 import Array

__all__ = [
    "JAW_LENGTH_M",
    "SHAFT_OUTSIDE_M",
    "WRIST_STUB_M",
    "GripperGeometry",
    "InstrumentGeometry",
    "gripper_geometry",
    "instrument_geometry",
]

JAW_LENGTH_M = 0.0095  # [m] a large needle driver's jaw, hinge to tip (display only)
WRIST_STUB_M = 0.009  # [m] wrist drawn behind a ghost gripper's hinge, about a_6 of the PSM
SHAFT_OUTSIDE_M = 0.12  # [m] shaft drawn beyond the RCM, outside the body (display only)


@dataclass(frozen=True)
class GripperGeometry:
    """Jaws of one gripper in the world frame."""

    hinge_world: Array  # (3,) the tool tip: the jaws' hinge point
    hinge_axis_world: Array  # (3,) unit x_tip, the axis the jaws turn about (the needle's tangent when held)
    approach_world: Array  # (3,) unit z_tip
    jaws_world: Array  # (2, 2, 3) two segments, hinge -> jaw tip
    stub_world: Array  # (2, 3) a short wrist behind the hinge, along -z_tip

    def segments(self) -> Array:
        """Every segment (3, 2, 3): both jaws and the wrist stub."""
        return np.concatenate((self.jaws_world, self.stub_world[None]), axis=0)


@dataclass(frozen=True)
class InstrumentGeometry:
    """The whole instrument in the world frame."""

    rcm_world: Array  # (3,)
    shaft_world: Array  # (2, 3) outside end -> wrist-pitch point, through the RCM
    wrist_world: Array  # (2, 3) wrist-pitch point -> hinge (yaw axis)
    gripper: GripperGeometry
    T_world_tip: Array  # (4, 4)


def gripper_geometry(
    T_world_tip: ArrayLike, *, jaw_rad: float = 0.0, jaw_length_m: float = JAW_LENGTH_M
) -> GripperGeometry:
    """Jaws opened to ``jaw_rad`` (the full angle between them, as ``jaw/measured_js``) about x_tip."""
    T = np.asarray(T_world_tip, dtype=float)
    hinge, x_tip, y_tip, z_tip = T[:3, 3], T[:3, 0], T[:3, 1], T[:3, 2]
    half = 0.5 * max(float(jaw_rad), 0.0)
    jaws = np.empty((2, 2, 3))
    for k, sign in enumerate((1.0, -1.0)):
        direction = np.cos(half) * z_tip + sign * np.sin(half) * y_tip  # z_tip turned about x_tip
        jaws[k] = (hinge, hinge + jaw_length_m * direction)
    stub = np.stack((hinge - WRIST_STUB_M * z_tip, hinge))
    return GripperGeometry(hinge.copy(), x_tip.copy(), z_tip.copy(), jaws, stub)


def instrument_geometry(
    kin: PsmKinematics, q_psm: ArrayLike, *, jaw_rad: float, T_world_base: ArrayLike
) -> InstrumentGeometry:
    """The instrument at joint values ``q_psm`` [rad, rad, m, rad, rad, rad] and jaw angle ``jaw_rad``."""
    frames = kin.frames(np.asarray(q_psm, dtype=float))
    T_wb = np.asarray(T_world_base, dtype=float)
    R_wb, p_wb = T_wb[:3, :3], T_wb[:3, 3]
    p_wrist = frames.origins[3]  # P_w in the base frame, on the shaft
    p_yaw = frames.origins[5]
    length = float(np.linalg.norm(p_wrist))
    direction = p_wrist / length if length > 1e-12 else -np.asarray(frames.axes[2])
    shaft_base = np.stack((-SHAFT_OUTSIDE_M * direction, p_wrist))
    T_world_tip = T_wb @ frames.T_base_tip
    return InstrumentGeometry(
        rcm_world=p_wb.copy(),
        shaft_world=shaft_base @ R_wb.T + p_wb,
        wrist_world=np.stack((p_wrist, p_yaw)) @ R_wb.T + p_wb,
        gripper=gripper_geometry(T_world_tip, jaw_rad=jaw_rad),
        T_world_tip=T_world_tip,
    )
