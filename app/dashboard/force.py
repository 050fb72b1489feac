"""The live guidance force as an arrow at the tool: scaled, coloured by magnitude, its value as text.

``GuidanceState.wrench`` is the cue commanded on the master, in MTM base axes. It is drawn at the PSM
tool tip turned into the world through R_world_psmbase R_c^T (R_c = ``R_mtmbase_psmbase`` of the
teleoperation mapping, identity by default), i.e. as the pull the operator feels, where the tool is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.bus.schemas import GuidanceState
from app.control.guidance_machine import FaultKind
from app.dashboard.colors import ramp
from app.kinematics.se3 import Array

__all__ = ["ARROW_M_PER_N", "ForceArrow", "force_arrow", "guidance_switched_on", "guidance_text"]

ARROW_M_PER_N = 0.01  # [m/N] 1 cm of arrow per newton: the 3 N cap is a 3 cm arrow beside a 26 mm needle


@dataclass(frozen=True)
class ForceArrow:
    start_world: Array  # (3,)
    end_world: Array  # (3,)
    force_N: float  # magnitude of the force part
    color: tuple[int, int, int]
    label: str


def force_arrow(
    wrench_mtm: ArrayLike,
    *,
    tool_world: ArrayLike,
    R_world_psmbase: ArrayLike,
    force_cap_N: float,
    R_mtmbase_psmbase: ArrayLike | None = None,
    m_per_N: float = ARROW_M_PER_N,
) -> ForceArrow:
    """Arrow of the force part of ``wrench_mtm`` [fx, fy, fz, tx, ty, tz]; colour from 0 to ``force_cap_N``."""
    w = np.asarray(wrench_mtm, dtype=float)
    if w.shape != (6,) or not np.all(np.isfinite(w)):
        raise ValueError(f"wrench must be 6 finite values [N, N·m], got {w!r}")
    if not (np.isfinite(force_cap_N) and force_cap_N > 0.0):
        raise ValueError(f"force_cap_N must be positive and finite, got {force_cap_N!r}")
    R_c = np.eye(3) if R_mtmbase_psmbase is None else np.asarray(R_mtmbase_psmbase, dtype=float)
    f_world = np.asarray(R_world_psmbase, dtype=float) @ (R_c.T @ w[:3])
    magnitude = float(np.linalg.norm(f_world))
    start = np.asarray(tool_world, dtype=float)
    color = tuple(int(c) for c in ramp(magnitude / force_cap_N))
    torque = float(np.linalg.norm(w[3:]))
    return ForceArrow(
        start.copy(),
        start + m_per_N * f_world,
        magnitude,
        color,  # type: ignore[arg-type]
        f"{magnitude:.2f} N  {torque * 1e3:.0f} mN·m",
    )


def guidance_switched_on(state: GuidanceState) -> bool:
    """What the "Guidance on" switch shows: on while the cue is live or will come back by itself (a dropout,
    a missing target), off when switched off, latched, or not started: a brief input gap does not flip it."""
    return state.enabled or state.fault_kind in (FaultKind.DROPOUT, FaultKind.NO_TARGET)


def guidance_text(state: GuidanceState | None) -> str:
    """One line for every viewer on what the guidance is doing: pulling (force, distance to the target),
    on without a target, off, a brief input gap (not a fault: it clears by itself), or the fault that
    stopped it (and how it comes back). Values are rounded so the text, and the message that carries it,
    only change when something a person can read changes."""
    if state is None:
        return "**Guidance:** no state from the guidance service"
    if state.fault_kind == "dropout":  # a gap of a few periods: the cue comes back by itself
        return "**Guidance: input gap** (the cue is zero for a moment and resumes by itself)"
    if state.fault_kind is not None and not FaultKind(state.fault_kind).latched:  # waiting, not ready, off, no target
        return f"**Guidance:** {state.fault}"
    if state.fault is not None:
        return f"**Guidance fault:** {state.fault}. The cue is zero; fresh data and Guidance on resume it."
    if not state.enabled:
        return "**Guidance off**"
    force = float(np.linalg.norm(np.asarray(state.wrench[:3], dtype=float)))
    if state.distance_m is None:
        return "**Guidance on:** no target yet (waiting for the optimiser's best grasp)"
    capped = " (capped)" if state.status == "capped" else ""
    distance_mm = state.distance_m * 1e3
    return f"**Guidance on:** pulling your hand with {force:.1f} N{capped}, {distance_mm:.0f} mm from the best grasp"
