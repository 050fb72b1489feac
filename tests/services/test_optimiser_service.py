"""The optimiser service as a real OS process on a real Zenoh bus (embedded router on a free loopback port).

The test plays the needle tracker and the operator; every wait is on a received message.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any, TypeVar

import numpy as np
import pytest
import zenoh

from app.bus.cdr import POSE_STAMPED
from app.bus.counters import MessageCounters
from app.bus.errors import RemoteError
from app.bus.keys import AppKeys, RobotKeys
from app.bus.messages import PoseMsg, Stamp
from app.bus.schemas import CommandCodec, Costmap, JsonCodec, NeedleNudge, Optimum, Payload, Reset
from app.bus.session import (
    EVENT,
    STATE,
    declare_publisher,
    declare_subscriber,
    get_config,
    set_config,
    wait_for_queryable,
)
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import make_transform, matrix_from_quaternion_xyzw
from app.optimiser import global_optimise, projected_gradient_descent
from app.sim.episode import psm_grasp_pose
from tests.services.support import EVENT_TIMEOUT_S, START_TIMEOUT_S, Inbox, ServiceProcess

T = TypeVar("T")

ROBOT = RobotKeys()
APP = AppKeys()


@pytest.fixture(scope="module")
def problem() -> GraspProblem:
    return GraspProblem.from_name("paper-exp1")


@pytest.fixture(scope="module")
def optimiser(
    endpoint: str, client: zenoh.Session, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]]]:
    optima: Inbox[Optimum] = Inbox()
    maps: Inbox[Costmap] = Inbox()
    counters = MessageCounters()
    subs: list[Any] = [
        declare_subscriber(client, APP.optimiser_optimum, JsonCodec(Optimum), optima, counters=counters),
        declare_subscriber(client, APP.optimiser_costmap, JsonCodec(Costmap), maps, counters=counters),
    ]
    service = ServiceProcess("optimiser", endpoint, tmp_path_factory.mktemp("optimiser"))
    try:
        optima.wait_for(lambda m: True, START_TIMEOUT_S)
        yield service, optima, maps
    finally:
        code = service.stop()
        for sub in subs:
            sub.close()
        assert code == 0, service.log()
        assert counters.total_rejected() == 0


def _pose(m: Optimum) -> np.ndarray:
    assert m.T_psmbase_tip is not None
    q = np.asarray(m.T_psmbase_tip.quaternion_xyzw)
    return make_transform(matrix_from_quaternion_xyzw(q), m.T_psmbase_tip.position_m)


def _publish_command(client: zenoh.Session, name: str, message: Payload) -> None:
    pub = declare_publisher(client, APP.command(name), CommandCodec(APP), qos=EVENT)  # type: ignore[arg-type]
    try:
        assert pub.wait_for_subscribers(EVENT_TIMEOUT_S)
        pub.put(message)
    finally:
        pub.close()


# ------------------------------------------------------------------------------------------------- tests


def test_first_optimum_equals_the_in_process_global_search(
    optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]], problem: GraspProblem
) -> None:
    _, optima, maps = optimiser
    _, first = optima.items[0]
    expected = global_optimise(problem.cost, grid=24).best
    assert expected is not None
    assert first.feasible and first.z_star is not None and first.H is not None and first.branch is not None
    np.testing.assert_allclose(first.z_star, expected.z, atol=1e-6)
    assert abs(first.H - expected.H) <= 1e-9 * expected.H
    assert first.branch.model_dump(exclude={"v"}) == expected.branch
    # The target the guidance uses: z*'s tool pose in the PSM base with the needle at the stitch start.
    T_expected, _ = psm_grasp_pose(problem, expected.descent.z, problem.stitch.T_base_needle_at(0.0))
    np.testing.assert_allclose(_pose(first), T_expected, atol=1e-9)
    assert len(first.alternatives) >= 1 and all(a.H >= first.H for a in first.alternatives)
    _, cmap = maps.wait_for(lambda m: True)
    assert (len(cmap.n), len(cmap.alpha)) == (24, 24)
    assert min(h for row in cmap.H for h in row if h is not None) <= expected.H * (1 + 0.05)


def test_config_is_queryable(
    client: zenoh.Session, optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]]
) -> None:
    assert wait_for_queryable(client, APP.config_get("optimiser"), EVENT_TIMEOUT_S)
    values = get_config(client, APP, "optimiser", timeout_s=EVENT_TIMEOUT_S).values
    assert values["grid"] == 24 and values["samples"] == 51 and values["scenario"] == "paper-exp1"


def test_a_nudge_without_a_tracker_reoptimises_warm(
    client: zenoh.Session, optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]], problem: GraspProblem
) -> None:
    _, optima, _ = optimiser
    _, first = optima.items[0]
    before = len(optima)
    sent = time.monotonic()
    _publish_command(
        client,
        "needle_nudge",
        NeedleNudge(stamp=time.time(), translation_m=(0.002, 0.0, 0.0), rotation_rad=(0.0, 0.0, 0.0)),
    )
    arrived, moved = optima.wait_for(lambda m: m.feasible and m.z_star != first.z_star, after=before)
    print(
        f"\nnudge command -> new optimum on the bus: {1e3 * (arrived - sent):.1f} ms "
        f"(solve {1e3 * (moved.solve_time_s or 0):.1f} ms)"
    )
    stitch = problem.stitch.moved(make_transform(np.eye(3), [0.002, 0.0, 0.0]))
    assert first.z_star is not None and moved.z_star is not None and moved.H is not None
    expected = projected_gradient_descent(problem.cost.with_stitch(stitch), np.asarray(first.z_star))
    np.testing.assert_allclose(moved.z_star, expected.z, atol=1e-6)
    assert abs(moved.H - expected.H) <= 1e-9 * expected.H


def test_a_tracked_needle_move_reoptimises_quickly_and_an_unreachable_one_is_infeasible(
    client: zenoh.Session, optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]], problem: GraspProblem
) -> None:
    _, optima, _ = optimiser
    pub = declare_publisher(client, ROBOT.needle_measured_cp, POSE_STAMPED, qos=STATE)
    assert pub.wait_for_subscribers(EVENT_TIMEOUT_S)
    T_start = problem.stitch.T_world_needle(0.0)
    latencies = []
    for k, dy in enumerate((0.001, -0.001, 0.0015, 0.0005, -0.0015)):
        T_delta = make_transform(np.eye(3), [0.0, dy, 0.0005 * k])
        stamp = Stamp.from_seconds(1000.0 + k)
        before = len(optima)
        sent = time.monotonic()
        pub.put(PoseMsg.from_transform(T_delta @ T_start, stamp=stamp, frame_id="world"))
        wanted = stamp.to_seconds()
        arrived, got = optima.wait_for(lambda m: m.needle_stamp == wanted, after=before)  # noqa: B023
        latencies.append(arrived - sent)
        assert got.feasible and got.H is not None
        assert got.z_star is not None
        expected_H = problem.cost.with_stitch(problem.stitch.moved(T_delta)).value(np.asarray(got.z_star))
        assert abs(got.H - expected_H) <= 1e-9 * expected_H
    print(f"\ntracked needle move -> new optimum: {', '.join(f'{1e3 * t:.1f}' for t in latencies)} ms")

    far = make_transform(np.eye(3), [0.0, 0.0, 0.5])  # half a metre up: out of the PSM's reach
    before = len(optima)
    pub.put(PoseMsg.from_transform(far @ T_start, stamp=Stamp.from_seconds(2000.0), frame_id="world"))
    _, lost = optima.wait_for(lambda m: not m.feasible, after=before)
    assert lost.reason and lost.z_star is None and lost.T_psmbase_tip is None
    _, final = optima.wait_for(lambda m: m.needle_stamp == 2000.0 and m.solve_time_s is not None, after=before)
    assert not final.feasible and "no feasible grasp" in (final.reason or "")
    pub.close()


def test_reset_brings_back_the_start_optimum(
    client: zenoh.Session, optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]]
) -> None:
    _, optima, _ = optimiser
    _, first = optima.items[0]
    before = len(optima)
    _publish_command(client, "reset", Reset(stamp=time.time()))
    _, again = optima.wait_for(lambda m: m.feasible, after=before)
    assert again.z_star == pytest.approx(first.z_star, abs=1e-9)


def test_cost_weights_are_set_on_the_bus_and_published_with_the_optimum(
    client: zenoh.Session, optimiser: tuple[ServiceProcess, Inbox[Optimum], Inbox[Costmap]], problem: GraspProblem
) -> None:
    _, optima, _ = optimiser
    _, first = optima.items[0]
    assert first.cost is not None and (first.cost.joint_limit_lambda, first.cost.manipulability_weight) == (1.0, 1.0)
    for bad in ({"manipulability_weight": -1.0}, {"joint_limit_lambda": 0.0}, {"joint_limit_lambda": "x"}):
        with pytest.raises(RemoteError, match="must be a number"):
            set_config(client, APP, "optimiser", bad, timeout_s=EVENT_TIMEOUT_S)  # type: ignore[arg-type]
    before = len(optima)
    try:
        set_config(client, APP, "optimiser", {"manipulability_weight": 0.25, "joint_limit_lambda": 2}, timeout_s=5.0)
        _, weighted = optima.wait_for(
            lambda m: m.feasible and m.cost is not None and m.cost.manipulability_weight == 0.25, after=before
        )
        assert weighted.cost is not None and weighted.cost.joint_limit_lambda == 2.0 and weighted.cost.samples == 51
        values = get_config(client, APP, "optimiser", timeout_s=EVENT_TIMEOUT_S).values
        assert (values["manipulability_weight"], values["joint_limit_lambda"]) == (0.25, 2.0)
        # The published H is this H: the same minimum found offline with the same weights.
        scored = problem.with_cost(joint_limit_lambda=2.0, manipulability_weight=0.25)
        assert weighted.z_star is not None and weighted.H is not None
        assert scored.cost.value(np.asarray(weighted.z_star)) == pytest.approx(weighted.H, rel=1e-9)
        assert problem.cost.value(np.asarray(weighted.z_star)) != pytest.approx(weighted.H, rel=1e-3)
    finally:
        set_config(client, APP, "optimiser", {"manipulability_weight": 1.0, "joint_limit_lambda": 1.0}, timeout_s=5.0)
