"""The semicircular stitch and sampled stitches from a file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import DescriptionError
from app.grasp import Stitch
from app.kinematics.se3 import quaternion_xyzw_from_matrix
from app.models import load_needle


def _tip_world(stitch: Stitch, needle_arc: float, r: float, s: float) -> np.ndarray:
    T = stitch.T_world_needle(np.array(s))
    tip = np.array([0.0, -r * np.cos(needle_arc), -r * np.sin(needle_arc)])
    return T[:3, :3] @ tip + T[:3, 3]


@pytest.mark.parametrize("needle_name", ["half-26mm", "three-eighths-19mm"])
def test_tip_goes_from_insertion_to_exit_under_the_tissue(needle_name: str) -> None:
    needle = load_needle(needle_name)
    r = needle.radius
    p_i, p_e = np.array([-r, 0.01, 0.02]), np.array([r, 0.01, 0.02])
    stitch = Stitch.semicircular(
        insertion_point=p_i,
        exit_point=p_e,
        tissue_normal=[0, 0, 1],
        needle=needle,
        T_world_base=np.eye(4),
        n_samples=41,
    )
    np.testing.assert_allclose(_tip_world(stitch, needle.arc, r, 0.0), p_i, atol=1e-12)
    np.testing.assert_allclose(_tip_world(stitch, needle.arc, r, 1.0), p_e, atol=1e-12)
    assert stitch.sweep_rad == pytest.approx(np.pi)
    assert _tip_world(stitch, needle.arc, r, 0.5)[2] == pytest.approx(0.02 - r)  # deepest under the tissue


def test_paper_centre_gives_a_slightly_smaller_turn(exp1) -> None:
    assert np.degrees(exp1.stitch.sweep_rad) == pytest.approx(178.958, abs=1e-3)


def test_velocities_match_finite_differences_of_the_poses(exp1) -> None:
    st = exp1.stitch
    h = 1e-6
    for s in (0.1, 0.5, 0.9):
        Tp, Tm = st.T_base_needle_at(np.array(s + h)), st.T_base_needle_at(np.array(s - h))
        v, w = st.twist_base_at(s)
        np.testing.assert_allclose(v[0], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-7)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ st.T_base_needle_at(np.array(s))[:3, :3].T
        np.testing.assert_allclose(w[0], [dR[2, 1], dR[0, 2], dR[1, 0]], atol=1e-6)


def test_radius_mismatch_is_refused() -> None:
    with pytest.raises(DescriptionError, match="radius"):
        Stitch.semicircular(
            insertion_point=[-0.02, 0, 0], exit_point=[0.02, 0, 0], tissue_normal=[0, 0, 1],
            needle=load_needle("half-26mm"), T_world_base=np.eye(4), n_samples=11,
        )  # fmt: skip


def test_sampled_trajectory_file_reproduces_the_semicircle(tmp_path: Path, port) -> None:
    st = port.stitch
    dense = st.T_world_needle(np.linspace(0, 1, 201))
    poses = [
        {"position_m": T[:3, 3].tolist(), "quaternion_xyzw": quaternion_xyzw_from_matrix(T[:3, :3]).tolist()}
        for T in dense
    ]
    path = tmp_path / "demo.json"
    path.write_text(json.dumps({"frame": "world", "poses": poses}))
    from app.grasp.stitch import load_trajectory_file

    sampled = Stitch.from_poses(load_trajectory_file(path), T_world_base=st.T_world_base, n_samples=st.n_samples)
    np.testing.assert_allclose(sampled.T_base_needle, st.T_base_needle, atol=1e-9)
    np.testing.assert_allclose(sampled.w_base, st.w_base, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("{", "not valid JSON"),
        ('{"frame": "world", "poses": []}', "poses"),
        ('{"frame": "tool", "poses": []}', "frame"),
    ],
)
def test_bad_trajectory_files_are_refused(tmp_path: Path, content: str, words: str) -> None:
    from app.grasp.stitch import load_trajectory_file

    path = tmp_path / "t.json"
    path.write_text(content)
    with pytest.raises(DescriptionError, match=words):
        load_trajectory_file(path)
