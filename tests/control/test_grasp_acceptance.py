"""Grasp acceptance: projection onto the manifold, capture tolerance, refusal messages, stitch outcome."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from app.control.errors import GraspRefused, InvalidTeleoperationInput
from app.control.grasp_acceptance import (
    CaptureTolerance,
    RefusalReason,
    accept_grasp,
    attempt_grasp,
)
from app.grasp import GraspProblem
from app.grasp.manifold import R_JAW_FLIP
from app.sim.episode import psm_grasp_pose


def _tool_pose(port: GraspProblem, z: np.ndarray) -> np.ndarray:
    return port.stitch.T_base_needle_at(0.0) @ port.manifold.T_needle_tip(z)


def test_pose_on_the_manifold_is_accepted_with_its_z(port: GraspProblem, rng: np.random.Generator) -> None:
    T_bn = port.stitch.T_base_needle_at(0.0)
    for _ in range(20):
        z = rng.uniform([0.15, -1.2], [0.7, 1.2])  # the usable range of the 26 mm needle
        flip = bool(rng.integers(2))
        T = _tool_pose(port, z)
        if flip:
            T[:3, :3] = T[:3, :3] @ R_JAW_FLIP
        result = accept_grasp(port.manifold, T_bn, T)
        assert result.accepted and result.refusals == ()
        np.testing.assert_allclose(result.z_taken, z, atol=1e-9)
        assert result.jaw_flipped == flip
        assert result.position_residual_m < 1e-12 and result.angle_residual_rad < 1e-6
        assert result.message.startswith("accepted")


def test_a_grasp_on_the_needle_outside_its_usable_range_is_refused_with_that_reason(port: GraspProblem) -> None:
    T_bn = port.stitch.T_base_needle_at(0.0)
    for n, side in ((0.05, "swage"), (0.9, "point")):
        result = accept_grasp(port.manifold, T_bn, _tool_pose(port, np.array([n, 0.0])))
        assert result.refusals == (RefusalReason.OUT_OF_RANGE,) and result.between_jaws
        assert result.z_taken[0] == pytest.approx(n, abs=1e-9)
        assert "outside the usable grasp range n in [0.15, 0.7]" in result.message and side in result.message
        with pytest.raises(GraspRefused, match="usable grasp range"):
            result.raise_if_refused()
    refused = attempt_grasp(port, T_bn, _tool_pose(port, np.array([0.9, 0.0])), np.zeros(6))
    assert not refused.acceptance.accepted and refused.execution is None
    # A fraction of a millimetre past the range's end counts as at the end (0.26 mm along the 26 mm arc).
    edge = accept_grasp(port.manifold, T_bn, _tool_pose(port, np.array([0.14, 0.2])))
    assert edge.accepted and edge.z_taken[0] == pytest.approx(0.15) and edge.position_residual_mm < 1e-9
    beyond = accept_grasp(port.manifold, T_bn, _tool_pose(port, np.array([0.12, 0.2])))  # 0.78 mm past it
    assert beyond.refusals == (RefusalReason.OUT_OF_RANGE,)


def test_within_tolerance_accepted_beyond_refused_with_distances(port: GraspProblem, rng: np.random.Generator) -> None:
    T_bn = port.stitch.T_base_needle_at(0.0)
    z = np.array([0.4, 0.2])
    T = _tool_pose(port, z)
    normal = T_bn[:3, 0]  # the needle plane's normal: moving along it leaves the arc by exactly that much
    for offset_mm, ok in ((1.5, True), (3.0, False)):
        T_off = T.copy()
        T_off[:3, 3] += offset_mm * 1e-3 * normal
        result = accept_grasp(port.manifold, T_bn, T_off)
        assert result.position_residual_mm == pytest.approx(offset_mm, abs=0.05)
        assert result.accepted is ok
        if not ok:
            assert result.refusals == (RefusalReason.POSITION,)
            assert f"{offset_mm:.2f} mm > 2.00 mm" in result.message
            with pytest.raises(GraspRefused, match="position"):
                result.raise_if_refused()
    # Turn the tool about the needle normal (not about the tangent, which would just change alpha).
    axis = T[:3, 1]  # y_tip, normal to the tangent
    for angle_deg, ok in ((8.0, True), (14.0, False)):
        T_rot = T @ port.manifold.T_tip_grasp  # turned about the point held, d along the jaws
        T_rot[:3, :3] = pin.exp3(math.radians(angle_deg) * axis) @ T[:3, :3]
        T_rot = T_rot @ np.linalg.inv(port.manifold.T_tip_grasp)
        result = accept_grasp(port.manifold, T_bn, T_rot)
        assert result.angle_residual_deg == pytest.approx(angle_deg, abs=0.5)
        assert result.accepted is ok
        if not ok:
            assert RefusalReason.ANGLE in result.refusals and "deg > 10.0 deg" in result.message
    tight = accept_grasp(port.manifold, T_bn, T, CaptureTolerance(position_m=1e-4, angle_rad=1e-3))
    assert tight.accepted  # exactly on the manifold
    with pytest.raises(InvalidTeleoperationInput, match="positive"):
        CaptureTolerance(position_m=0.0)


def test_accepted_grasp_runs_the_stitch_on_the_psm_branch(port: GraspProblem) -> None:
    T_bn = port.stitch.T_base_needle_at(0.0)
    z_good = np.array([0.2, -0.366])  # near the optimum of sh26-port: a clean stitch
    T, q = psm_grasp_pose(port, z_good, T_bn)
    attempt = attempt_grasp(port, T_bn, T, q)
    assert attempt.acceptance.accepted and attempt.execution is not None
    summary = attempt.summary()
    assert summary["stitch"] is not None
    np.testing.assert_allclose(attempt.execution.plan.q[0], q, atol=1e-9)  # the stitch starts where the PSM is
    assert summary["stitch"]["joint_limit_hit"] is False  # type: ignore[index]
    assert max(summary["stitch"]["max_joint_speed"]) < 10.0  # type: ignore[index]

    T_bad, q_bad = psm_grasp_pose(port, np.array([0.15, 0.6]), T_bn)  # accepted, but its stitch saturates joint 6
    bad = attempt_grasp(port, T_bn, T_bad, q_bad)
    assert bad.acceptance.accepted and bad.execution is not None
    assert bad.execution.run.joint_limit_hit and bad.execution.run.saturated_joints == [6]
    assert bad.summary()["stitch"]["planned_infeasible_reason"].startswith("joint 6")  # type: ignore[index]

    T_far = T.copy()
    T_far[:3, 3] += 0.01 * T_bn[:3, 0]
    refused = attempt_grasp(port, T_bn, T_far, q)
    assert not refused.acceptance.accepted and refused.execution is None
    assert refused.summary()["stitch"] is None
    assert refused.acceptance.position_residual_mm == pytest.approx(10.0, abs=0.1)
