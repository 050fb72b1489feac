"""Rotation helpers: quaternion round trips (half turns included) and the rotation log."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.kinematics.se3 import log_so3, matrix_from_quaternion_xyzw, quaternion_xyzw_from_matrix, rot_x, rot_z

unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(unit, unit, unit, unit)
def test_quaternion_round_trip(x: float, y: float, z: float, w: float) -> None:
    q = np.array([x, y, z, w])
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    R = matrix_from_quaternion_xyzw(q)
    np.testing.assert_allclose(matrix_from_quaternion_xyzw(quaternion_xyzw_from_matrix(R)), R, atol=1e-12)


def test_half_turns_keep_their_axis_signs() -> None:
    for axis in ([1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [1.0, -2.0, 3.0]):
        a = np.array(axis) / np.linalg.norm(axis)
        R = 2 * np.outer(a, a) - np.eye(3)  # a half turn about a
        q = quaternion_xyzw_from_matrix(R)
        np.testing.assert_allclose(np.abs(q[:3] @ a), 1.0, atol=1e-12)
        np.testing.assert_allclose(matrix_from_quaternion_xyzw(q), R, atol=1e-12)


def test_log_so3_near_and_at_pi() -> None:
    for angle in (0.0, 1e-8, 0.3, np.pi - 1e-5, np.pi):
        R = rot_z(angle) @ rot_x(0.0)
        np.testing.assert_allclose(np.abs(log_so3(R)), [0.0, 0.0, angle], atol=1e-7)


@settings(max_examples=300, deadline=None)
@given(unit, unit, unit, st.floats(0.0, np.pi, allow_nan=False), st.floats(-1e-12, 1e-12, allow_nan=False))
def test_log_so3_of_one_matrix_equals_the_batched_rotation_log(
    x: float, y: float, z: float, angle: float, skew: float
) -> None:
    """One matrix takes a faster path (Pinocchio's log3); a batch of one takes the general one."""
    axis = np.array([x, y, z])
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-3 else np.array([0.0, 0.0, 1.0])
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    R = np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K  # Rodrigues
    R = R + skew  # off the rotation group by round-off, as a product of rotations is
    one, batched = log_so3(R), log_so3(R[None])[0]
    np.testing.assert_allclose(one, batched, atol=1e-10)
    if angle < np.pi - 1e-3:
        np.testing.assert_allclose(one, axis * angle, atol=1e-8)
