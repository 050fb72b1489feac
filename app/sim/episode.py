"""A headless reach-to-grasp episode at 1 kHz: the paper's experiment 3 with a simulated surgeon.

    hand (operator) ──w_h──► MTM plant (eq. 19) ◄──efforts── guidance (eqs. 18, 20–21, caps)
    MTM pose ──► teleoperation (scale, alignment, jaw) ──servo_cp──► PSM (CLIK + clip) ──► jaw on needle
    jaw closed ──► grasp acceptance (projection onto the manifold) ──► stitch execution (CLIK + clip)

Choices, stated:
- The needle at grasp time sits at the stitch's start pose (s = 0): T_base_needle = T_base_needle_at(0),
  so the grasp taken is directly the start of the stitch that follows.
- The PSM starts ``standoff_m`` (10 mm) behind the intended grasp along its approach axis z_tip, with
  the intended grasp's orientation: the surgeon has roughly oriented the tool and now reaches in.
- The MTM starts at the step-response home posture; the coupling rotation R_c is the one that maps
  the PSM's start orientation to the MTM's home orientation (R_align = I), so the master is aligned
  when teleoperation starts (the dVRK console aligns the master first). Scale 0.2.
- The guidance target is eq. (18) through the offset the teleoperation latched when following began
  (:meth:`Teleoperation.mapping`), so pulling the MTM there drives the PSM to the optimal grasp x*.
- The operator's wrench is known to the law (the paper estimates it with an observer [24]; here the
  estimate is exact). With guidance off the same law runs with a zero guidance wrench: the master still
  renders M_m and compensates gravity, so the only difference between the two runs is the cue.
- Gains: Table I in translation. In rotation Table I's 1.5 kg·m² would make the master's wrist feel
  like a flywheel, so the episode renders 2e-3 kg·m² with 1 N·m/rad and ζ = 0.8 (the hardware value the
  safety module recommends), capped at 0.1 N·m beyond 0.1 rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.control.gains import TABLE_I_DAMPING, TABLE_I_MASS, TABLE_I_STIFFNESS, ImpedanceGains
from app.control.grasp_acceptance import CaptureTolerance, GraspAttempt, attempt_grasp
from app.control.guidance import GuidanceController, GuidanceMode
from app.control.impedance import CartesianImpedance
from app.control.master_slave import DEFAULT_TELEOPERATION_SCALE, MasterSlaveMapping
from app.control.safety import SafetyLimits
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.control.teleoperation import Teleoperation, TeleoperationState, rotation_angle
from app.errors import NeedleGuideError
from app.grasp.manifold import R_JAW_FLIP
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array
from app.models import build_mtm_model, load_mtm
from app.sim.mtm_plant import PLANT_PERIOD_S, MtmPlant
from app.sim.operator import HandParameters, SimulatedOperator
from app.sim.psm_sim import NeedleInReach, PsmSim

__all__ = [
    "EPISODE_GAINS",
    "EPISODE_SAFETY",
    "EpisodeConfig",
    "EpisodeResult",
    "grasp_pose_distance",
    "psm_grasp_pose",
    "run_episode",
]

ROTATIONAL_MASS_KG_M2 = 2e-3
ROTATIONAL_STIFFNESS_NM_PER_RAD = 1.0
ROTATIONAL_DAMPING_NM_S_PER_RAD = 2.0 * 0.8 * math.sqrt(ROTATIONAL_STIFFNESS_NM_PER_RAD * ROTATIONAL_MASS_KG_M2)
EPISODE_GAINS = ImpedanceGains(
    mass=np.array([TABLE_I_MASS] * 3 + [ROTATIONAL_MASS_KG_M2] * 3),
    stiffness=np.array([TABLE_I_STIFFNESS] * 3 + [ROTATIONAL_STIFFNESS_NM_PER_RAD] * 3),
    damping=np.array([TABLE_I_DAMPING] * 3 + [ROTATIONAL_DAMPING_NM_S_PER_RAD] * 3),
)
# Default caps (3 N, 0.1 N·m); the rotational working error follows from K_p,rot = 1 N·m/rad.
EPISODE_SAFETY = SafetyLimits(max_error_rad=0.1)
DEFAULT_STANDOFF_M = 0.010


@dataclass(frozen=True)
class EpisodeConfig:
    guidance: bool = True
    hand: HandParameters = field(default_factory=HandParameters)
    gains: ImpedanceGains = EPISODE_GAINS
    safety: SafetyLimits = EPISODE_SAFETY
    capture: CaptureTolerance = field(default_factory=CaptureTolerance)
    scale: float = DEFAULT_TELEOPERATION_SCALE
    standoff_m: float = DEFAULT_STANDOFF_M
    max_duration_s: float = 10.0
    model_error: float = 0.0  # identification error of the simulated MTM (see MtmPlant)


@dataclass
class EpisodeResult:
    """Time series at 1 kHz and the outcome."""

    guidance: bool
    z_star: Array
    z_intended: Array
    t_s: Array
    force_N: Array  # |guidance force| felt at the MTM tip
    torque_Nm: Array
    distance_m: Array  # MTM tip to the guidance target (the MTM pose of z*)
    psm_distance_m: Array  # PSM tool to the optimal grasp pose
    psm_tracking_error_m: Array  # PSM tool to its servo_cp target
    misalignment_rad: Array
    attempt: GraspAttempt
    mtm_limit_events: list[str]
    psm_saturation_steps: list[int]

    @property
    def z_taken(self) -> Array:
        return self.attempt.acceptance.z_taken

    @property
    def accepted(self) -> bool:
        return self.attempt.acceptance.accepted

    def downsampled(self, rate_hz: float = 100.0) -> dict[str, Any]:
        """The JSON contract of ``needleguide experiment 3`` for one run (series at ``rate_hz``)."""
        step = max(1, round(1.0 / (rate_hz * (self.t_s[1] - self.t_s[0])))) if len(self.t_s) > 1 else 1
        stitch = None if self.attempt.execution is None else self.attempt.execution.summary()
        return {
            "t_s": self.t_s[::step].tolist(),
            "force_N": self.force_N[::step].tolist(),
            "distance_m": self.distance_m[::step].tolist(),
            "psm_distance_m": self.psm_distance_m[::step].tolist(),
            "z_intended": [float(v) for v in self.z_intended],
            "z_taken": [float(v) for v in self.z_taken],
            "accepted": self.accepted,
            "acceptance": self.attempt.acceptance.as_dict(),
            "stitch": None
            if stitch is None
            else {
                "joint_limit_hit": stitch["joint_limit_hit"],
                "max_joint_speed": stitch["max_joint_speed"],
                "saturated_joints": stitch["saturated_joints"],
                "max_tracking_error_m": stitch["max_tracking_error_m"],
            },
            "max_psm_tracking_error_m": float(np.max(self.psm_tracking_error_m)),
            "mtm_limit_events": self.mtm_limit_events,
        }


def psm_grasp_pose(problem: GraspProblem, z: Array, T_base_needle: Array) -> tuple[Array, Array]:
    """(T_base_tip, q_psm) of grasp z on the branch the stitch would follow, needle at T_base_needle. z may lie
    anywhere on the needle (a hand may reach outside the usable range): the branch is then the nearest
    grasp's in the box of eq. (12)."""
    plan = problem.cost.trajectory(problem.manifold.clip(z))
    T_needle_tip = problem.manifold.T_needle_tip(z)
    if plan.branch.jaw_flipped:
        T_needle_tip[:3, :3] = T_needle_tip[:3, :3] @ R_JAW_FLIP
    T = T_base_needle @ T_needle_tip
    q = problem.kin.ik(T).q
    if not np.all(np.isfinite(q)):
        raise NeedleGuideError(f"grasp {np.round(z, 4).tolist()} is unreachable at the stitch start")
    q[3] += 2.0 * math.pi * round((plan.q[0, 3] - q[3]) / (2.0 * math.pi))  # the plan's roll turn
    return T, q


def grasp_pose_distance(problem: GraspProblem, z_a: Array, z_b: Array) -> tuple[float, float]:
    """Distance [m] and angle [rad] between the tool poses of two grasps (the capture-tolerance metric)."""
    T_a, T_b = problem.manifold.T_needle_tip(np.asarray(z_a)), problem.manifold.T_needle_tip(np.asarray(z_b))
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])


def run_episode(
    problem: GraspProblem, z_star: Array, z_intended: Array, config: EpisodeConfig | None = None
) -> EpisodeResult:
    """One reach-to-grasp with (or without) guidance to z*, then the stitch with the grasp taken."""
    cfg = config if config is not None else EpisodeConfig()
    z_star, z_intended = np.asarray(z_star, dtype=float), np.asarray(z_intended, dtype=float)
    T_base_needle = problem.stitch.T_base_needle_at(0.0)
    T_psm_star, _ = psm_grasp_pose(problem, z_star, T_base_needle)
    T_psm_intended, q_intended = psm_grasp_pose(problem, z_intended, T_base_needle)

    T_psm_start = T_psm_intended.copy()
    T_psm_start[:3, 3] -= cfg.standoff_m * T_psm_intended[:3, 2]
    q_psm0 = problem.kin.ik(T_psm_start).q
    q_psm0[3] += 2.0 * math.pi * round((q_intended[3] - q_psm0[3]) / (2.0 * math.pi))
    if (
        not np.all(np.isfinite(q_psm0))
        or np.any(q_psm0 < problem.limits.lower)
        or np.any(q_psm0 > problem.limits.upper)
    ):
        raise NeedleGuideError(f"the PSM start pose behind grasp {z_intended.tolist()} is outside the joint limits")

    desc = load_mtm()
    q_mtm0 = np.radians(np.array(NOMINAL_Q_MTM_DEG))
    law = CartesianImpedance(build_mtm_model(desc), gains=cfg.gains, q_rest_mtm=q_mtm0)
    T_mtm0 = law.kinematics.tip_pose(q_mtm0)
    R_c = T_mtm0[:3, :3] @ T_psm_start[:3, :3].T
    teleop = Teleoperation(MasterSlaveMapping(R_c, np.zeros(3), np.eye(3), cfg.scale))
    hand = cfg.hand
    psm = PsmSim(
        problem.psm,
        problem.limits,
        q0_psm=q_psm0,
        jaw0_rad=teleop.jaw_map.jaw_from_gripper(hand.gripper_open_rad),
        needle=NeedleInReach(problem.manifold, T_base_needle, cfg.capture),
    )
    first = teleop.update(
        T_mtmbase_mtmtip=T_mtm0, gripper_rad=hand.gripper_open_rad, clutch_pressed=False,
        T_psmbase_psmtip_measured=psm.tip_pose(),
    )  # fmt: skip
    mapping = teleop.mapping()
    if first.state is not TeleoperationState.FOLLOWING or mapping is None:
        raise NeedleGuideError(
            f"teleoperation did not engage (misalignment {math.degrees(first.misalignment_rad):.1f} deg)"
        )
    T_mtm_target = mapping.mtm_from_psm(T_psm_star)
    operator = SimulatedOperator(T_mtm0, mapping.mtm_from_psm(T_psm_intended), hand)
    plant = MtmPlant(desc, q0_mtm=q_mtm0, model_error=cfg.model_error)
    guidance = GuidanceController(law, mode=GuidanceMode.JOINT_EFFORTS, limits=cfg.safety)

    n_max = round(cfg.max_duration_s / PLANT_PERIOD_S)
    rec = np.zeros((n_max, 7))
    k = 0
    for k in range(n_max):
        t = plant.t_s
        tip = law.kinematics.tip_state(plant.q_mtm, plant.qd_mtm)
        action = operator.act(t, tip.T_base_tip, tip.twist_tip)
        if cfg.guidance:
            cmd = guidance.update(
                q_mtm=plant.q_mtm, qd_mtm=plant.qd_mtm, state_stamp_s=t, T_base_target=T_mtm_target,
                target_stamp_s=t, now_s=t, wrench_hand_world=action.wrench_hand_world,
            )  # fmt: skip
            wrench, efforts = cmd.wrench_tip_world, cmd.efforts_mtm_Nm
        else:
            wrench = np.zeros(6)
            efforts = law.joint_efforts(
                plant.q_mtm, plant.qd_mtm, T_mtm_target, wrench_guidance_world=wrench,
                wrench_hand_world=action.wrench_hand_world,
            ).efforts_mtm_Nm  # fmt: skip
        if efforts is None:
            raise NeedleGuideError("the guidance sent no efforts on a valid MTM state")
        plant.command_efforts(efforts)
        plant.step(action.wrench_hand_world)

        T_mtm = law.kinematics.tip_pose(plant.q_mtm)
        tele = teleop.update(
            T_mtmbase_mtmtip=T_mtm, gripper_rad=action.gripper_rad, clutch_pressed=False,
            T_psmbase_psmtip_measured=psm.tip_pose(),
        )  # fmt: skip
        if tele.servo_cp is not None:
            psm.servo_cp(tele.servo_cp)
        if tele.jaw_rad is not None:
            psm.servo_jaw(tele.jaw_rad)
        state = psm.step()
        rec[k] = (
            t, np.linalg.norm(wrench[:3]), np.linalg.norm(wrench[3:]),
            np.linalg.norm(T_mtm[:3, 3] - T_mtm_target[:3, 3]),
            np.linalg.norm(state.T_base_tip[:3, 3] - T_psm_star[:3, 3]),
            state.tracking_error_m, tele.misalignment_rad,
        )  # fmt: skip
        jaw_done = tele.jaw_rad is not None and state.jaw_rad <= max(tele.jaw_rad, psm.needle_release_angle()) + 1e-9
        if action.arrived and action.gripper_rad <= hand.gripper_closed_rad + 1e-9 and jaw_done:
            break
    rec = rec[: k + 1]
    attempt = attempt_grasp(problem, T_base_needle, psm.tip_pose(), psm.q_psm, cfg.capture)
    return EpisodeResult(
        guidance=cfg.guidance, z_star=z_star, z_intended=z_intended, t_s=rec[:, 0], force_N=rec[:, 1],
        torque_Nm=rec[:, 2], distance_m=rec[:, 3], psm_distance_m=rec[:, 4], psm_tracking_error_m=rec[:, 5],
        misalignment_rad=rec[:, 6], attempt=attempt,
        mtm_limit_events=[f"{ev.joint_name} {ev.side} at t = {ev.t_s:.3f} s" for ev in plant.limit_events],
        psm_saturation_steps=[int(v) for v in psm.saturation_steps],
    )  # fmt: skip
