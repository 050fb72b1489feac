"""Grasp acceptance: which grasp z the jaws actually took, whether it counts, and what the stitch does.

When the jaws close near the needle the tool pose is expressed in the needle frame and projected onto
the grasp manifold (eq. 5, :meth:`GraspManifold.project`, jaw symmetry included):

    T_needle_tip = T_base_needle^-1 T_base_tip  ->  z taken, position residual [m], angle residual [rad]

The pose is that of the tool tip (the jaw hinge); the point held is the grasp point, the manifold's
grasp distance further along the jaws (:attr:`GraspManifold.T_tip_grasp`). The grasp is accepted only
within a capture tolerance (default 2 mm and 10 degrees, and the nearest arc point must lie on the
needle, not past an end) and inside the needle's usable range (the box of eq. 12: not at the swage,
not near the point; a grasp up to ``RANGE_EDGE_TOLERANCE_M`` along the arc past an end of the range
counts as at that end, z taken clipped to it, as the jaws hold a needle a fraction of a millimetre
off); otherwise the result says how far off it is and which rule it broke. An
accepted grasp is then executed: the needle is taken to sit exactly at z (the residual is absorbed
by the jaws), on the IK branch the PSM is on (jaw flipped or not, and the
roll turn of its measured q4), and the stitch runs with CLIK and saturation
(:func:`app.sim.stitch_execution.execute_grasp`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.control.errors import GraspRefused, InvalidTeleoperationInput
from app.grasp.cost import Branch
from app.grasp.manifold import R_JAW_FLIP, GraspManifold
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, transform_inverse
from app.sim.stitch_execution import GraspExecution, execute_grasp

__all__ = [
    "DEFAULT_CAPTURE_ANGLE_RAD",
    "DEFAULT_CAPTURE_POSITION_M",
    "RANGE_EDGE_TOLERANCE_M",
    "CaptureTolerance",
    "GraspAcceptance",
    "GraspAttempt",
    "RefusalReason",
    "accept_grasp",
    "attempt_grasp",
    "branch_of",
    "judge_grasp",
]

DEFAULT_CAPTURE_POSITION_M = 0.002  # [m] grasp point to the nearest point of the manifold, at most
DEFAULT_CAPTURE_ANGLE_RAD = math.radians(10.0)  # and 10 degrees
# [m] along the arc: a grasp this close past an end of the usable range is taken at that end (a guided
# grasp at an optimum on the range's edge lands on either side of it by far less).
RANGE_EDGE_TOLERANCE_M = 0.0005


@dataclass(frozen=True)
class CaptureTolerance:
    """How far the tool pose may be from the manifold for the jaws to hold the needle [m, rad]."""

    position_m: float = DEFAULT_CAPTURE_POSITION_M
    angle_rad: float = DEFAULT_CAPTURE_ANGLE_RAD

    def __post_init__(self) -> None:
        for name in ("position_m", "angle_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidTeleoperationInput(f"capture tolerance {name} = {value!r}: must be positive and finite")


class RefusalReason(StrEnum):
    POSITION = "position"  # the grasp point is further than the position tolerance
    ANGLE = "angle"  # the tool is turned further than the angle tolerance
    OFF_NEEDLE = "off_needle"  # the nearest arc point is past the tail or the tip
    OUT_OF_RANGE = "out_of_range"  # on the needle, but outside its usable grasp range

    @property
    def physical(self) -> bool:
        """True for the reasons that mean the needle is not between the jaws at all."""
        return self is not RefusalReason.OUT_OF_RANGE


@dataclass(frozen=True)
class GraspAcceptance:
    """The grasp the tool pose corresponds to and the verdict."""

    z_taken: Array  # (2,) [n, alpha]
    position_residual_m: float
    angle_residual_rad: float
    jaw_flipped: bool
    on_arc: bool
    tolerance: CaptureTolerance
    refusals: tuple[RefusalReason, ...]
    range_reason: str | None = None  # why z_taken is outside the usable range (OUT_OF_RANGE)

    @property
    def accepted(self) -> bool:
        return not self.refusals

    @property
    def between_jaws(self) -> bool:
        """The needle lies between the jaws (the jaws close on it), whether or not the grasp counts."""
        return not any(r.physical for r in self.refusals)

    @property
    def position_residual_mm(self) -> float:
        return self.position_residual_m * 1e3

    @property
    def angle_residual_deg(self) -> float:
        return math.degrees(self.angle_residual_rad)

    @property
    def message(self) -> str:
        where = (
            f"grasp z = [{self.z_taken[0]:.3f}, {math.degrees(self.z_taken[1]):.1f} deg]: "
            f"{self.position_residual_mm:.2f} mm and {self.angle_residual_deg:.1f} deg from the needle"
        )
        if self.accepted:
            return f"accepted {where}"
        tol = self.tolerance
        parts = []
        if RefusalReason.POSITION in self.refusals:
            parts.append(f"position {self.position_residual_mm:.2f} mm > {tol.position_m * 1e3:.2f} mm")
        if RefusalReason.ANGLE in self.refusals:
            parts.append(f"angle {self.angle_residual_deg:.1f} deg > {math.degrees(tol.angle_rad):.1f} deg")
        if RefusalReason.OFF_NEEDLE in self.refusals:
            parts.append("the nearest point of the arc is past an end of the needle")
        if parts:
            parts = [f"outside the capture tolerance: {'; '.join(parts)}"]
        if RefusalReason.OUT_OF_RANGE in self.refusals:
            parts.append(str(self.range_reason))
        return f"refused {where}; {'; '.join(parts)}"

    def raise_if_refused(self) -> None:
        if not self.accepted:
            raise GraspRefused(self.message)

    def as_dict(self) -> dict[str, object]:
        return {
            "z_taken": [float(v) for v in self.z_taken],
            "accepted": self.accepted,
            "position_residual_mm": self.position_residual_mm,
            "angle_residual_deg": self.angle_residual_deg,
            "jaw_flipped": self.jaw_flipped,
            "refusals": [str(r) for r in self.refusals],
            "message": self.message,
        }


def accept_grasp(
    manifold: GraspManifold,
    T_base_needle: Array,
    T_base_tip: Array,
    tolerance: CaptureTolerance | None = None,
) -> GraspAcceptance:
    """Project the tool pose onto the manifold and judge it against the capture tolerance."""
    tol = tolerance if tolerance is not None else CaptureTolerance()
    T_bn = np.asarray(T_base_needle, dtype=float)
    T_bt = np.asarray(T_base_tip, dtype=float)
    if T_bn.shape != (4, 4) or T_bt.shape != (4, 4) or not (np.all(np.isfinite(T_bn)) and np.all(np.isfinite(T_bt))):
        raise InvalidTeleoperationInput("T_base_needle and T_base_tip must be finite 4x4 transforms")
    projection = manifold.project(transform_inverse(T_bn) @ T_bt)
    refusals = []
    if projection.position_residual_m > tol.position_m:
        refusals.append(RefusalReason.POSITION)
    if projection.angle_residual_rad > tol.angle_rad:
        refusals.append(RefusalReason.ANGLE)
    if not projection.on_arc:
        refusals.append(RefusalReason.OFF_NEEDLE)
    z_taken = projection.z.copy()
    range_reason = manifold.range_reason(float(z_taken[0]), RANGE_EDGE_TOLERANCE_M / manifold.arc_length_m)
    if range_reason is not None:
        refusals.append(RefusalReason.OUT_OF_RANGE)
    elif projection.on_arc:
        z_taken = manifold.clip(z_taken)  # at most RANGE_EDGE_TOLERANCE_M past the range: at its end
    return GraspAcceptance(
        z_taken=z_taken,
        position_residual_m=projection.position_residual_m,
        angle_residual_rad=projection.angle_residual_rad,
        jaw_flipped=projection.jaw_flipped,
        on_arc=projection.on_arc,
        tolerance=tol,
        refusals=tuple(refusals),
        range_reason=range_reason,
    )


def branch_of(problem: GraspProblem, acceptance: GraspAcceptance, T_base_needle: Array, q_psm: Array) -> Branch:
    """The IK branch the PSM is on: the projection's jaw flip and the roll turn of the measured q4."""
    T_needle_tip = problem.manifold.T_needle_tip(acceptance.z_taken)
    if acceptance.jaw_flipped:
        T_needle_tip[:3, :3] = T_needle_tip[:3, :3] @ R_JAW_FLIP
    q_ik = problem.kin.ik(np.asarray(T_base_needle, dtype=float) @ T_needle_tip).q
    turns = 0 if not np.all(np.isfinite(q_ik)) else round((float(q_psm[3]) - float(q_ik[3])) / (2.0 * math.pi))
    return Branch(jaw_flipped=acceptance.jaw_flipped, roll_turns=int(turns))


@dataclass
class GraspAttempt:
    """The verdict and, if accepted, the stitch executed with that grasp."""

    acceptance: GraspAcceptance
    execution: GraspExecution | None

    def summary(self) -> dict[str, object]:
        out = self.acceptance.as_dict()
        out["stitch"] = None if self.execution is None else self.execution.summary()
        return out


def attempt_grasp(
    problem: GraspProblem,
    T_base_needle: Array,
    T_base_tip: Array,
    q_psm: Array,
    tolerance: CaptureTolerance | None = None,
) -> GraspAttempt:
    """Judge the grasp; if accepted, run the stitch from it on the PSM's own branch."""
    acceptance, branch = judge_grasp(problem, T_base_needle, T_base_tip, q_psm, tolerance)
    if branch is None:
        return GraspAttempt(acceptance, None)
    return GraspAttempt(acceptance, execute_grasp(problem, acceptance.z_taken, branch=branch))


def judge_grasp(
    problem: GraspProblem,
    T_base_needle: Array,
    T_base_tip: Array,
    q_psm: Array,
    tolerance: CaptureTolerance | None = None,
) -> tuple[GraspAcceptance, Branch | None]:
    """The verdict on a grasp and, if accepted, the IK branch the PSM is on (the stitch is executed on it);
    the first half of :func:`attempt_grasp`, for a caller that reports the verdict before the stitch runs."""
    acceptance = accept_grasp(problem.manifold, T_base_needle, T_base_tip, tolerance)
    if not acceptance.accepted:
        return acceptance, None
    return acceptance, branch_of(problem, acceptance, T_base_needle, np.asarray(q_psm, dtype=float))
