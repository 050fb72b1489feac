"""The study's stitch generator: deterministic for a seed, inside the description's ranges, and written out
to a study file that gives the same scenarios back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.errors import DescriptionError, UnknownNameError
from app.grasp.problem import GraspProblem, pose_matrix
from app.models.registry import load_needle
from app.study.generator import (
    StudyError,
    generate_stitches,
    load_study,
    load_study_file,
    stitch_scenario,
    write_study_file,
)

SAMPLE = 300  # stitches drawn for the range checks


@pytest.fixture(scope="module")
def study():  # type: ignore[no-untyped-def]
    return load_study()


@pytest.fixture(scope="module")
def stitches(study):  # type: ignore[no-untyped-def]
    return generate_stitches(study, 7, SAMPLE)


def test_the_same_seed_gives_the_same_stitches_and_k_is_a_prefix(study) -> None:  # type: ignore[no-untyped-def]
    a = generate_stitches(study, 3, 20)
    b = generate_stitches(study, 3, 5)
    assert [s.model_dump() for s in a[:5]] == [s.model_dump() for s in b]
    assert stitch_scenario(study, 3, 17).model_dump() == a[17].model_dump()
    other = generate_stitches(study, 4, 5)
    assert [s.stitch.insertion_point_m for s in other] != [s.stitch.insertion_point_m for s in b]


def test_every_real_needle_family_is_drawn(stitches) -> None:  # type: ignore[no-untyped-def]
    assert {s.needle for s in stitches} == {"half-17mm", "half-26mm", "three-eighths-19mm"}
    assert {s.limit_profile for s in stitches} == {"dvrk"}


def test_rcm_distance_port_tilt_and_entry_disc_are_in_range(stitches) -> None:  # type: ignore[no-untyped-def]
    tilts, distances, entries = [], [], []
    for s in stitches:
        T = pose_matrix(s.rcm_pose_world)
        rcm, shaft = T[:3, 3], -T[:3, 2]  # the shaft at zero joints points down the port axis
        foot = rcm + shaft * (-rcm[2] / shaft[2])  # where the port axis meets the tissue z = 0
        np.testing.assert_allclose(foot, 0.0, atol=1e-9)
        distances.append(float(np.linalg.norm(rcm - foot)))
        tilts.append(math.degrees(math.acos(float(-shaft @ np.array(s.stitch.tissue_normal)))))
        entries.append(float(np.linalg.norm(np.array(s.stitch.insertion_point_m) - foot)))
    assert min(distances) >= 0.08 and max(distances) <= 0.15 and max(distances) - min(distances) > 0.06
    assert min(tilts) >= 0.0 and max(tilts) <= 60.0 and max(tilts) - min(tilts) > 50.0
    assert max(entries) <= 0.03 and max(entries) > 0.025


def test_the_bite_is_fitted_to_the_needle_and_its_direction_spans_the_plane(stitches) -> None:  # type: ignore[no-untyped-def]
    directions = []
    for s in stitches:
        needle = load_needle(s.needle)
        p_i, p_e, c = (np.array(v) for v in (s.stitch.insertion_point_m, s.stitch.exit_point_m, s.stitch.centre_m))
        assert p_i[2] == 0.0 and p_e[2] == 0.0
        assert np.linalg.norm(p_e - p_i) == pytest.approx(2 * needle.radius * math.sin(needle.arc / 2), rel=1e-9)
        assert np.linalg.norm(p_i - c) == pytest.approx(needle.radius, rel=1e-9)
        assert np.linalg.norm(p_e - c) == pytest.approx(needle.radius, rel=1e-9)
        directions.append(math.atan2(*(p_e - p_i)[1::-1]))
    counts, _ = np.histogram(directions, bins=4, range=(-math.pi, math.pi))
    assert np.all(counts > SAMPLE / 8)  # uniform: about SAMPLE / 4 per quadrant


def test_every_stitch_builds_a_problem(stitches) -> None:  # type: ignore[no-untyped-def]
    for s in stitches[:10]:
        problem = GraspProblem.from_scenario(s)
        assert problem.stitch.n_samples == 51 and problem.stitch.duration_s == 2.0


def test_a_study_file_gives_each_stitch_back(tmp_path: Path, study, stitches) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "run.stitches.json"
    write_study_file(path, study, 7, stitches[:4])
    assert load_study_file(path, 2).model_dump() == stitches[2].model_dump()
    with pytest.raises(StudyError, match="index 4"):
        load_study_file(path, 4)


@pytest.mark.parametrize(
    "text, field",
    [("{", "<file>"), ("[]", "format"), ('{"format": "needleguide-study-stitches/1"}', "stitches")],
)
def test_a_study_file_that_does_not_parse_is_a_description_error(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DescriptionError) as err:
        load_study_file(path, 0)
    assert err.value.field == field


def test_a_stitch_with_a_bad_field_in_a_study_file_names_it(tmp_path: Path, study) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "s.json"
    write_study_file(path, study, 1, generate_stitches(study, 1, 1))
    data = json.loads(path.read_text())
    data["stitches"][0]["samples"] = 1
    path.write_text(json.dumps(data))
    with pytest.raises(DescriptionError, match="samples"):
        load_study_file(path, 0)


def test_bad_counts_needles_and_descriptions_are_refused(tmp_path: Path, study) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(StudyError):
        generate_stitches(study, 1, 0)
    with pytest.raises(UnknownNameError):
        generate_stitches(study, 1, 3, needle="no-such-needle")
    assert {s.needle for s in generate_stitches(study, 1, 6, needle="half-17mm")} == {"half-17mm"}
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\nneedles: [half-17mm]\nrcm_distance_m: [0.15, 0.08]\nport_tilt_deg: [0, 60]\n"
        "entry_disc_radius_m: 0.03\n"
    )
    with pytest.raises(DescriptionError, match="rcm_distance_m"):
        load_study(bad)
