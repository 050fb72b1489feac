"""H(z) and its exact gradient: finite differences, an independent numpy reference, branches."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InvalidGraspError
from app.grasp import Branch, GraspProblem
from app.grasp.manifold import R_JAW_FLIP


def reference_H(problem: GraspProblem, z: np.ndarray, branch: Branch) -> float:
    """Eqs. (8)-(11) written directly with the numpy kinematics (an independent oracle), the task being the
    grasp point's (d along the jaws from the tool tip) and x_hat normalised with the cost's task length L."""
    st, kin, lim = problem.stitch, problem.kin, problem.limits
    T_nt = problem.manifold.T_needle_tip(z)
    if branch.jaw_flipped:
        T_nt[:3, :3] = T_nt[:3, :3] @ R_JAW_FLIP
    T = st.T_base_needle @ T_nt
    sol = kin.ik(T)
    assert np.all(sol.ok)
    q = sol.q.copy()
    q[:, [0, 3, 4, 5]] = np.unwrap(q[:, [0, 3, 4, 5]], axis=0)
    q[:, 3] += 2 * np.pi * branch.roll_turns
    assert np.all((q > lim.lower) & (q < lim.upper))
    rng = lim.upper - lim.lower
    h_j = np.sum(rng**2 / ((lim.upper - q) * (q - lim.lower)), axis=1) / problem.scenario.cost.joint_limit_lambda
    J = kin.jacobian(kin.frames(q))
    p_grasp = T[:, :3, 3] + problem.manifold.grasp_distance_m * T[:, :3, 2]
    J[:, :3, :] += np.cross(J[:, 3:, :], (p_grasp - T[:, :3, 3])[:, :, None], axis=1)  # v_g = v + w x (p_g - p)
    v = st.v_base + np.cross(st.w_base, p_grasp - st.T_base_needle[:, :3, 3])
    x = np.concatenate((v, st.w_base), axis=1)
    L = 1.0 if problem.cost.task_length_m is None else problem.cost.task_length_m
    x_hat = x / np.sqrt(np.sum(v**2, axis=1) / L**2 + np.sum(st.w_base**2, axis=1))[:, None]
    h_s = np.array([x_hat[k] @ np.linalg.inv(J[k] @ J[k].T) @ x_hat[k] for k in range(len(q))])
    return float(np.trapezoid(h_j + problem.scenario.cost.manipulability_weight * h_s, st.s))


def _feasible_grasps(problem: GraspProblem, rng: np.random.Generator, count: int) -> np.ndarray:
    m = problem.manifold
    z = rng.uniform(m.lower, m.upper, size=(4000, 2))
    batch = problem.cost.evaluate(z)
    good = z[batch.feasible]
    assert len(good) >= count, "the scenario should have many feasible grasps"
    return good[:count]


# The paper's hinge grasp with its plain x_hat; the instrument's mid-jaw grasp with both task lengths.
TASKS = [("paper-exp1", None), ("sh26-port", None), ("sh26-port", "needle_radius"), ("sh26-demo", "needle_radius")]


@pytest.mark.parametrize(("scenario", "task_length"), TASKS)
def test_kernel_matches_the_numpy_reference(scenario: str, task_length: str | None, rng) -> None:
    problem = GraspProblem.from_name(scenario).with_task_length(task_length)
    for z in _feasible_grasps(problem, rng, 10):
        batch = problem.cost.evaluate(z)
        branch = batch.branch(0)
        assert branch is not None
        assert batch.H[0] == pytest.approx(reference_H(problem, z, branch), rel=1e-10)


@pytest.mark.parametrize(("scenario", "task_length"), TASKS)
def test_gradient_matches_central_differences(scenario: str, task_length: str | None, rng) -> None:
    problem = GraspProblem.from_name(scenario).with_task_length(task_length)
    cost = problem.cost
    h = 1e-6
    checked = 0
    for z in _feasible_grasps(problem, rng, 60):
        batch = cost.evaluate(z, grad=True)
        assert batch.grad is not None
        fd = np.zeros(2)
        for m in range(2):
            dz = np.zeros(2)
            dz[m] = h
            quad = cost.evaluate([z + dz, z - dz, z + dz / 2, z - dz / 2])
            if not np.all(quad.feasible) or len({quad.branch(i) for i in range(4)} | {batch.branch(0)}) != 1:
                break  # a branch switch or the feasible boundary within h: not a smooth point
            # Richardson extrapolation of central differences: O(h^4), so the barrier's
            # curvature near a limit does not pollute the check.
            d_h = (quad.H[0] - quad.H[1]) / (2 * h)
            d_h2 = (quad.H[2] - quad.H[3]) / h
            fd[m] = (4 * d_h2 - d_h) / 3
        else:
            np.testing.assert_allclose(batch.grad[0], fd, rtol=1e-5, atol=1e-5 * np.max(np.abs(fd)))
            checked += 1
    assert checked >= 40


def test_eq17_alone_differs_from_the_exact_gradient(exp1, rng) -> None:
    """Dropping the x_hat(z) dependence (the paper's eq. 17) changes the gradient measurably."""
    problem = exp1
    z = _feasible_grasps(problem, rng, 1)[0]
    exact = problem.cost.evaluate(z, grad=True).grad[0]
    no_manip = GraspProblem.from_name("paper-exp1").cost
    no_manip.w_manip = 0.0  # joint-limit term alone: eq. (17) is exact for it
    g_joint = no_manip.evaluate(z, grad=True).grad[0]
    assert np.linalg.norm(exact - g_joint) > 1e-6 * np.linalg.norm(exact)


def test_infeasible_grasp_costs_inf_and_says_why(exp1) -> None:
    batch = exp1.cost.evaluate([[0.15, 0.0]], grad=True)
    assert not batch.feasible[0]
    assert np.isinf(batch.H[0])
    np.testing.assert_array_equal(batch.grad[0], 0.0)
    reason = batch.reason(0)
    assert reason is not None
    assert "joint" in reason and "s = " in reason


def test_every_branch_is_followed_continuously(exp1, rng) -> None:
    z = _feasible_grasps(exp1, rng, 1)[0]
    for flip in (False, True):
        for turns in (-1, 0, 1):
            tr = exp1.cost.trajectory(z, Branch(flip, turns))
            finite = np.all(np.isfinite(tr.q), axis=1)
            steps = np.abs(np.diff(tr.q[finite], axis=0))
            assert np.all(steps[:, [0, 1, 3, 4, 5]] < 1.0)  # never jumps a branch mid-stitch


def test_trajectory_picks_the_branch_evaluate_chose(exp1, rng) -> None:
    for z in _feasible_grasps(exp1, rng, 5):
        batch = exp1.cost.evaluate(z)
        tr = exp1.cost.trajectory(z)
        assert tr.branch == batch.branch(0)
        assert pytest.approx(batch.H[0], rel=1e-12) == tr.H


@pytest.mark.parametrize("z", [[np.nan, 0.0], [0.5, 3.0]])
def test_bad_grasp_is_a_typed_error(exp1, z) -> None:
    with pytest.raises(InvalidGraspError):
        exp1.cost.evaluate(z)


@pytest.mark.parametrize("scenario", ["paper-exp1", "sh26-port"])
def test_batched_evaluation_agrees_with_full_branch_traces(scenario: str, rng) -> None:
    """The map kernel stops a pass once no branch can survive; the full traces must agree with it."""
    problem = GraspProblem.from_name(scenario)
    m = problem.manifold
    z = rng.uniform(m.lower, m.upper, size=(120, 2))
    batch = problem.cost.evaluate(z)
    for g in range(len(z)):
        tr = problem.cost.trajectory(z[g])
        if batch.feasible[g]:
            assert tr.feasible
            assert pytest.approx(batch.H[g], rel=1e-12) == tr.H
            assert tr.branch == batch.branch(g)
        else:
            assert not tr.feasible
            assert tr.reason == batch.reason(g)
