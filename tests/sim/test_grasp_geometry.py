"""One grasp geometry: the instrument's grasp distance places the needle for the optimiser, the simulator's
jaw contact and grasp acceptance; with it, the jaw angle alpha moves the whole arm."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.control.grasp_acceptance import RefusalReason, accept_grasp
from app.grasp import GraspProblem
from app.models import registry
from app.models.registry import list_scenarios
from app.optimiser import projected_gradient_descent
from app.sim.episode import psm_grasp_pose
from app.sim.psm_sim import NEEDLE_WIRE_DIAMETER_M, NeedleInReach, PsmSim, jaw_contact_angle

REALISTIC = [s.name for s in list_scenarios() if not s.name.startswith("paper-")]
Z = np.array([0.4, 0.2])


def _clear_caches() -> None:
    for loader in (registry.load_psm, registry.load_needles, registry.load_scenario):
        loader.cache_clear()


@pytest.fixture
def moved_grasp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[GraspProblem]:
    """sh26-port with the instrument's one grasp constant changed from 5 mm to 8 mm along the jaws."""
    robots = tmp_path / "robots"
    shutil.copytree(registry.robots_dir(), robots)
    psm_yaml = robots / "psm_classic.yaml"
    text = psm_yaml.read_text(encoding="utf-8")
    assert text.count("grasp_distance_m: 0.005") == 1
    psm_yaml.write_text(text.replace("grasp_distance_m: 0.005", "grasp_distance_m: 0.008"), encoding="utf-8")
    monkeypatch.setenv("NEEDLEGUIDE_ROBOTS_DIR", str(robots))
    _clear_caches()
    try:
        yield GraspProblem.from_name("sh26-port")
    finally:
        monkeypatch.delenv("NEEDLEGUIDE_ROBOTS_DIR")
        _clear_caches()


def test_the_one_grasp_constant_moves_the_optimiser_the_simulator_and_acceptance(
    port: GraspProblem, moved_grasp: GraspProblem
) -> None:
    assert port.manifold.grasp_distance_m == 0.005 and moved_grasp.manifold.grasp_distance_m == 0.008
    # Optimiser: the joint path and the cost of the same grasp change.
    q_5mm, q_8mm = port.cost.trajectory(Z).q, moved_grasp.cost.trajectory(Z).q
    assert np.max(np.abs(q_8mm - q_5mm)[:, [0, 1, 3, 4]]) > np.radians(0.3)
    assert abs(moved_grasp.cost.value(Z) - port.cost.value(Z)) > 1e-3
    z_5mm = projected_gradient_descent(port.cost, [0.3, -0.2]).z
    z_8mm = projected_gradient_descent(moved_grasp.cost, [0.3, -0.2]).z
    assert abs(z_8mm[1] - z_5mm[1]) > 1e-3  # the optimum's alpha moves with the grasp distance
    # Simulator: the jaws stop on the wire at another angle.
    T_bn = port.stitch.T_base_needle_at(0.0)
    contact_5mm = NeedleInReach(port.manifold, T_bn).contact_angle_rad
    contact_8mm = NeedleInReach(moved_grasp.manifold, T_bn).contact_angle_rad
    assert contact_5mm == pytest.approx(jaw_contact_angle(NEEDLE_WIRE_DIAMETER_M, 0.005))
    assert contact_8mm == pytest.approx(jaw_contact_angle(NEEDLE_WIRE_DIAMETER_M, 0.008)) and contact_8mm < contact_5mm
    T_tip, q = psm_grasp_pose(port, Z, T_bn)
    closed = {}
    for name, problem in (("5mm", port), ("8mm", moved_grasp)):
        sim = PsmSim(problem.psm, problem.limits, q0_psm=q, jaw0_rad=0.5, needle=NeedleInReach(problem.manifold, T_bn))
        sim.servo_jaw(-0.3)
        for _ in range(400):
            state = sim.step()
        closed[name] = (state.holding_needle, state.jaw_rad)
    assert closed["5mm"] == (True, pytest.approx(contact_5mm))
    assert closed["8mm"][0] is False  # the needle sits 3 mm short of where these jaws would hold it
    # Acceptance: the tool posed for a 5 mm grasp is 3 mm off for an 8 mm one.
    assert accept_grasp(port.manifold, T_bn, T_tip).accepted
    moved = accept_grasp(moved_grasp.manifold, T_bn, T_tip)
    assert moved.refusals == (RefusalReason.POSITION,) and moved.position_residual_mm == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("scenario", REALISTIC)
def test_alpha_moves_the_whole_arm_on_every_realistic_scenario(scenario: str) -> None:
    problem = GraspProblem.from_name(scenario)
    assert problem.manifold.grasp_distance_m > 0.0
    n = 0.4
    q_a, q_b = problem.cost.trajectory([n, -0.5]).q, problem.cost.trajectory([n, 0.5]).q  # alpha changed by 1 rad
    dq = np.nanmax(np.abs(q_b - q_a), axis=0)
    assert np.all(np.degrees(dq[[0, 1, 3, 4]]) > 0.5), np.degrees(dq)
    assert dq[2] > 0.5e-3  # the insertion moves too [m]


def test_the_paper_hinge_grasp_leaves_the_arm_still_when_alpha_turns(exp1: GraspProblem) -> None:
    assert exp1.manifold.grasp_distance_m == 0.0
    q_a, q_b = exp1.cost.trajectory([0.0, -0.4]).q, exp1.cost.trajectory([0.0, 0.6]).q
    assert np.max(np.abs(q_b - q_a)[:, :5]) < 1e-9  # only the wrist yaw q6 turns
    assert np.max(np.abs(q_b - q_a)[:, 5]) == pytest.approx(1.0, abs=1e-9)
