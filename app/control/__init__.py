"""Guidance: the haptic cues that pull the surgeon's hand to the optimal grasp (paper Section V).

Owns: the master–slave mapping (eq. 18), the inverse-dynamics Cartesian impedance (eqs. 20–21,
rendering eq. 22), impedance gains, the always-on safety filter (caps, rate limits, NaN/stale input),
the passivity energy tank, the composed guidance controller, the closed-loop step-response tool,
MTM -> PSM teleoperation and grasp acceptance. Pure computation: imports models, kinematics, grasp and
sim (the MTM plant for the step response, stitch execution after an accepted grasp) and must not
import zenoh, viser or FastAPI; services wrap it.
"""

from app.control.errors import InvalidGain, InvalidGuidanceInput, InvalidLimit
from app.control.gains import ImpedanceGains
from app.control.grasp_acceptance import CaptureTolerance, GraspAcceptance, GraspAttempt, accept_grasp, attempt_grasp
from app.control.guidance import GuidanceCommand, GuidanceController, GuidanceMode
from app.control.impedance import CartesianImpedance, ImpedanceStep, NullSpaceGains, damped_pseudo_inverse
from app.control.master_slave import DEFAULT_TELEOPERATION_SCALE, MasterSlaveMapping
from app.control.passivity import EnergyTank, TankConfig
from app.control.safety import (
    SafetyLimits,
    SafeWrench,
    WrenchSafetyFilter,
    WrenchStatus,
    discrete_loop_spectral_radius,
    validate_gains,
)
from app.control.step_response import run_step_response
from app.control.teleoperation import JawMap, Teleoperation, TeleoperationCommand, TeleoperationState

__all__ = [
    "DEFAULT_TELEOPERATION_SCALE",
    "CaptureTolerance",
    "CartesianImpedance",
    "EnergyTank",
    "GraspAcceptance",
    "GraspAttempt",
    "GuidanceCommand",
    "GuidanceController",
    "GuidanceMode",
    "ImpedanceGains",
    "ImpedanceStep",
    "InvalidGain",
    "InvalidGuidanceInput",
    "InvalidLimit",
    "JawMap",
    "MasterSlaveMapping",
    "NullSpaceGains",
    "SafeWrench",
    "SafetyLimits",
    "TankConfig",
    "Teleoperation",
    "TeleoperationCommand",
    "TeleoperationState",
    "WrenchSafetyFilter",
    "WrenchStatus",
    "accept_grasp",
    "attempt_grasp",
    "damped_pseudo_inverse",
    "discrete_loop_spectral_radius",
    "run_step_response",
    "validate_gains",
]
