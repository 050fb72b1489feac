"""The law's compiled linear algebra against numpy's LAPACK: the smallest eigenvalue, the damped
pseudo-inverse (undamped, damped near a singularity, and at rank loss) and the safety filter's cap."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.control.impedance import damped_pseudo_inverse, smallest_eigenvalue
from app.control.safety import SafetyLimits, WrenchSafetyFilter, all_finite
from app.kinematics.mtm import wrench_from_analytic_in, wrench_to_analytic_in

THRESHOLD, MAX_DAMPING = 0.02, 0.05


def _reference_pinv(J: np.ndarray) -> np.ndarray:
    """The formula of damped_pseudo_inverse's docstring with numpy's SVD and inverse."""
    s_min = float(np.linalg.svd(J, compute_uv=False)[-1])
    JJt = J @ J.T
    if s_min < THRESHOLD:
        JJt = JJt + MAX_DAMPING**2 * (1.0 - (s_min / THRESHOLD) ** 2) * np.eye(J.shape[0])
    return J.T @ np.linalg.inv(JJt)


def _jacobian(seed: int, s_min: float) -> np.ndarray:
    """A 6x7 matrix with singular values spread in [s_min, 2] (the MTM's are ~0.01-1)."""
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    s = np.sort(rng.uniform(s_min, 2.0, size=6))[::-1]
    s[-1] = s_min
    return U @ np.diag(s) @ V[:6, :]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s_min=st.sampled_from([1.0, 0.3, 0.05, 0.019, 0.005, 1e-4, 0.0]))
def test_damped_pseudo_inverse_matches_numpy(seed: int, s_min: float) -> None:
    J = _jacobian(seed, s_min)
    eig = smallest_eigenvalue(J @ J.T)
    assert abs(eig - s_min**2) <= 1e-12 * 4.0 + 1e-14
    np.testing.assert_allclose(damped_pseudo_inverse(J, THRESHOLD, MAX_DAMPING), _reference_pinv(J), rtol=0, atol=1e-8)


def test_undamped_pseudo_inverse_is_a_right_inverse() -> None:
    J = _jacobian(3, 0.5)
    np.testing.assert_allclose(J @ damped_pseudo_inverse(J, THRESHOLD, MAX_DAMPING), np.eye(6), atol=1e-12)


def test_smallest_eigenvalue_of_a_known_spectrum() -> None:
    rng = np.random.default_rng(5)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    values = np.array([3.0, -0.5, 1e-9, 2.0, 0.25, 7.0])
    assert abs(smallest_eigenvalue(Q @ np.diag(values) @ Q.T) - (-0.5)) < 1e-13
    assert smallest_eigenvalue(np.diag([4.0, 2.0, 9.0])) == 2.0


@settings(max_examples=100, deadline=None)
@given(phi=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), w=st.lists(st.floats(-5, 5), min_size=6, max_size=6))
def test_analytic_wrench_maps_are_inverse(phi: list[float], w: list[float]) -> None:
    from app.kinematics.mtm import rotvec_jacobian_inverse

    E = np.eye(6)
    E[3:, 3:] = rotvec_jacobian_inverse(np.array(phi))
    w_arr = np.array(w)
    w_A = wrench_to_analytic_in(E, w_arr)
    np.testing.assert_allclose(w_A, np.linalg.solve(E.T, w_arr), atol=1e-9)
    np.testing.assert_allclose(wrench_from_analytic_in(E, w_A), w_arr, atol=1e-9)


def test_all_finite_sees_nan_and_inf_anywhere() -> None:
    T = np.eye(4)
    assert all_finite(T)
    for bad in (np.nan, np.inf, -np.inf):
        T2 = T.copy()
        T2[2, 1] = bad
        assert not all_finite(T2)
    assert not all_finite(np.asfortranarray(np.full((3, 3), np.nan)))


def test_filter_caps_by_norm_keeping_direction() -> None:
    limits = SafetyLimits(force_cap_N=3.0, torque_cap_Nm=0.1, force_rate_N_per_s=1e9, torque_rate_Nm_per_s=1e9)
    f = WrenchSafetyFilter(limits)
    out = f.apply(np.array([6.0, 8.0, 0.0, 0.0, 0.3, 0.4]), input_stamp_s=0.0, now_s=0.0)
    np.testing.assert_allclose(out.wrench_world, [1.8, 2.4, 0.0, 0.0, 0.06, 0.08], atol=1e-12)
    assert out.status == "capped"
