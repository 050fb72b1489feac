"""The simulated dVRK as one 1 kHz step: MTM plant, operator's hand, teleoperation and PSM, no I/O.

    hand (SimulatedOperator) ──w_h──► MTM plant (eq. 19) ◄── arm controller: free / app efforts / hold
    MTM pose ──► Teleoperation (scale, alignment, jaw map) ──servo_cp──► PsmSim (CLIK + clip, jaw on needle)

What the arm controller does, as a dVRK MTM does it:
- ``free`` (the start, and after ``free()``): the arm compensates its own gravity each period, so
  only the hand moves it.
- effort commands (``servo_jf``, ``body/servo_cf`` = g(q) + J^T w): held by the plant until the next
  one; after 30 ms without one the plant's watchdog latches and holds its position.
- ``hold()``: the stale command is replaced by gravity compensation and then left to go stale, so the
  plant's own watchdog latches the position 30 ms later (the plant has no other hold input).
- joint efforts are clipped at ``max_effort_Nm``, which stands in for the motor-current cap, the dVRK's
  only built-in protection for servo_jf and body/servo_cf (dVRK 2.x documentation).

Teleoperation starts aligned (R_c maps the PSM's start orientation to the MTM's, R_align = I, as in
:mod:`app.sim.episode`). A direct ``servo_cp``/jaw command takes the PSM over from teleoperation; once
such commands stop for ``external_timeout_s`` teleoperation restarts, re-aligning and latching anew,
so the PSM does not jump back. The needle sits at the stitch start (s = 0) until :meth:`SimulatedDvrk.move_needle`
moves it (the jaws then close on it where it is); the PSM starts ``standoff_m`` behind the first reachable of a
few grasps, with that grasp's orientation.

Rates. The MTM plant, the hand and the arm controller run every 1 ms period (the guidance loop's inputs);
teleoperation and the PSM run every n-th period (``psm_rate_hz``, default ``DEFAULT_PSM_RATE_HZ``): the
dVRK publishes the PSM at 100 Hz and nothing at 1 kHz reads it, and the two were over half the step's cost.
Teleoperation computes its target at the first period of each group of n, from the MTM pose then, and the
PSM steps once at the group's last period over n ms (:meth:`app.sim.clik.ClikOptions.every`: the error of a
held target shrinks per n ms as n 1 ms steps would shrink it), so the PSM's state is always that of the
plant's instant or at most n - 1 periods older. ``psm_rate_hz=1000`` is the former 1 kHz PSM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.control.master_slave import DEFAULT_TELEOPERATION_SCALE, MasterSlaveMapping
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.control.teleoperation import Teleoperation, TeleoperationState
from app.errors import NeedleGuideError
from app.grasp.problem import GraspProblem
from app.kinematics.mtm import MtmKinematics, wrench_body_from_world
from app.kinematics.se3 import Array
from app.models import build_mtm_model, load_mtm
from app.sim.clik import ClikOptions
from app.sim.episode import psm_grasp_pose
from app.sim.mtm_plant import PLANT_PERIOD_S, MtmPlant
from app.sim.operator import HandParameters, SimulatedOperator
from app.sim.psm_sim import NeedleInReach, PsmSim, PsmState

__all__ = [
    "DEFAULT_PSM_RATE_HZ",
    "DEFAULT_STANDOFF_M",
    "EXTERNAL_TIMEOUT_S",
    "MAX_EFFORT_NM",
    "DvrkState",
    "InvalidSimCommand",
    "MtmMode",
    "SimulatedDvrk",
]

DEFAULT_STANDOFF_M = 0.020  # [m] the PSM starts 2 cm behind a grasp, along its approach axis
EXTERNAL_TIMEOUT_S = 0.1  # [s] direct PSM commands older than this hand the PSM back to teleoperation
# [N·m] per joint. An assumption (no public MTM current limits): above the ~3.4 N·m gravity load at home.
MAX_EFFORT_NM = 5.0
# [Hz] teleoperation and the simulated PSM: 4 ms, under half the 10 ms between the dVRK's PSM publications
# (Settings.psm_state_rate_hz), so each published PSM state is at most 3 ms old; 1000 runs them every period.
DEFAULT_PSM_RATE_HZ = 250.0
_START_GRASPS = ((0.5, 0.0), (0.15, 0.6), (0.3, 0.0), (0.7, 0.0), (0.5, 0.8), (0.5, -0.8))
_GIVE_UP_MARGIN_S = 6.0  # the hand closes wherever it is this long after its reach should have ended


class InvalidSimCommand(NeedleGuideError, ValueError):
    """A command to the simulated dVRK that it cannot carry out (wrong shape, unreachable, not following)."""


class MtmMode(StrEnum):
    FREE = "free"  # gravity compensation only
    EFFORT = "effort"  # the application's efforts (servo_jf / body/servo_cf)
    HOLD = "hold"  # holding position (CRTK hold)


@dataclass(frozen=True)
class DvrkState:
    """Measured state after one period (what the CRTK measured_* topics carry)."""

    t_s: float
    q_mtm: Array  # (7,) [rad]
    qd_mtm: Array  # (7,) [rad/s]
    effort_mtm_Nm: Array  # (7,) efforts the arm applies (gravity compensation when holding) [N·m]
    T_mtmbase_mtmtip: Array  # (4, 4)
    wrench_hand_tip: Array  # (6,) the hand's wrench on the tip, tip axes [N, N·m]
    gripper_rad: float
    q_psm: Array  # (6,) [rad, rad, m, rad, rad, rad]
    qd_psm: Array  # (6,)
    T_psmbase_psmtip: Array  # (4, 4)
    jaw_rad: float
    mtm_mode: MtmMode
    mtm_in_hold: bool  # the plant is holding its position (hold command or watchdog)
    teleoperation: TeleoperationState | None  # None while off (disabled arm, direct PSM control)
    holding_needle: bool


def _start_psm(problem: GraspProblem, standoff_m: float) -> Array:
    """q_psm of the first start grasp whose standoff pose is reachable inside the limits."""
    T_base_needle = problem.stitch.T_base_needle_at(0.0)
    for z in _START_GRASPS:
        z_arr = problem.manifold.clip(np.array(z))
        try:
            T_grasp, q_grasp = psm_grasp_pose(problem, z_arr, T_base_needle)
        except NeedleGuideError:
            continue
        T_start = T_grasp.copy()
        T_start[:3, 3] -= standoff_m * T_grasp[:3, 2]
        q = problem.kin.ik(T_start).q
        if not np.all(np.isfinite(q)):
            continue
        q[3] += 2.0 * math.pi * round((q_grasp[3] - q[3]) / (2.0 * math.pi))
        if np.all(q >= problem.limits.lower) and np.all(q <= problem.limits.upper):
            return q
    raise NeedleGuideError(f"scenario {problem.scenario.name}: no reachable PSM start pose near the needle")


class SimulatedDvrk:
    """One MTM, one PSM, the needle and the operator's hand; call :meth:`step` once per period."""

    def __init__(
        self,
        problem: GraspProblem,
        *,
        scale: float = DEFAULT_TELEOPERATION_SCALE,
        standoff_m: float = DEFAULT_STANDOFF_M,
        max_effort_Nm: float = MAX_EFFORT_NM,
        external_timeout_s: float = EXTERNAL_TIMEOUT_S,
        psm_rate_hz: float = DEFAULT_PSM_RATE_HZ,
    ) -> None:
        if not (math.isfinite(psm_rate_hz) and 0.0 < psm_rate_hz <= 1.0 / PLANT_PERIOD_S):
            raise InvalidSimCommand(f"psm_rate_hz must be in (0, {1.0 / PLANT_PERIOD_S:g}] Hz, got {psm_rate_hz!r}")
        self.psm_every = max(1, round(1.0 / (psm_rate_hz * PLANT_PERIOD_S)))  # plant periods per PSM step
        self.problem = problem
        self.max_effort_Nm = max_effort_Nm
        self.external_timeout_s = external_timeout_s
        desc = load_mtm()
        q_mtm0 = np.radians(np.array(NOMINAL_Q_MTM_DEG))
        self.plant = MtmPlant(desc, q0_mtm=q_mtm0)
        self.kin = MtmKinematics(build_mtm_model(desc))
        self.T_base_needle = problem.stitch.T_base_needle_at(0.0)
        q_psm0 = _start_psm(problem, standoff_m)
        self.hand_params = HandParameters()
        self.psm = PsmSim(
            problem.psm, problem.limits, q0_psm=q_psm0, options=ClikOptions().every(self.psm_every),
            needle=NeedleInReach(problem.manifold, self.T_base_needle),
        )  # fmt: skip
        self._psm_state: PsmState = self.psm.state()
        self._steps = 0  # plant periods stepped
        T_mtm0 = self.kin.tip_pose(q_mtm0)
        R_c = T_mtm0[:3, :3] @ self._psm_state.T_base_tip[:3, :3].T
        self._mapping = MasterSlaveMapping(R_c, np.zeros(3), np.eye(3), scale)
        self.teleop: Teleoperation | None = Teleoperation(self._mapping)
        self.teleoperation_enabled = True
        self.gripper_rad = self.hand_params.gripper_open_rad
        self.psm.servo_jaw(self.teleop.jaw_map.jaw_from_gripper(self.gripper_rad))
        self.mode = MtmMode.FREE
        self.mtm_ready = True
        self.psm_ready = True
        self._hand: SimulatedOperator | None = None
        self._hand_t0_s = 0.0
        self._hand_gripper_rad: float | None = None
        self._external_until_s = -math.inf
        self._effort = np.zeros(7)
        self._T_mtm = T_mtm0
        self._twist_mtm = np.zeros(6)
        self._wrench_hand_world = np.zeros(6)

    # ------------------------------------------------------------------------------------ settings

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    @property
    def scale(self) -> float:
        return self._mapping.scale

    def set_scale(self, scale: float) -> None:
        """New teleoperation scale; following restarts (re-latched where the arms are, no jump)."""
        self._mapping = MasterSlaveMapping(
            self._mapping.R_mtmbase_psmbase, np.zeros(3), self._mapping.R_align_psmtip_mtmtip, scale
        )
        self._restart_teleoperation()

    def set_ready(self, *, mtm: bool, psm: bool) -> None:
        """Whether each arm is ENABLED and homed. A not-ready MTM holds and ignores commands."""
        if not mtm and self.mtm_ready:
            self.hold()
        if (mtm and psm) and not (self.mtm_ready and self.psm_ready):
            self._restart_teleoperation()
        self.mtm_ready, self.psm_ready = mtm, psm

    def _restart_teleoperation(self) -> None:
        self.teleop = Teleoperation(self._mapping)

    def move_needle(self, T_psmbase_needle: ArrayLike) -> None:
        """The needle is now at this pose (PSM base frame): grasps and the jaw contact use it from now on."""
        T = np.asarray(T_psmbase_needle, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InvalidSimCommand("the needle pose must be a finite 4x4 transform")
        self.T_base_needle = T.copy()
        self.psm.needle = NeedleInReach(self.problem.manifold, self.T_base_needle)

    # -------------------------------------------------------------------------------- MTM commands

    def gravity(self) -> Array:
        """g(q) of the arm [N·m]: what it commands itself to float (its own gravity compensation)."""
        return np.asarray(pin.computeGeneralizedGravity(self.plant.model, self.plant.data, self.plant.q_mtm))

    def command_efforts(self, tau_mtm_Nm: ArrayLike) -> None:
        """``servo_jf``: 7 joint efforts [N·m], clipped at the effort cap; ignored while the MTM is not ready."""
        tau = np.asarray(tau_mtm_Nm, dtype=float)
        if tau.shape != (7,) or not np.isfinite(tau).all():
            raise InvalidSimCommand(f"servo_jf needs 7 finite efforts [N·m], got shape {tau.shape}")
        if not self.mtm_ready:
            return
        self._effort = np.minimum(np.maximum(tau, -self.max_effort_Nm), self.max_effort_Nm)  # np.clip, cheaper
        self.plant.command_efforts(self._effort)
        self.mode = MtmMode.EFFORT

    def command_body_wrench(self, wrench_tip_body: ArrayLike) -> None:
        """``body/servo_cf``: tip wrench in tip axes [N, N·m]; the arm adds its gravity: tau = g + J^T w."""
        w = np.asarray(wrench_tip_body, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise InvalidSimCommand(f"body/servo_cf needs 6 finite numbers [N, N·m], got shape {w.shape}")
        R = self._T_mtm[:3, :3]
        w_world = np.concatenate((R @ w[:3], R @ w[3:]))
        self.command_efforts(self.gravity() + self.plant.tip_jacobian().T @ w_world)

    def hold(self) -> None:
        """CRTK ``hold``: stop acting on the last command; the plant latches its position within 30 ms."""
        self._effort = self.gravity()
        self.plant.command_efforts(self._effort)
        self.mode = MtmMode.HOLD

    def free(self) -> None:
        """CRTK ``free``: let go, gravity compensation only."""
        if self.mtm_ready:
            self.mode = MtmMode.FREE

    # -------------------------------------------------------------------------------- PSM commands

    def servo_cp(self, T_psmbase_psmtip: ArrayLike) -> None:
        """A direct PSM target: takes the PSM from teleoperation while such commands keep coming."""
        if self.psm_ready:
            self.psm.servo_cp(T_psmbase_psmtip)
            self._take_psm()

    def servo_jaw(self, jaw_rad: float) -> None:
        if self.psm_ready:
            self.psm.servo_jaw(jaw_rad)
            self._take_psm()

    def _take_psm(self) -> None:
        self._external_until_s = self.t_s + self.external_timeout_s
        self.teleop = None

    # ------------------------------------------------------------------------------------- the hand

    def hand_to_grasp(self, z: ArrayLike, *, reach_duration_s: float, gripper_rad: float | None) -> None:
        """The hand reaches for the MTM pose that commands grasp z (eq. 18 with the latched offset)."""
        mapping = None if self.teleop is None else self.teleop.mapping()
        if mapping is None or self.teleop is None or self.teleop.state is not TeleoperationState.FOLLOWING:
            raise InvalidSimCommand("a grasp target needs teleoperation following (it maps the grasp to the MTM)")
        try:
            T_psm, _ = psm_grasp_pose(self.problem, self.problem.manifold.whole_needle().check(z), self.T_base_needle)
        except NeedleGuideError as exc:
            raise InvalidSimCommand(f"grasp {np.round(np.asarray(z), 4).tolist()}: {exc}") from exc
        self.hand_to_pose(mapping.mtm_from_psm(T_psm), reach_duration_s=reach_duration_s, gripper_rad=gripper_rad)

    def hand_to_pose(self, T_mtmbase_target: ArrayLike, *, reach_duration_s: float, gripper_rad: float | None) -> None:
        """The hand reaches for an MTM tip pose (MTM base frame) along a minimum-jerk path."""
        params = HandParameters(reach_duration_s=reach_duration_s, give_up_after_s=reach_duration_s + _GIVE_UP_MARGIN_S)
        self._hand = SimulatedOperator(self._T_mtm, np.asarray(T_mtmbase_target, dtype=float), params)
        self._hand_t0_s = self.t_s
        self._hand_gripper_rad = gripper_rad

    def release_hand(self) -> None:
        """The hand lets go of the master (no wrench; the gripper stays where it is)."""
        self._hand = None

    @property
    def hand_arrived(self) -> bool:
        return self._hand is not None and self._hand.arrived_at_s is not None

    # -------------------------------------------------------------------------------------- the step

    def step(self) -> DvrkState:
        """One period: hand, arm controller, MTM plant; teleoperation and PSM at their rate (module docstring)."""
        self._act_hand()
        if self.mode is MtmMode.FREE:
            self._effort = self.gravity()
            self.plant.command_efforts(self._effort)
        self.plant.step(self._wrench_hand_world)
        self._T_mtm, self._twist_mtm = self.kin.tip_pose_twist(self.plant.q_mtm, self.plant.qd_mtm)
        phase = self._steps % self.psm_every
        self._steps += 1
        if phase == 0:
            self._teleoperate()
        if phase == self.psm_every - 1:
            self._psm_state = self.psm.step()
        psm = self._psm_state
        effort = self.gravity() if self.plant.in_hold else self._effort
        return DvrkState(
            t_s=self.t_s, q_mtm=self.plant.q_mtm.copy(), qd_mtm=self.plant.qd_mtm.copy(), effort_mtm_Nm=effort.copy(),
            T_mtmbase_mtmtip=self._T_mtm, wrench_hand_tip=wrench_body_from_world(self._T_mtm, self._wrench_hand_world),
            gripper_rad=self.gripper_rad, q_psm=psm.q_psm, qd_psm=psm.qd_psm, T_psmbase_psmtip=psm.T_base_tip,
            jaw_rad=psm.jaw_rad, mtm_mode=self.mode, mtm_in_hold=self.plant.in_hold,
            teleoperation=None if self.teleop is None else self.teleop.state, holding_needle=psm.holding_needle,
        )  # fmt: skip

    def _act_hand(self) -> None:
        if self._hand is None:
            self._wrench_hand_world = np.zeros(6)
            return
        action = self._hand.act(self.t_s - self._hand_t0_s, self._T_mtm, self._twist_mtm)
        self._wrench_hand_world = action.wrench_hand_world
        self.gripper_rad = action.gripper_rad if self._hand_gripper_rad is None else self._hand_gripper_rad

    def _teleoperate(self) -> None:
        if self.teleop is None and self.t_s > self._external_until_s:
            self._restart_teleoperation()
        if self.teleop is None or not (self.teleoperation_enabled and self.mtm_ready and self.psm_ready):
            return
        command = self.teleop.update(
            T_mtmbase_mtmtip=self._T_mtm, gripper_rad=self.gripper_rad, clutch_pressed=False,
            T_psmbase_psmtip_measured=self._psm_state.T_base_tip,
        )  # fmt: skip
        if command.servo_cp is not None:
            self.psm.servo_cp(command.servo_cp)
        if command.jaw_rad is not None:
            self.psm.servo_jaw(command.jaw_rad)
