"""The simulated PSM: tracks ``servo_cp`` targets with CLIK, clips at its joint limits, and closes its jaw
on the needle. One :meth:`PsmSim.step` is one period of ``options.dt_s`` (1 ms by default;
:meth:`app.sim.clik.ClikOptions.every` gives the options of a loop run every n periods).

Arm. Each period, with e = [p_d - p ; log(R_d R^T)] and a target held between commands (no
feed-forward twist: servo_cp carries poses only),

    qdot = J^-1(q) K e,        q <- clip(q + qdot dt, q-, q+)

(the CLIK of :mod:`app.sim.clik`, the paper's ref. [26], damped only near singularities). A clipped
joint is saturated: the paper's policy in experiment 1. Saturation is reported per step and counted.

Jaw. The jaw angle moves towards its target at most ``jaw_speed_rad_s`` and within the jaw limits.
When a needle is given and it lies between the jaws (the tool pose within the capture tolerance of
the needle's grasp manifold, :func:`app.control.grasp_acceptance.accept_grasp`), a closing jaw stops
at the angle where its faces touch the wire: 2 atan(w / (2 l)) for a wire of diameter w seen at the
grasp point, l = the manifold's grasp distance along the jaws (one value for the optimiser, this
simulator and acceptance: ``robots/psm_classic.yaml``, ``grasp``), and the needle is then held. The
paper's hinge grasp (l = 0) holds an ideal wire of no thickness: the jaws close to 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.control.grasp_acceptance import CaptureTolerance, accept_grasp
from app.errors import NeedleGuideError
from app.grasp.cost import JointLimits
from app.grasp.manifold import GraspManifold
from app.kinematics.se3 import Array, orientation_error
from app.models.descriptions import PsmDescription
from app.models.pinocchio_models import TOOL_TIP_FRAME, build_psm_model
from app.sim.clik import ClikOptions, clik_joint_velocity

__all__ = [
    "JAW_SPEED_RAD_S",
    "NEEDLE_WIRE_DIAMETER_M",
    "NeedleInReach",
    "PsmSim",
    "PsmState",
    "jaw_contact_angle",
]

# Approximate, not yet in the needle descriptions: a 3-0 taper needle's wire is about half a millimetre.
NEEDLE_WIRE_DIAMETER_M = 0.0005
# Jaw slew rate [rad/s]: fast enough to close a fully open jaw in under half a second.
JAW_SPEED_RAD_S = 3.0


def jaw_contact_angle(wire_diameter_m: float, contact_distance_m: float) -> float:
    """Jaw opening [rad] at which both faces touch a wire of diameter w at distance l from the hinge
    (0 at l = 0: the hinge grasp's ideal wire)."""
    if contact_distance_m <= 0.0:
        return 0.0
    return 2.0 * math.atan(wire_diameter_m / (2.0 * contact_distance_m))


@dataclass(frozen=True)
class NeedleInReach:
    """The needle the jaws may close on: its pose now and its grasp manifold."""

    manifold: GraspManifold
    T_base_needle: Array
    tolerance: CaptureTolerance = field(default_factory=CaptureTolerance)
    wire_diameter_m: float = NEEDLE_WIRE_DIAMETER_M

    @property
    def contact_distance_m(self) -> float:
        """Where the wire sits along the jaws from the hinge [m]: the manifold's grasp distance."""
        return self.manifold.grasp_distance_m

    @property
    def contact_angle_rad(self) -> float:
        return jaw_contact_angle(self.wire_diameter_m, self.contact_distance_m)

    def between_jaws(self, T_base_tip: Array) -> bool:
        return accept_grasp(self.manifold, self.T_base_needle, T_base_tip, self.tolerance).between_jaws


@dataclass(frozen=True)
class PsmState:
    """Measured state after a step (CRTK measured_js, measured_cp, jaw/measured_js)."""

    t_s: float
    q_psm: Array  # (6,) [rad, rad, m, rad, rad, rad]
    qd_psm: Array  # (6,) after saturation
    T_base_tip: Array  # (4, 4)
    jaw_rad: float
    saturated: Array  # (6,) bool: joints clipped at a limit this step
    holding_needle: bool
    tracking_error_m: float  # |p_d - p| to the current servo_cp target
    tracking_error_rad: float


class PsmSim:
    """One simulated PSM (see the module docstring)."""

    def __init__(
        self,
        desc: PsmDescription,
        limits: JointLimits,
        *,
        q0_psm: ArrayLike,
        jaw0_rad: float | None = None,
        options: ClikOptions | None = None,
        jaw_speed_rad_s: float = JAW_SPEED_RAD_S,
        needle: NeedleInReach | None = None,
    ) -> None:
        self.model = build_psm_model(desc)
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(TOOL_TIP_FRAME)
        self.limits = limits
        self.options = options if options is not None else ClikOptions()
        self.jaw_lower_rad = math.radians(desc.jaw.lower_deg)
        self.jaw_upper_rad = math.radians(desc.jaw.upper_deg)
        q0 = np.asarray(q0_psm, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise NeedleGuideError("q0_psm must be 6 finite joint values [rad, rad, m, rad, rad, rad]")
        if np.any(q0 < limits.lower) or np.any(q0 > limits.upper):
            raise NeedleGuideError(f"q0_psm {np.round(q0, 4).tolist()} is outside the joint limits")
        if not (math.isfinite(jaw_speed_rad_s) and jaw_speed_rad_s > 0.0):
            raise NeedleGuideError(f"jaw_speed_rad_s must be positive, got {jaw_speed_rad_s!r}")
        self.q_psm = q0.copy()
        self.qd_psm = np.zeros(6)
        self.jaw_rad = self.jaw_upper_rad * 0.5 if jaw0_rad is None else float(jaw0_rad)
        self.jaw_speed_rad_s = jaw_speed_rad_s
        self.needle = needle
        self.holding_needle = False
        self.t_s = 0.0
        self.saturated = np.zeros(6, dtype=bool)
        self.saturation_steps = np.zeros(6, dtype=int)  # how many steps each joint spent clipped
        self._T_target: Array = self.tip_pose()
        self._jaw_target = self.jaw_rad

    @property
    def dt_s(self) -> float:
        return self.options.dt_s

    def tip_pose(self) -> Array:
        """measured_cp: T_base_tip (4x4)."""
        pin.framesForwardKinematics(self.model, self.data, self.q_psm)
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def servo_cp(self, T_base_tip_target: ArrayLike) -> None:
        T = np.asarray(T_base_tip_target, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise NeedleGuideError("servo_cp target must be a finite 4x4 transform")
        self._T_target = T.copy()

    def servo_jaw(self, jaw_rad: float) -> None:
        if not math.isfinite(jaw_rad):
            raise NeedleGuideError(f"jaw target must be finite [rad], got {jaw_rad!r}")
        self._jaw_target = float(np.clip(jaw_rad, self.jaw_lower_rad, self.jaw_upper_rad))

    def step(self) -> PsmState:
        """One period of ``options.dt_s``: CLIK towards the held target with clipping, then the jaw."""
        opt = self.options
        pin.framesForwardKinematics(self.model, self.data, self.q_psm)
        oMf = self.data.oMf[self.frame_id]
        e = np.concatenate(
            (self._T_target[:3, 3] - oMf.translation, orientation_error(self._T_target[:3, :3], oMf.rotation))
        )
        J = pin.computeFrameJacobian(self.model, self.data, self.q_psm, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        q_next = self.q_psm + clik_joint_velocity(J, opt.gain_per_s * e, opt) * opt.dt_s
        clipped = np.minimum(np.maximum(q_next, self.limits.lower), self.limits.upper)  # np.clip, without its overhead
        self.saturated = clipped != q_next
        self.saturation_steps += self.saturated
        self.qd_psm = (clipped - self.q_psm) / opt.dt_s
        self.q_psm = clipped
        self.t_s += opt.dt_s
        T_tip = self.tip_pose()
        self._step_jaw(T_tip)
        return self.state(T_tip)

    def state(self, T_base_tip: Array | None = None) -> PsmState:
        """The measured state now (``T_base_tip``: the tip pose at ``q_psm`` if already computed)."""
        T_tip = self.tip_pose() if T_base_tip is None else T_base_tip
        e_p = float(np.linalg.norm(self._T_target[:3, 3] - T_tip[:3, 3]))
        e_r = float(np.linalg.norm(orientation_error(self._T_target[:3, :3], T_tip[:3, :3])))
        return PsmState(
            self.t_s, self.q_psm.copy(), self.qd_psm.copy(), T_tip, self.jaw_rad, self.saturated.copy(),
            self.holding_needle, e_p, e_r,
        )  # fmt: skip

    def _step_jaw(self, T_base_tip: Array) -> None:
        step = self.jaw_speed_rad_s * self.dt_s
        jaw = self.jaw_rad + min(max(self._jaw_target - self.jaw_rad, -step), step)
        if self.needle is not None and jaw < self.jaw_rad:  # closing
            contact = self.needle.contact_angle_rad
            if self.holding_needle or (jaw <= contact < self.jaw_rad + 1e-12 and self.needle.between_jaws(T_base_tip)):
                self.holding_needle = True
                jaw = max(jaw, contact)
        if jaw > self.needle_release_angle():
            self.holding_needle = False
        self.jaw_rad = float(min(max(jaw, self.jaw_lower_rad), self.jaw_upper_rad))

    def needle_release_angle(self) -> float:
        """Opening beyond which a held needle is let go (the contact angle; +inf without a needle)."""
        return math.inf if self.needle is None else self.needle.contact_angle_rad + 1e-9
