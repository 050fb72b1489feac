"""Assemble a :class:`GraspCost` from a scenario description."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.errors import DescriptionError
from app.grasp.cost import GraspCost, JointLimits
from app.grasp.manifold import GraspManifold
from app.grasp.stitch import Stitch
from app.kinematics.psm import PsmKinematics
from app.kinematics.se3 import Array, make_transform, matrix_from_rpy
from app.models.descriptions import NeedleDescription, PoseDescription, PsmDescription, ScenarioDescription
from app.models.registry import load_needle, load_psm, load_scenario, robots_dir

__all__ = ["GraspProblem", "grasp_distance", "joint_limits", "pose_matrix", "task_length"]

NEEDLE_RADIUS = "needle_radius"  # the task length L = the needle's radius


def pose_matrix(pose: PoseDescription) -> Array:
    roll, pitch, yaw = np.radians(pose.rpy_deg)
    return make_transform(matrix_from_rpy(roll, pitch, yaw), pose.position_m)


def joint_limits(desc: PsmDescription, profile: str) -> JointLimits:
    limits = desc.limit_profiles[profile].limits
    lower, upper = zip(*(limits[j.name].si() for j in desc.joints), strict=True)
    return JointLimits(
        names=tuple(j.name for j in desc.joints),
        lower=np.array(lower),
        upper=np.array(upper),
        revolute=np.array([j.type == "revolute" for j in desc.joints]),
    )


def grasp_distance(scenario: ScenarioDescription, psm: PsmDescription) -> float:
    """The grasp point's distance along the jaws [m]: the scenario's, else the instrument's."""
    d = psm.grasp.grasp_distance_m if scenario.grasp_distance_m is None else scenario.grasp_distance_m
    if d > psm.grasp.jaw_length_m:
        raise DescriptionError(
            f"scenario {scenario.name}",
            "grasp_distance_m",
            f"{d} m lies beyond the {psm.grasp.jaw_length_m} m jaws of {psm.name}",
        )
    return d


def task_length(value: float | str | None, needle_radius_m: float) -> float | None:
    """The characteristic length L of x_hat [m]: None (the paper's), a length, or "needle_radius"."""
    if value is None:
        return None
    if isinstance(value, str):
        if value != NEEDLE_RADIUS:
            raise ValueError(f"task length must be a length [m], {NEEDLE_RADIUS!r} or None, got {value!r}")
        return needle_radius_m
    return float(value)


@dataclass(frozen=True)
class GraspProblem:
    """Everything a scenario sets: robot, limits, needle manifold, stitch, cost."""

    scenario: ScenarioDescription
    psm: PsmDescription
    kin: PsmKinematics
    limits: JointLimits
    manifold: GraspManifold
    stitch: Stitch
    cost: GraspCost

    @classmethod
    def from_name(cls, name: str, *, samples: int | None = None) -> GraspProblem:
        return cls.from_scenario(load_scenario(name), samples=samples)

    @classmethod
    def from_scenario(
        cls,
        scenario: ScenarioDescription,
        *,
        samples: int | None = None,
        base_dir: Path | None = None,
        needle: NeedleDescription | None = None,
    ) -> GraspProblem:
        """The problem of ``scenario``; ``needle`` replaces its named preset (a needle of one's own)."""
        psm = load_psm(scenario.robot)
        kin = PsmKinematics.from_description(psm)
        limits = joint_limits(psm, scenario.limit_profile)
        needle = needle or load_needle(scenario.needle)
        manifold = GraspManifold.from_description(
            needle, scenario.grasp_box, grasp_distance_m=grasp_distance(scenario, psm)
        )
        stitch = Stitch.from_description(
            scenario.stitch,
            needle=needle,
            T_world_base=pose_matrix(scenario.rcm_pose_world),
            n_samples=samples or scenario.samples,
            base_dir=base_dir or robots_dir() / "scenarios",
            source=f"scenario {scenario.name}",
        )
        cost = GraspCost(
            kin,
            limits,
            manifold,
            stitch,
            joint_limit_lambda=scenario.cost.joint_limit_lambda,
            manipulability_weight=scenario.cost.manipulability_weight,
            task_length_m=task_length(scenario.cost.task_length_m, needle.radius),
        )
        return cls(scenario, psm, kin, limits, manifold, stitch, cost)

    def with_cost(
        self, *, joint_limit_lambda: float | None = None, manipulability_weight: float | None = None
    ) -> GraspProblem:
        """The same problem with other weights of eqs. 8-10 (None keeps this problem's); the stitch samples
        come from :meth:`from_name`. Raises ValueError for a weight out of range."""
        lam = 1.0 / self.cost.inv_lambda if joint_limit_lambda is None else float(joint_limit_lambda)
        w_s = self.cost.w_manip if manipulability_weight is None else float(manipulability_weight)
        if not (math.isfinite(lam) and lam > 0.0 and math.isfinite(w_s) and w_s >= 0.0):
            raise ValueError(f"joint_limit_lambda must be > 0 and manipulability_weight >= 0, got {lam}, {w_s}")
        cost = GraspCost(
            self.kin, self.limits, self.manifold, self.stitch, joint_limit_lambda=lam, manipulability_weight=w_s,
            task_length_m=self.cost.task_length_m,
        )  # fmt: skip
        return dataclasses.replace(self, cost=cost)

    def with_task_length(self, task_length_m: float | str | None) -> GraspProblem:
        """The same problem with another characteristic length L of x_hat (None: the paper's plain
        vector; "needle_radius": L = r). Raises ValueError for a bad length."""
        cost = GraspCost(
            self.kin, self.limits, self.manifold, self.stitch, joint_limit_lambda=1.0 / self.cost.inv_lambda,
            manipulability_weight=self.cost.w_manip, task_length_m=task_length(task_length_m, self.manifold.radius_m),
        )  # fmt: skip
        return dataclasses.replace(self, cost=cost)

    @property
    def z0(self) -> Array:
        return np.array(self.scenario.z0, dtype=float)
