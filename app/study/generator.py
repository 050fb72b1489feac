"""Seeded, deterministic stitches of realistic suturing geometry, from a study description
(``robots/studies/*.yaml``).

World frame: the tissue surface is z = 0 with normal +z; the port axis runs from the RCM down to its foot
at the origin. Per stitch (each range uniform):

* a needle from the description's list (equal weights);
* the RCM at distance D from the foot, along a port axis tilted by theta from the tissue normal (the
  RCM's -z axis, the shaft at zero joints, points at the foot, as in ``robots/scenarios/sh26-port.yaml``);
* the insertion point uniform over the area of a disc of the given radius around the foot;
* the stitch direction phi uniform in the tissue plane; the bite is the needle's chord
  2 r sin(theta_a / 2), its centre r cos(theta_a / 2) above the bite's midpoint (a 1/2-circle needle's
  centre lies on the tissue, a 3/8-circle's above it), so insertion and exit lie on the arc's ends.

Stitch i is drawn from its own generator seeded by (seed, i): the first K stitches of a study are the same
whatever K, and any stitch can be made alone.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.errors import DescriptionError, NeedleGuideError
from app.models.descriptions import ScenarioDescription
from app.models.registry import _read_yaml, load_needle, robots_dir, validate

__all__ = [
    "STUDY_FILE_FORMAT",
    "StudyDescription",
    "StudyError",
    "generate_stitches",
    "load_study",
    "load_study_file",
    "stitch_scenario",
    "write_study_file",
]

STUDY_FILE_FORMAT = "needleguide-study-stitches/1"  # the "format" of a written study file
Range = Annotated[list[float], Field(min_length=2, max_length=2)]


class StudyError(NeedleGuideError, ValueError):
    """A study was asked for with bad input (stitch count, needle, index)."""


class StudyDescription(BaseModel):
    """The ranges a study draws its stitches from (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: str = Field(min_length=1)
    description: str = ""
    needles: list[str] = Field(min_length=1)
    rcm_distance_m: Range
    port_tilt_deg: Range
    stitch_direction_deg: Range = [0.0, 360.0]
    entry_disc_radius_m: float = Field(ge=0.0, le=0.2)
    limit_profile: str = "dvrk"
    samples: int = Field(default=51, ge=3, le=2001)
    duration_s: float = Field(default=2.0, gt=0.0, le=600.0)

    @model_validator(mode="after")
    def _ranges(self) -> StudyDescription:
        for field in ("rcm_distance_m", "port_tilt_deg", "stitch_direction_deg"):
            lo, hi = getattr(self, field)
            if not lo <= hi:
                raise ValueError(f"@{field}: must be [lower, upper] with lower <= upper, got {[lo, hi]}")
        if not self.rcm_distance_m[0] > 0.0:
            raise ValueError("@rcm_distance_m: the RCM must lie above the tissue (distance > 0)")
        if not (self.port_tilt_deg[0] >= 0.0 and self.port_tilt_deg[1] < 90.0):
            raise ValueError("@port_tilt_deg: the tilt must lie in [0, 90) deg")
        return self


def load_study(name_or_path: str | Path = "default") -> StudyDescription:
    """A study description by preset name (``robots/studies/<name>.yaml``) or path; its needles must exist
    (:class:`app.errors.UnknownNameError` otherwise)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = robots_dir() / "studies" / f"{name_or_path}.yaml"
    study = validate(StudyDescription, _read_yaml(path), str(path))
    for needle in study.needles:
        load_needle(needle)
    return study


def _uniform(rng: np.random.Generator, bounds: list[float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def stitch_scenario(study: StudyDescription, seed: int, index: int) -> ScenarioDescription:
    """Stitch ``index`` of the study under ``seed``, as a scenario."""
    rng = np.random.default_rng([int(seed), int(index)])
    needle_name = study.needles[int(rng.integers(len(study.needles)))]
    distance_m = _uniform(rng, study.rcm_distance_m)
    tilt_rad = math.radians(_uniform(rng, study.port_tilt_deg))
    phi_rad = math.radians(_uniform(rng, study.stitch_direction_deg))
    entry_r_m = study.entry_disc_radius_m * math.sqrt(float(rng.uniform()))
    entry_angle_rad = float(rng.uniform(0.0, 2.0 * math.pi))
    needle = load_needle(needle_name)
    half_arc = needle.arc / 2.0
    bite_m = 2.0 * needle.radius * math.sin(half_arc)
    entry = np.array([entry_r_m * math.cos(entry_angle_rad), entry_r_m * math.sin(entry_angle_rad), 0.0])
    exit_ = entry + bite_m * np.array([math.cos(phi_rad), math.sin(phi_rad), 0.0])
    centre = (entry + exit_) / 2.0 + np.array([0.0, 0.0, needle.radius * math.cos(half_arc)])
    rcm = distance_m * np.array([0.0, math.sin(tilt_rad), math.cos(tilt_rad)])
    data: dict[str, Any] = {
        "name": f"{study.name}-s{seed}-{index:05d}",
        "description": (
            f"{needle_name}, bite {bite_m * 1e3:.1f} mm at {math.degrees(phi_rad):.1f} deg, "
            f"RCM {distance_m * 1e2:.1f} cm from the port axis' foot at {math.degrees(tilt_rad):.1f} deg, "
            f"entry {entry_r_m * 1e3:.1f} mm from the foot"
        ),
        "needle": needle_name,
        "limit_profile": study.limit_profile,
        "samples": study.samples,
        "stitch": {
            "insertion_point_m": entry.tolist(),
            "exit_point_m": exit_.tolist(),
            "centre_m": centre.tolist(),
            "tissue_normal": [0.0, 0.0, 1.0],
            "duration_s": study.duration_s,
        },
        "rcm_pose_world": {"position_m": rcm.tolist(), "rpy_deg": [-math.degrees(tilt_rad), 0.0, 0.0]},
        "z0": [1.0 / 3.0, 0.0],
    }
    return validate(ScenarioDescription, data, f"study {study.name}, seed {seed}, stitch {index}")


def generate_stitches(
    study: StudyDescription, seed: int, count: int, needle: str | None = None
) -> list[ScenarioDescription]:
    """The first ``count`` stitches of the study under ``seed`` (only ``needle``'s, when given: the study's
    needle list narrowed to it)."""
    if count <= 0:
        raise StudyError(f"the number of stitches must be a positive integer, got {count}")
    if needle is not None:
        load_needle(needle)
        study = study.model_copy(update={"needles": [needle], "name": f"{study.name}-{needle}"})
    return [stitch_scenario(study, seed, i) for i in range(count)]


def write_study_file(path: Path, study: StudyDescription, seed: int, stitches: list[ScenarioDescription]) -> None:
    """Every stitch of a run in one JSON file, so that ``cost``/``optimise --study FILE --index I`` re-run one."""
    payload = {
        "format": STUDY_FILE_FORMAT,
        "study": study.model_dump(),
        "seed": seed,
        "stitches": [s.model_dump() for s in stitches],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")


def load_study_file(path: Path | str, index: int) -> ScenarioDescription:
    """Stitch ``index`` of a study file (:class:`app.errors.DescriptionError` if the file does not parse)."""
    source = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise DescriptionError(source, "<file>", f"cannot be read: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise DescriptionError(source, "<file>", f"is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != STUDY_FILE_FORMAT:
        raise DescriptionError(source, "format", f"must be {STUDY_FILE_FORMAT!r}")
    stitches = data.get("stitches")
    if not isinstance(stitches, list):
        raise DescriptionError(source, "stitches", "must be a list of scenarios")
    if not 0 <= index < len(stitches):
        raise StudyError(f"stitch index {index} is outside the study file's 0..{len(stitches) - 1}")
    scenario = validate(ScenarioDescription, stitches[index], f"{source}: stitches[{index}]")
    load_needle(scenario.needle)
    return scenario
