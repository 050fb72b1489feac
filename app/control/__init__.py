"""Guidance: the haptic cues that pull the surgeon's hand to the optimal grasp (paper Section V).

Owns: the master–slave mapping (eq. 18), the inverse-dynamics Cartesian impedance (eqs. 20–21,
rendering eq. 22), impedance gains, the always-on safety filter (caps, rate limits, NaN/stale input),
the passivity energy tank, the composed guidance controller and the closed-loop step-response tool.
Pure computation: imports models, kinematics and sim (the MTM plant, for the step response) and must
not import zenoh, viser or FastAPI; services wrap it.
"""

from app.control.errors import InvalidGain, InvalidGuidanceInput, InvalidLimit
from app.control.gains import ImpedanceGains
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

__all__ = [
    "DEFAULT_TELEOPERATION_SCALE",
    "CartesianImpedance",
    "EnergyTank",
    "GuidanceCommand",
    "GuidanceController",
    "GuidanceMode",
    "ImpedanceGains",
    "ImpedanceStep",
    "InvalidGain",
    "InvalidGuidanceInput",
    "InvalidLimit",
    "MasterSlaveMapping",
    "NullSpaceGains",
    "SafeWrench",
    "SafetyLimits",
    "TankConfig",
    "WrenchSafetyFilter",
    "WrenchStatus",
    "damped_pseudo_inverse",
    "discrete_loop_spectral_radius",
    "run_step_response",
    "validate_gains",
]
