"""Robot, needle and scenario descriptions (``robots/``) and the Pinocchio models built from them.

Owns: the schemas, validation on load, and model construction. Must not import kinematics, grasp,
optimiser or any I/O library beyond YAML reading.
"""

from app.models.descriptions import (
    MtmDescription,
    NeedleDescription,
    PsmDescription,
    ScenarioDescription,
)
from app.models.pinocchio_models import TIP_FRAME, TOOL_TIP_FRAME, build_mtm_model, build_psm_model
from app.models.registry import (
    list_scenarios,
    load_mtm,
    load_needle,
    load_needles,
    load_psm,
    load_scenario,
    load_scenario_file,
    robots_dir,
)

__all__ = [
    "TIP_FRAME",
    "TOOL_TIP_FRAME",
    "MtmDescription",
    "NeedleDescription",
    "PsmDescription",
    "ScenarioDescription",
    "build_mtm_model",
    "build_psm_model",
    "list_scenarios",
    "load_mtm",
    "load_needle",
    "load_needles",
    "load_psm",
    "load_scenario",
    "load_scenario_file",
    "robots_dir",
]
