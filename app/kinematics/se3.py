"""Rigid-body helpers on batched numpy arrays (shape ``(..., 4, 4)`` / ``(..., 3, 3)``).

One quaternion order is used everywhere in NeedleGuide: ``[x, y, z, w]`` (as ROS), converted here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Array",
    "cross",
    "log_so3",
    "make_transform",
    "matrix_from_quaternion_xyzw",
    "matrix_from_rpy",
    "orientation_error",
    "quaternion_xyzw_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "transform_inverse",
]

Array = NDArray[Any]  # float arrays; shapes are given in the docstrings


def cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis, broadcasting (faster than ``np.cross`` on small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _rot(axis: int, angle: ArrayLike) -> Array:
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*angle.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(angle: ArrayLike) -> Array:
    return _rot(0, angle)


def rot_y(angle: ArrayLike) -> Array:
    return _rot(1, angle)


def rot_z(angle: ArrayLike) -> Array:
    return _rot(2, angle)


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> Array:
    """Extrinsic X-Y-Z angles [rad] (URDF convention): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def make_transform(rotation: ArrayLike, translation: ArrayLike) -> Array:
    rotation = np.asarray(rotation, dtype=float)
    translation = np.asarray(translation, dtype=float)
    out = np.zeros((*rotation.shape[:-2], 4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def transform_inverse(T: Array) -> Array:
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


# One matrix away from a half turn goes to Pinocchio's log3 (about 1 µs against 20 µs for the batched
# code below, which the 1 kHz simulator pays twice a period); the two agree to round-off (tested). Near a
# half turn the batched code's choice of axis sign decides, as before.
_ONE_MATRIX_MIN_COS = math.cos(math.pi - 1e-3)


def log_so3(R: Array) -> Array:
    """Rotation vector (axis * angle, angle in [0, pi]) of each rotation matrix."""
    if np.shape(R) == (3, 3):
        R = np.asarray(R, dtype=float)
        if (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0 > _ONE_MATRIX_MIN_COS:
            return np.asarray(pin.log3(R), dtype=float)
    trace = np.trace(R, axis1=-2, axis2=-1)
    cos_angle = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    vee = np.stack((R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), axis=-1)
    sin_angle = np.sin(angle)
    small = sin_angle < 1e-6
    scale = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * np.where(small, 1.0, sin_angle)))
    out = vee * scale[..., None]
    near_pi = (angle > np.pi - 1e-3) & small
    if np.any(near_pi):
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        Rn = R[near_pi]
        sym = (Rn + np.swapaxes(Rn, -1, -2)) / 2.0 - np.eye(3) * cos_angle[near_pi][..., None, None]
        col = np.argmax(np.linalg.norm(sym, axis=-2), axis=-1)
        axis = sym[np.arange(len(col)), :, col]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.sign(np.sum(axis * vee[near_pi], axis=-1))
        sign[sign == 0] = 1.0
        out[near_pi] = axis * (sign * angle[near_pi])[..., None]
    return out


def orientation_error(R_desired: Array, R_actual: Array) -> Array:
    """Rotation vector taking ``R_actual`` to ``R_desired``, in the base frame: log(R_d R_a^T)."""
    return log_so3(R_desired @ np.swapaxes(R_actual, -1, -2))


def quaternion_xyzw_from_matrix(R: Array) -> Array:
    """Unit quaternion [x, y, z, w] with w >= 0 of each rotation matrix.

    Shepperd's method: the largest of |w|, |x|, |y|, |z| is taken from the diagonal and the others
    from off-diagonal sums, so half turns (w = 0) keep the relative signs of x, y, z.
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    candidates = np.stack((trace, m00, m11, m22), axis=-1)
    pick = np.argmax(candidates, axis=-1)
    q = np.empty((*R.shape[:-2], 4))
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    # w largest
    s = np.sqrt(np.maximum(1.0 + trace, 1e-300)) * 2.0
    qw = np.stack(((r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, s / 4.0), axis=-1)
    # x largest
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    qx = np.stack((s / 4.0, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s), axis=-1)
    # y largest
    s = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    qy = np.stack(((r01 + r10) / s, s / 4.0, (r12 + r21) / s, (r02 - r20) / s), axis=-1)
    # z largest
    s = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    qz = np.stack(((r02 + r20) / s, (r12 + r21) / s, s / 4.0, (r10 - r01) / s), axis=-1)
    for k, cand in enumerate((qw, qx, qy, qz)):
        mask = pick == k
        q[mask] = cand[mask]
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_from_quaternion_xyzw(q: ArrayLike) -> Array:
    """Rotation matrix of each quaternion [x, y, z, w]; the quaternion is normalised first."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(norm < 1e-9):
        raise ValueError("quaternion must be finite and non-zero")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    return np.stack(
        (
            np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)), axis=-1),
            np.stack((2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)), axis=-1),
            np.stack((2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)), axis=-1),
        ),
        axis=-2,
    )
