"""The grasp service scores a grasp with the H the newest optimum minimised (its weights and samples) and the
stitch where the needle is, so the records' H(z)/H(z*) compares one function with itself."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from app.bus.schemas import CostDefinition
from app.grasp import GraspProblem
from app.kinematics.se3 import make_transform
from app.services.grasp import GraspReferee
from tests.services.referee import SCENARIO, publish_optimum, running_referee, z_star

Z = np.array([0.45, 0.1])


@pytest.fixture(scope="module")
def problem() -> GraspProblem:
    return GraspProblem.from_name(SCENARIO)


@pytest.fixture
def referee(endpoint: str) -> Iterator[GraspReferee]:
    with running_referee(endpoint) as running:
        yield running


def test_without_a_definition_the_scenario_h(referee: GraspReferee, problem: GraspProblem) -> None:
    assert referee.scoring_problem() is referee.problem
    assert float(referee.H_at(Z, None).H[0]) == pytest.approx(problem.cost.value(Z), rel=1e-12)


def test_the_optimum_s_weights_samples_and_the_measured_needle_are_used(
    client: zenoh.Session, referee: GraspReferee, problem: GraspProblem
) -> None:
    definition = CostDefinition(samples=31, joint_limit_lambda=2.0, manipulability_weight=0.25)
    publish_optimum(client, referee, z_star(problem), cost=definition)
    weighted = {"joint_limit_lambda": 2.0, "manipulability_weight": 0.25}
    expected = GraspProblem.from_name(SCENARIO, samples=31).with_cost(**weighted)
    assert float(referee.H_at(Z, None).H[0]) == pytest.approx(expected.cost.value(Z), rel=1e-12)
    assert expected.cost.value(Z) != pytest.approx(problem.cost.value(Z), rel=1e-3)  # the weights matter
    T_delta = make_transform(np.eye(3), [0.0015, -0.001, 0.0])
    T_world_needle = T_delta @ expected.stitch.T_world_needle(0.0)
    moved = expected.cost.with_stitch(expected.stitch.moved(T_delta))
    assert float(referee.H_at(Z, T_world_needle).H[0]) == pytest.approx(moved.value(Z), rel=1e-12)
    assert referee.scoring_problem() is referee.scoring_problem()  # built once per definition
