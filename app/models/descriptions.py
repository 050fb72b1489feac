"""Schemas of the data in ``robots/``: robots, limit profiles, needles and scenarios.

Every file is validated on load; a bad file raises :class:`app.errors.DescriptionError` naming the
file, the field and the problem. A cross-field check names its field by starting its message with
``@dotted.field.path:``. Angles are stored in degrees where a person edits them (``*_deg``)
and exposed in radians by properties; lengths are metres (``*_m``).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "CostWeights",
    "GraspBox",
    "GraspGeometry",
    "JointDH",
    "JointLimit",
    "LimitProfile",
    "LinkInertia",
    "MtmDescription",
    "MtmJoint",
    "NeedleDescription",
    "NeedleSet",
    "NeedleTrajectory",
    "PoseDescription",
    "PsmDescription",
    "RangeDeg",
    "SampledPose",
    "ScenarioDescription",
    "StitchDescription",
    "ToolTip",
]

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class JointDH(_Frozen):
    """One row of a DH table (modified for the PSM, standard for the MTM)."""

    name: str = Field(min_length=1)
    type: Literal["revolute", "prismatic"]
    alpha_deg: float
    a_m: float
    theta_offset_deg: float
    d_m: float

    @property
    def alpha(self) -> float:
        return math.radians(self.alpha_deg)

    @property
    def theta_offset(self) -> float:
        return math.radians(self.theta_offset_deg)


class ToolTip(_Frozen):
    """Fixed transform from the last DH frame to the tool tip."""

    rotation: Annotated[list[Vec3], Field(min_length=3, max_length=3)]
    translation_m: Vec3

    @field_validator("rotation")
    @classmethod
    def _orthonormal(cls, rows: list[list[float]]) -> list[list[float]]:
        for i in range(3):
            for j in range(3):
                dot = sum(rows[i][k] * rows[j][k] for k in range(3))
                if abs(dot - (1.0 if i == j else 0.0)) > 1e-9:
                    raise ValueError("rotation must be orthonormal (rows of unit length, mutually orthogonal)")
        det = (
            rows[0][0] * (rows[1][1] * rows[2][2] - rows[1][2] * rows[2][1])
            - rows[0][1] * (rows[1][0] * rows[2][2] - rows[1][2] * rows[2][0])
            + rows[0][2] * (rows[1][0] * rows[2][1] - rows[1][1] * rows[2][0])
        )
        if abs(det - 1.0) > 1e-9:
            raise ValueError("rotation must have determinant +1 (a proper rotation)")
        return rows


class JointLimit(_Frozen):
    lower: float
    upper: float
    unit: Literal["deg", "rad", "m"]

    @model_validator(mode="after")
    def _ordered(self) -> JointLimit:
        if not self.lower < self.upper:
            raise ValueError(f"lower ({self.lower}) must be below upper ({self.upper})")
        return self

    def si(self) -> tuple[float, float]:
        """(lower, upper) in rad or m."""
        if self.unit == "deg":
            return math.radians(self.lower), math.radians(self.upper)
        return self.lower, self.upper


class LimitProfile(_Frozen):
    source: str
    limits: dict[str, JointLimit]


class RangeDeg(_Frozen):
    name: str
    lower_deg: float
    upper_deg: float


class GraspGeometry(_Frozen):
    """Where the jaws hold a needle: the jaw length and the grasp point's distance along the jaws from
    the hinge (the tool tip, on the wrist-yaw axis), both along the approach axis z_tip [m]."""

    jaw_length_m: float = Field(gt=0.0, le=0.05)
    grasp_distance_m: float = Field(ge=0.0)
    source: str = ""

    @model_validator(mode="after")
    def _on_the_jaws(self) -> GraspGeometry:
        if self.grasp_distance_m > self.jaw_length_m:
            raise ValueError(
                f"grasp_distance_m ({self.grasp_distance_m}) must lie on the jaws (at most jaw_length_m, "
                f"{self.jaw_length_m})"
            )
        return self


class PsmDescription(_Frozen):
    name: str
    kind: Literal["psm"]
    convention: Literal["modified_dh"]
    joints: Annotated[list[JointDH], Field(min_length=6, max_length=6)]
    tool_tip: ToolTip
    grasp: GraspGeometry
    rcm_exclusion_radius_m: float = Field(ge=0.0)
    jaw: RangeDeg
    limit_profiles: dict[str, LimitProfile] = Field(min_length=1)

    @model_validator(mode="after")
    def _profiles_cover_joints(self) -> PsmDescription:
        names = [j.name for j in self.joints]
        for profile_name, profile in self.limit_profiles.items():
            missing = [n for n in names if n not in profile.limits]
            extra = [n for n in profile.limits if n not in names]
            if missing or extra:
                raise ValueError(
                    f"@limit_profiles.{profile_name}.limits: missing joints {missing}, unknown joints {extra}"
                )
            for joint in self.joints:
                unit = profile.limits[joint.name].unit
                if (joint.type == "prismatic") != (unit == "m"):
                    raise ValueError(
                        f"@limit_profiles.{profile_name}.limits.{joint.name}.unit: "
                        f"joint '{joint.name}' is {joint.type} but its unit is '{unit}'"
                    )
        return self


class LinkInertia(_Frozen):
    mass_kg: float = Field(gt=0.0)
    com_m: Vec3
    diag_kgm2: Vec3

    @field_validator("diag_kgm2")
    @classmethod
    def _physical(cls, d: list[float]) -> list[float]:
        if min(d) <= 0.0:
            raise ValueError("principal inertias must be positive")
        a, b, c = d
        if a + b < c or b + c < a or a + c < b:
            raise ValueError("principal inertias must satisfy the triangle inequality")
        return d


class MtmJoint(JointDH):
    lower_deg: float
    upper_deg: float
    inertia: LinkInertia


class MtmDescription(_Frozen):
    name: str
    kind: Literal["mtm"]
    convention: Literal["standard_dh"]
    joints: Annotated[list[MtmJoint], Field(min_length=7, max_length=7)]
    friction_viscous: Annotated[list[Annotated[float, Field(ge=0.0)]], Field(min_length=7, max_length=7)]
    gripper: RangeDeg


class NeedleDescription(_Frozen):
    """A circular-arc needle; give ``radius_m`` or ``arc_length_m`` (not both)."""

    name: str = Field(min_length=1)
    description: str = ""
    arc_deg: float = Field(gt=0.0, le=360.0)
    radius_m: float | None = Field(default=None, gt=0.0, le=1.0)
    arc_length_m: float | None = Field(default=None, gt=0.0, le=2.0)
    # The usable grasp range, fractions of the arc from the swage (n = 0) towards the point (n = 1).
    usable_n: Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(min_length=2, max_length=2)] = [0.0, 1.0]
    usable_source: str = ""

    @model_validator(mode="after")
    def _one_size(self) -> NeedleDescription:
        if (self.radius_m is None) == (self.arc_length_m is None):
            raise ValueError("give exactly one of radius_m and arc_length_m")
        if not self.usable_n[0] < self.usable_n[1]:
            raise ValueError(f"@usable_n: the usable range must be [lower, upper], lower < upper; got {self.usable_n}")
        return self

    @property
    def arc(self) -> float:
        """Arc angle theta_a [rad] covered by n in [0, 1]."""
        return math.radians(self.arc_deg)

    @property
    def radius(self) -> float:
        """Radius r [m] of eq. (5)."""
        if self.radius_m is not None:
            return self.radius_m
        assert self.arc_length_m is not None  # guaranteed by _one_size
        return self.arc_length_m / self.arc


class NeedleSet(_Frozen):
    needles: list[NeedleDescription] = Field(min_length=1)


class PoseDescription(_Frozen):
    """A rigid pose: position [m] and extrinsic roll-pitch-yaw [deg] (R = Rz(yaw) Ry(pitch) Rx(roll))."""

    position_m: Vec3
    rpy_deg: Vec3 = [0.0, 0.0, 0.0]


class StitchDescription(_Frozen):
    """A single semicircular stitch (eqs. 1-2) or a sampled needle-pose trajectory from a file."""

    insertion_point_m: Vec3 | None = None
    exit_point_m: Vec3 | None = None
    tissue_normal: Vec3 = [0.0, 0.0, 1.0]
    centre_m: Vec3 | None = None
    trajectory_file: str | None = None
    duration_s: float = Field(default=1.0, gt=0.0, le=600.0)

    @model_validator(mode="after")
    def _one_source(self) -> StitchDescription:
        geometric = self.insertion_point_m is not None or self.exit_point_m is not None
        if geometric == (self.trajectory_file is not None):
            raise ValueError("give either insertion_point_m and exit_point_m, or trajectory_file")
        if geometric and (self.insertion_point_m is None or self.exit_point_m is None):
            raise ValueError("insertion_point_m and exit_point_m go together")
        if math.fsum(c * c for c in self.tissue_normal) < 1e-12:
            raise ValueError("tissue_normal must not be the zero vector")
        return self


class GraspBox(_Frozen):
    """The box of eq. (12): n in [n-, n+], alpha in [alpha-, alpha+] (Table I has n in [0, n*]).

    ``n_min``/``n_max`` left out take the needle's usable range (:attr:`NeedleDescription.usable_n`)."""

    n_min: float | None = Field(default=None, ge=0.0, lt=1.0)
    n_max: float | None = Field(default=None, gt=0.0, le=1.0)
    alpha_min_deg: float = Field(default=-90.0, ge=-180.0)
    alpha_max_deg: float = Field(default=90.0, le=180.0)

    @model_validator(mode="after")
    def _ordered(self) -> GraspBox:
        if not self.alpha_min_deg < self.alpha_max_deg:
            raise ValueError("alpha_min_deg must be below alpha_max_deg")
        if self.n_min is not None and self.n_max is not None and not self.n_min < self.n_max:
            raise ValueError("n_min must be below n_max")
        return self


class CostWeights(_Frozen):
    """h = (1/lambda) sum_i h_j,i + w_s h_s (eqs. 8-10; the paper has w_s = 1)."""

    joint_limit_lambda: float = Field(default=1.0, gt=0.0)
    manipulability_weight: float = Field(default=1.0, ge=0.0)
    # Characteristic length L of the task twist in eq. (9): x_hat = x_dot / sqrt(|v|^2 / L^2 + |w|^2).
    # None: the paper's plain vector (metres and radians mixed, as if L = 1 m); "needle_radius": L = r.
    task_length_m: Annotated[float, Field(gt=0.0, le=10.0)] | Literal["needle_radius"] | None = None


class ScenarioDescription(_Frozen):
    name: str = Field(min_length=1)
    description: str = ""
    robot: str = "psm_classic"
    limit_profile: str = "paper"
    needle: str
    samples: int = Field(default=51, ge=3, le=2001)
    stitch: StitchDescription
    rcm_pose_world: PoseDescription
    grasp_box: GraspBox = GraspBox()
    # Distance of the grasp point along the jaws [m]; None: the instrument's (PsmDescription.grasp).
    grasp_distance_m: float | None = Field(default=None, ge=0.0, le=0.05)
    cost: CostWeights = CostWeights()
    z0: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    notes: str = ""


class SampledPose(_Frozen):
    position_m: Vec3
    quaternion_xyzw: Annotated[list[float], Field(min_length=4, max_length=4)]

    @field_validator("quaternion_xyzw")
    @classmethod
    def _unit(cls, q: list[float]) -> list[float]:
        norm = math.sqrt(math.fsum(c * c for c in q))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"quaternion must be unit length (got norm {norm:.6f})")
        return q


class NeedleTrajectory(_Frozen):
    """A sampled needle-pose trajectory T_world_needle(s) (eq. 2), e.g. learned from demonstration.

    Poses are of the needle frame of eq. (5) (origin at the arc centre, x normal to the needle
    plane) in the world frame, evenly spaced in s over [0, 1].
    """

    frame: Literal["world"]
    poses: Annotated[list[SampledPose], Field(min_length=3, max_length=100_000)]
