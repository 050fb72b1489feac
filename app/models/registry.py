"""Load and validate the descriptions kept as data in ``robots/``.

Looks in ``$NEEDLEGUIDE_ROBOTS_DIR`` if set, else in the checkout's ``robots/`` folder, else in the
copy packaged with the wheel. Every loader returns a frozen, validated description or raises
:class:`app.errors.DescriptionError` / :class:`app.errors.UnknownNameError`.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from app.errors import DescriptionError, UnknownNameError
from app.models.descriptions import (
    MtmDescription,
    NeedleDescription,
    NeedleSet,
    PsmDescription,
    ScenarioDescription,
)

__all__ = [
    "list_scenarios",
    "load_mtm",
    "load_needle",
    "load_needles",
    "load_psm",
    "load_scenario",
    "load_scenario_file",
    "robots_dir",
    "validate",
]

M = TypeVar("M", bound=BaseModel)


def robots_dir() -> Path:
    """The folder holding the robot, needle and scenario descriptions."""
    env = os.environ.get("NEEDLEGUIDE_ROBOTS_DIR")
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[2] / "robots"
    if checkout.is_dir():
        return checkout
    return Path(__file__).resolve().parents[1] / "robots_data"


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DescriptionError(str(path), "<file>", f"cannot be read: {exc.strerror or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DescriptionError(str(path), "<file>", f"is not valid YAML: {exc}") from exc


def validate(model: type[M], data: Any, source: str) -> M:
    """Validate ``data`` against ``model``; the first problem becomes a :class:`DescriptionError`."""
    if not isinstance(data, dict):
        raise DescriptionError(source, "<root>", f"must be a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "<root>"
        problem = err["msg"].removeprefix("Value error, ")
        if problem.startswith("@") and ":" in problem:
            named, problem = problem[1:].split(":", 1)
            field = f"{field}.{named}" if field != "<root>" else named
            problem = problem.strip()
        raise DescriptionError(source, field, problem) from exc


def _load(model: type[M], path: Path) -> M:
    return validate(model, _read_yaml(path), str(path))


@cache
def load_psm(name: str = "psm_classic") -> PsmDescription:
    path = robots_dir() / f"{name}.yaml"
    if not path.is_file():
        raise UnknownNameError("robot", name, [p.stem for p in robots_dir().glob("psm*.yaml")])
    return _load(PsmDescription, path)


@cache
def load_mtm(name: str = "mtm_right") -> MtmDescription:
    path = robots_dir() / f"{name}.yaml"
    if not path.is_file():
        raise UnknownNameError("robot", name, [p.stem for p in robots_dir().glob("mtm*.yaml")])
    return _load(MtmDescription, path)


@cache
def load_needles() -> dict[str, NeedleDescription]:
    path = robots_dir() / "needles.yaml"
    needles = _load(NeedleSet, path).needles
    names = [n.name for n in needles]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise DescriptionError(str(path), "needles", f"duplicate names {duplicates}")
    return {n.name: n for n in needles}


def load_needle(name: str) -> NeedleDescription:
    needles = load_needles()
    if name not in needles:
        raise UnknownNameError("needle", name, list(needles))
    return needles[name]


def _scenario_paths() -> dict[str, Path]:
    return {p.stem: p for p in sorted((robots_dir() / "scenarios").glob("*.yaml"))}


def list_scenarios() -> list[ScenarioDescription]:
    """Every preset scenario, validated, in name order."""
    return [load_scenario(name) for name in _scenario_paths()]


@cache
def load_scenario(name: str) -> ScenarioDescription:
    paths = _scenario_paths()
    if name not in paths:
        raise UnknownNameError("scenario", name, list(paths))
    scenario = load_scenario_file(paths[name])
    if scenario.name != name:
        raise DescriptionError(str(paths[name]), "name", f"'{scenario.name}' must match the file name '{name}'")
    return scenario


def load_scenario_file(path: Path | str) -> ScenarioDescription:
    """Load a scenario from any path; its needle, robot and profile names are checked to exist."""
    path = Path(path)
    scenario = _load(ScenarioDescription, path)
    if scenario.needle not in load_needles():
        raise DescriptionError(
            str(path), "needle", f"unknown needle '{scenario.needle}'; known: {sorted(load_needles())}"
        )
    try:
        psm = load_psm(scenario.robot)
    except UnknownNameError as exc:
        raise DescriptionError(str(path), "robot", str(exc)) from exc
    if scenario.limit_profile not in psm.limit_profiles:
        raise DescriptionError(
            str(path),
            "limit_profile",
            f"unknown profile '{scenario.limit_profile}'; known: {sorted(psm.limit_profiles)}",
        )
    if scenario.stitch.trajectory_file is not None:
        traj = Path(scenario.stitch.trajectory_file)
        if not traj.is_absolute():
            traj = (path.parent / traj).resolve()
        if not traj.is_file():
            raise DescriptionError(str(path), "stitch.trajectory_file", f"file not found: {traj}")
    return scenario
