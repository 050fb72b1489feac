"""Descriptions load, validate, and bad files name the field and the problem."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from app.errors import DescriptionError, UnknownNameError
from app.models import list_scenarios, load_mtm, load_needle, load_needles, load_psm, load_scenario_file, robots_dir
from app.models.descriptions import NeedleSet, PsmDescription
from app.models.registry import validate

NEEDLES = [  # name, radius [m], arc [deg]: the registry table, checked row by row
    ("paper-sim", 0.11, 180.0),
    ("half-26mm", 0.026 / math.pi, 180.0),
    ("half-17mm", 0.017 / math.pi, 180.0),
    ("three-eighths-19mm", 0.019 / (0.75 * math.pi), 135.0),
]


@pytest.mark.parametrize(("name", "radius", "arc_deg"), NEEDLES)
def test_needle_table(name: str, radius: float, arc_deg: float) -> None:
    needle = load_needle(name)
    assert needle.radius == pytest.approx(radius, rel=1e-12)
    assert needle.arc == pytest.approx(math.radians(arc_deg))


def test_every_needle_is_in_the_table() -> None:
    assert sorted(load_needles()) == sorted(n for n, _, _ in NEEDLES)


def test_robots_load_with_both_limit_profiles() -> None:
    psm = load_psm()
    assert set(psm.limit_profiles) == {"paper", "dvrk"}
    assert psm.limit_profiles["paper"].limits["outer_roll"].si() == pytest.approx((-math.pi, math.pi))
    assert psm.limit_profiles["dvrk"].limits["outer_insertion"].si() == (0.0, 0.240)
    mtm = load_mtm()
    assert mtm.joints[0].name == "outer_yaw"
    assert len(mtm.friction_viscous) == 7


def test_every_scenario_validates() -> None:
    names = [s.name for s in list_scenarios()]
    assert {"paper-exp1", "paper-exp2", "sh26-port"} <= set(names)


def _psm_data() -> dict:
    return yaml.safe_load((robots_dir() / "psm_classic.yaml").read_text())


@pytest.mark.parametrize(
    ("mutate", "field", "words"),
    [
        (lambda d: d["joints"].pop(), "joints", "at least 6"),
        (
            lambda d: d["limit_profiles"]["paper"]["limits"]["outer_insertion"].update(unit="deg"),
            "limit_profiles",
            "prismatic",
        ),
        (
            lambda d: d["limit_profiles"]["paper"]["limits"]["outer_yaw"].update(lower=70.0),
            "limit_profiles.paper.limits.outer_yaw",
            "below upper",
        ),
        (
            lambda d: d["tool_tip"].update(rotation=[[1, 0, 0], [0, 1, 0], [0, 1, 0]]),
            "tool_tip.rotation",
            "orthonormal",
        ),
        (lambda d: d["joints"][0].update(alpha_deg="ninety"), "joints.0.alpha_deg", "number"),
        (lambda d: d["joints"][0].update(a_m=float("nan")), "joints.0.a_m", "finite"),
    ],
)
def test_bad_robot_file_names_field_and_problem(mutate, field: str, words: str) -> None:
    data = _psm_data()
    mutate(data)
    with pytest.raises(DescriptionError) as err:
        validate(PsmDescription, data, "psm.yaml")
    assert err.value.field.startswith(field)
    assert words in err.value.problem


def test_needle_needs_exactly_one_size() -> None:
    with pytest.raises(DescriptionError, match="exactly one of radius_m and arc_length_m"):
        validate(
            NeedleSet, {"needles": [{"name": "x", "arc_deg": 180, "radius_m": 0.01, "arc_length_m": 0.03}]}, "n.yaml"
        )


def _write_scenario(tmp_path: Path, **changes: object) -> Path:
    data = yaml.safe_load((robots_dir() / "scenarios" / "sh26-port.yaml").read_text())
    data.update(changes)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_scenario_with_unknown_needle_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError, match="unknown needle 'nope'"):
        load_scenario_file(_write_scenario(tmp_path, needle="nope"))


def test_scenario_with_unknown_profile_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError) as err:
        load_scenario_file(_write_scenario(tmp_path, limit_profile="fast"))
    assert err.value.field == "limit_profile"


def test_scenario_with_too_few_samples_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError) as err:
        load_scenario_file(_write_scenario(tmp_path, samples=2))
    assert err.value.field == "samples"


def test_malformed_yaml_is_a_description_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(DescriptionError, match="not valid YAML"):
        load_scenario_file(path)


def test_unknown_needle_name_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match="half-26mm"):
        load_needle("quarter")
