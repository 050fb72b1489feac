"""Eq. (5) grasp frames, eq. (6) grasp Jacobian, the tool-tip map and the projection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.errors import InvalidGraspError
from app.grasp import R_PAPER_TO_TIP, GraspManifold

HALF = GraspManifold(radius_m=0.01, arc_rad=np.pi)


def test_eq5_matches_the_paper_matrix_product() -> None:
    n, a, r = 0.3, 0.4, 0.01
    c, s = np.cos(n * np.pi), np.sin(n * np.pi)
    Tp = np.array([[1, 0, 0, 0], [0, s, c, -r * c], [0, -c, s, -r * s], [0, 0, 0, 1.0]])
    Tr = np.array([[np.cos(a), 0, np.sin(a), 0], [0, 1, 0, 0], [-np.sin(a), 0, np.cos(a), 0], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(HALF.T_needle_grasp([n, a]), Tp @ Tr, atol=1e-15)


def test_tangent_is_along_the_jaw_hinge_and_approach_is_normal_at_alpha_zero() -> None:
    h = 1e-7
    for n in (0.0, 0.3, 0.9):
        T = HALF.T_needle_tip([n, 0.0])
        tangent = (HALF.T_needle_tip([n + h, 0.0])[:3, 3] - HALF.T_needle_tip([n - h, 0.0])[:3, 3]) / (2 * h)
        tangent /= np.linalg.norm(tangent)
        np.testing.assert_allclose(T[:3, 0], tangent, atol=1e-7)  # x_tip along the needle
        np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # z_tip = needle normal
    np.testing.assert_allclose(np.linalg.det(R_PAPER_TO_TIP), 1.0)


def test_arc_endpoints_tail_and_tip() -> None:
    three_eighths = GraspManifold(radius_m=0.02, arc_rad=0.75 * np.pi)
    np.testing.assert_allclose(three_eighths.T_needle_grasp([0.0, 0.0])[:3, 3], [0, -0.02, 0], atol=1e-15)
    tip = three_eighths.T_needle_grasp([1.0, 0.0])[:3, 3]
    np.testing.assert_allclose(np.linalg.norm(tip), 0.02)
    assert np.arctan2(-tip[2], -tip[1]) == pytest.approx(0.75 * np.pi)


def test_grasp_jacobian_matches_finite_differences(rng) -> None:
    h = 1e-7
    for z in rng.uniform([0, -1.5], [1, 1.5], size=(20, 2)):
        Jg = HALF.grasp_jacobian(z)
        T0 = HALF.T_needle_grasp(z)
        for m in range(2):
            dz = np.zeros(2)
            dz[m] = h
            Tp, Tm = HALF.T_needle_grasp(z + dz), HALF.T_needle_grasp(z - dz)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T
            np.testing.assert_allclose(Jg[:3, m], v, atol=1e-8)
            np.testing.assert_allclose(Jg[3:, m], [dR[2, 1], dR[0, 2], dR[1, 0]], atol=1e-8)


@pytest.mark.parametrize("z", [[np.nan, 0.0], [0.5, np.inf], [-0.1, 0.0], [0.5, 2.0], [1.2, 0.0]])
def test_bad_grasps_raise_a_typed_error(z) -> None:
    with pytest.raises(InvalidGraspError):
        HALF.check(z)


@settings(max_examples=150, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-1.5, 1.5), st.booleans())
def test_projection_recovers_the_grasp(n: float, alpha: float, flipped: bool) -> None:
    T = HALF.T_needle_tip([n, alpha])
    if flipped:
        T[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    proj = HALF.project(T)
    np.testing.assert_allclose(proj.z, [n, alpha], atol=1e-9)
    assert proj.position_residual_m < 1e-12
    assert proj.angle_residual_rad < 1e-6
    assert proj.jaw_flipped == flipped


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-1.5, 1.5), st.booleans())
def test_projection_through_a_mid_jaw_grasp_recovers_the_grasp(n: float, alpha: float, flipped: bool) -> None:
    held = GraspManifold(radius_m=0.01, arc_rad=np.pi, grasp_distance_m=0.005)
    T = held.T_needle_tip([n, alpha])
    # The tool tip (hinge) is 5 mm back along the approach from the point held.
    np.testing.assert_allclose(T[:3, 3] + 0.005 * T[:3, 2], held.T_needle_held([n, alpha])[:3, 3], atol=1e-15)
    if flipped:
        T[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    proj = held.project(T)
    np.testing.assert_allclose(proj.z, [n, alpha], atol=1e-9)
    assert proj.position_residual_m < 1e-12 and proj.jaw_flipped == flipped
    assert HALF.project(T).position_residual_m == pytest.approx(0.005, abs=1e-9)  # a hinge grasp misses by d


def test_projection_says_whether_the_grasp_is_in_the_usable_range() -> None:
    usable = GraspManifold(radius_m=0.01, arc_rad=np.pi, n_min=0.15, n_max=0.7)
    assert usable.project(usable.T_needle_tip([0.4, 0.0])).in_range
    outside = usable.project(usable.T_needle_tip([0.05, 0.0]))
    assert outside.on_arc and not outside.in_range and outside.z[0] == pytest.approx(0.05)
    assert "too close to the swage" in str(usable.range_reason(0.05))
    assert "too close to the point" in str(usable.range_reason(0.9))
    with pytest.raises(InvalidGraspError, match=r"n in \[0.15, 0.7\]"):
        usable.check([0.9, 0.0])


def test_projection_reports_residuals_of_an_offset_pose() -> None:
    T = HALF.T_needle_tip([0.5, 0.2])
    T[:3, 3] += T[:3, 2] * 0.003  # 3 mm along the approach
    proj = HALF.project(T)
    assert proj.position_residual_m == pytest.approx(0.003, abs=2e-4)
