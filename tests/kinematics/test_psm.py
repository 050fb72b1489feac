"""PSM kinematics against an independent DH product, Pinocchio and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.kinematics import IkCode
from app.models import TOOL_TIP_FRAME
from tests.conftest import random_q

# The dVRK's modified-DH table (sawIntuitiveResearchKit share/kinematic/PSM.json), typed in again here
# on purpose: an independent oracle.
DH = [  # alpha, a, theta offset, d offset, prismatic
    (math.pi / 2, 0.0, math.pi / 2, 0.0, False),
    (-math.pi / 2, 0.0, -math.pi / 2, 0.0, False),
    (math.pi / 2, 0.0, 0.0, -0.4318, True),
    (0.0, 0.0, 0.0, 0.4162, False),
    (-math.pi / 2, 0.0, -math.pi / 2, 0.0, False),
    (-math.pi / 2, 0.0091, -math.pi / 2, 0.0, False),
]
TOOL = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _t(x: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def reference_fk(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for qi, (alpha, a, th, d, prismatic) in zip(q, DH, strict=True):
        theta, dist = (th, qi + d) if prismatic else (qi + th, d)
        T = T @ _rx(alpha) @ _t(a, 0) @ _rz(theta) @ _t(0, dist)
    return T @ TOOL


def test_fk_matches_independent_dh_product(kin, rng) -> None:
    q = random_q(rng, 200)
    T = kin.fk(q)
    for i in range(len(q)):
        np.testing.assert_allclose(T[i], reference_fk(q[i]), atol=1e-12, rtol=0)


def test_fk_matches_pinocchio_model(kin, psm_model, rng) -> None:
    data = psm_model.createData()
    frame = psm_model.getFrameId(TOOL_TIP_FRAME)
    for q in random_q(rng, 50):
        pin.framesForwardKinematics(psm_model, data, q)
        np.testing.assert_allclose(data.oMf[frame].homogeneous, kin.fk(q), atol=1e-12, rtol=0)


def test_zero_configuration_puts_tip_on_minus_z(kin) -> None:
    q3 = 0.12
    T = kin.fk(np.array([0, 0, q3, 0, 0, 0.0]))
    np.testing.assert_allclose(T[:3, 3], [0, 0, -(q3 - 0.0065)], atol=1e-12)


def test_jacobian_matches_finite_differences_and_pinocchio(kin, psm_model, rng) -> None:
    data = psm_model.createData()
    frame = psm_model.getFrameId(TOOL_TIP_FRAME)
    h = 1e-7
    for q in random_q(rng, 30):
        J = kin.jacobian(kin.frames(q))
        J_pin = pin.computeFrameJacobian(psm_model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J, J_pin, atol=1e-12)
        T0 = kin.fk(q)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            Tp, Tm = kin.fk(q + dq), kin.fk(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T
            w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose(J[:3, i], v, atol=1e-7)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-7)


def test_jacobian_derivative_matches_finite_differences(kin, rng) -> None:
    h = 1e-6
    for q in random_q(rng, 20):
        F = kin.frames(q)
        dJ = kin.jacobian_derivative(F, kin.jacobian(F))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            fd = (kin.jacobian(kin.frames(q + dq)) - kin.jacobian(kin.frames(q - dq))) / (2 * h)
            np.testing.assert_allclose(dJ[i], fd, atol=1e-8)


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[..., [0, 1, 3, 4, 5]] = (d[..., [0, 1, 3, 4, 5]] + np.pi) % (2 * np.pi) - np.pi
    return d


def test_ik_inverts_fk_to_1e9(kin, rng) -> None:
    q = random_q(rng, 2000)
    q[:, 4] = np.clip(q[:, 4], -1.3, 1.3)
    sol = kin.ik(kin.fk(q))
    assert np.all(sol.ok)
    assert np.max(np.abs(_angle_diff(sol.q, q))) < 1e-9
    assert np.max(np.abs(kin.fk(sol.q)[:, :3, 3] - kin.fk(q)[:, :3, 3])) < 1e-9


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
)
def test_ik_round_trip_property(kin, unit: list[float]) -> None:
    lo = np.array([-1.5, -0.9, 0.03, -np.pi, -1.5, -1.5])
    hi = np.array([1.5, 0.9, 0.24, np.pi, 1.5, 1.5])
    q = lo + (np.array(unit) + 1.0) / 2.0 * (hi - lo)
    sol = kin.ik(kin.fk(q))
    assert sol.ok
    np.testing.assert_allclose(kin.fk(sol.q), kin.fk(q), atol=1e-9)


def test_wrist_flipped_solution_reaches_pose_turned_about_approach(kin) -> None:
    """q4 + pi with -q5 (and q6 mirrored) reaches the same point turned by pi about z_tip."""
    q = np.array([0.2, -0.3, 0.15, 0.4, 0.5, -0.3])
    T = kin.fk(q)
    flipped = T.copy()
    flipped[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    sol = kin.ik(flipped)
    assert sol.ok
    np.testing.assert_allclose(kin.fk(sol.q), flipped, atol=1e-12)
    assert abs(abs(sol.q[3] - q[3]) - np.pi) < 1e-9
    assert abs(sol.q[4] + q[4]) < 1e-9


@pytest.mark.parametrize(
    ("position", "code"),
    [([0.0, 0.0, -0.0005], IkCode.NEAR_RCM), ([np.nan, 0.0, -0.1], IkCode.NOT_FINITE)],
)
def test_unreachable_targets_are_reported(kin, position, code) -> None:
    T = np.eye(4)
    T[:3, 3] = position
    sol = kin.ik(T)
    assert int(sol.code) == code
    assert np.all(np.isnan(sol.q))
