"""What the trainee touches, end to end on the server: real viser, raw websocket clients, a real Zenoh bus.

A stand-in robot publishes fixed PSM joints and a fixed MTM pose, so every expected value can be computed
here independently: the coupling of eq. (18) latched from those two, its inverse applied to what arrives
on ``needleguide/sim/hand``, compared with the gizmo pose the client sent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.bus.schemas import JsonCodec, NeedleNudge, SimHand
from app.control.master_slave import MasterSlaveMapping
from app.dashboard.driving import GIZMO_NAMES
from app.dashboard.hand import HAND_GRIPPER_RAD, HAND_REACH_S, JOG_STEP_M, wxyz_from_transform
from app.dashboard.roles import Role
from app.dashboard.service import Dashboard
from app.grasp import GraspProblem
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import Array, make_transform, matrix_from_quaternion_xyzw, matrix_from_rpy, transform_inverse
from app.services.harness import HeadlessSystem
from tests.dashboard.support import Inbox, StandInRobot, as_front_door, new_panel, wait_until
from tests.dashboard.wsclient import RawClient

Q_PSM = np.array([0.1, -0.15, 0.12, 0.2, 0.1, -0.05])
T_MTM = make_transform(matrix_from_rpy(0.3, -0.2, 1.1), [0.05, -0.32, -0.12])  # any pose: it is only latched
QUIET_S = 0.3  # anything published would have arrived by now (loopback p99 < 1 ms)


@pytest.fixture(scope="module")
def problem() -> GraspProblem:
    return GraspProblem.from_name("sh26-port")


@pytest.fixture
def robot(live: tuple[HeadlessSystem, Dashboard], problem: GraspProblem) -> Iterator[StandInRobot]:
    system, dash = live
    dash.drive.release()  # each test starts with the hand off the master
    with StandInRobot(system, problem, Q_PSM, T_MTM) as stand_in:
        wait_until(lambda: dash.instrument is not None and dash.drive.T_world_tip is not None, 10.0, "tool pose")
        yield stand_in
    dash.drive.release()


def _tool(problem: GraspProblem) -> Array:
    return problem.stitch.T_world_base @ problem.kin.fk(Q_PSM)


def _pose_of(hand: SimHand) -> Array:
    assert hand.mtm_pose is not None
    return make_transform(matrix_from_quaternion_xyzw(hand.mtm_pose.quaternion_xyzw), hand.mtm_pose.position_m)


def _round_trip(problem: GraspProblem, hand: SimHand, scale: float) -> Array:
    """The world pose of the tool that ``hand``'s MTM target commands, with eq. (18) latched from the stand-in."""
    T_wb = problem.stitch.T_world_base
    mapping = MasterSlaveMapping.latched(T_MTM, transform_inverse(T_wb) @ _tool(problem), scale)
    return T_wb @ mapping.psm_from_mtm(_pose_of(hand))


def _close(A: Array, B: Array, tol_m: float = 1e-6, tol_rad: float = 1e-6) -> bool:
    cos = (float(np.trace(A[:3, :3] @ B[:3, :3].T)) - 1.0) / 2.0
    return bool(np.linalg.norm(A[:3, 3] - B[:3, 3]) < tol_m and math.acos(min(1.0, max(-1.0, cos))) < tol_rad)


def _moved_tool(problem: GraspProblem) -> Array:
    T = _tool(problem)
    R = axis_angle_matrix(np.array([0.0, 0.6, 0.8]), math.radians(6.0))
    return make_transform(R @ T[:3, :3], T[:3, 3] + np.array([0.005, -0.003, 0.002]))


def _drag(client: RawClient, name: str, owner: int, T: Array) -> None:
    pose = {"position": tuple(float(v) for v in T[:3, 3]), "wxyz": tuple(float(v) for v in wxyz_from_transform(T))}
    client.gizmo(name, owner, phase="start")
    client.gizmo(name, owner, **pose)  # type: ignore[arg-type]
    client.gizmo(name, owner, phase="end")


def test_trainee_drag_sends_the_hand_to_the_mtm_pose_that_maps_back_to_the_gizmo(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    system, dash = live
    scale = system.settings.teleoperation_scale
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.sim_hand, JsonCodec(SimHand)) as hands,
        RawClient(dash.port, headers=as_front_door("trainee")) as client,
    ):
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        entry = dash.drive.clients[owner]
        assert set(entry.gizmos) == {"hand", "needle"}
        wait_until(lambda: _close(dash.drive.clients[owner].shown["hand"], _tool(problem)), 5.0, "gizmo at the tool")
        # Taking hold: the first target is the gizmo where it is, i.e. the MTM where it is (no jump).
        client.gizmo(GIZMO_NAMES["hand"], owner, phase="start")
        wait_until(lambda: bool(hands.messages()), 5.0, f"the grab's SimHand ({panel.status.content})")
        first = hands.messages()[0]
        assert _close(_pose_of(first), T_MTM, 1e-9, 1e-9)
        assert first.gripper_rad == pytest.approx(HAND_GRIPPER_RAD) and first.reach_duration_s == HAND_REACH_S
        assert "holding the master" in panel.status.content
        target = _moved_tool(problem)
        _drag(client, GIZMO_NAMES["hand"], owner, target)
        wait_until(lambda: _close(_round_trip(problem, hands.messages()[-1], scale), target), 5.0, "the dragged pose")
        # 5 mm of tool motion is 5 mm / scale at the master, turned by R_c.
        assert np.linalg.norm(_pose_of(hands.messages()[-1])[:3, 3] - T_MTM[:3, 3]) == pytest.approx(
            np.linalg.norm(target[:3, 3] - _tool(problem)[:3, 3]) / scale, rel=1e-9
        )


def test_a_jog_key_moves_the_held_hand_one_millimetre_along_the_tool_axis(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    system, dash = live
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.sim_hand, JsonCodec(SimHand)) as hands,
        RawClient(dash.port, headers=as_front_door("supervisor")) as client,
    ):
        panel = new_panel(dash, Role.SUPERVISOR, before)
        owner = panel.client.client_id
        command = dash.drive.clients[owner].commands["Jog tool +z (advance)"]
        wait_until(lambda: _close(dash.drive.clients[owner].shown["hand"], _tool(problem)), 5.0, "gizmo at the tool")
        client.trigger(command._impl.uuid)
        wait_until(lambda: bool(hands.messages()), 5.0, f"the jog's SimHand ({panel.status.content})")
        back = _round_trip(problem, hands.messages()[-1], system.settings.teleoperation_scale)
        expected = _tool(problem)
        expected[:3, 3] += JOG_STEP_M * expected[:3, 2]
        assert _close(back, expected)
        assert np.allclose(dash.drive.clients[owner].gizmos["hand"].position, expected[:3, 3], atol=1e-9)


def test_observer_has_no_gizmo_and_forged_gizmo_messages_publish_nothing(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    system, dash = live
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.sim_hand, JsonCodec(SimHand)) as hands,
        Inbox(system, system.keys.app.command("needle_nudge"), JsonCodec(NeedleNudge)) as nudges,
        RawClient(dash.port, headers=as_front_door("trainee")),
        RawClient(dash.port, headers=as_front_door("observer"), query="?role=trainee") as observer,
    ):
        trainee = new_panel(dash, Role.TRAINEE, before).client.client_id
        watcher = new_panel(dash, Role.OBSERVER, before).client.client_id
        assert dash.drive.clients[watcher].gizmos == {} and dash.drive.clients[watcher].commands == {}
        shown = dash.drive.clients[trainee].shown["hand"].copy()
        refused = dash.handlers.refused
        target = _moved_tool(problem)
        for name in GIZMO_NAMES.values():
            for owner in (trainee, watcher, ""):  # the trainee's gizmo, its own scope, the shared scope
                _drag(observer, name, owner, target)  # type: ignore[arg-type]
        time.sleep(QUIET_S)
        assert hands.messages() == [] and nudges.messages() == []
        assert np.array_equal(dash.drive.clients[trainee].shown["hand"], shown)
        # viser routed none of it to a callback; the callback's own check refuses it anyway.
        outcome = dash.drive.gizmo_event("hand", trainee, watcher, "update", target[:3, 3], wxyz_from_transform(target))
        assert outcome is not None and not outcome.ok and "may not move" in outcome.message
        assert dash.drive.jog(watcher, watcher, 2, 1.0) is not None
        assert dash.handlers.refused == refused + 2
        time.sleep(QUIET_S)
        assert hands.messages() == []


@pytest.mark.parametrize(
    ("position", "wxyz", "reason"),
    [
        ((math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "finite"),
        ((0.0, 0.0, 0.0), (math.inf, 0.0, 0.0, 0.0), "finite"),
        ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), "unit quaternion"),
        ((1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0), "within 30 cm"),
    ],
)
def test_bad_gizmo_poses_are_refused_counted_shown_and_put_back(
    live: tuple[HeadlessSystem, Dashboard],
    robot: StandInRobot,
    problem: GraspProblem,
    position: tuple[float, float, float],
    wxyz: tuple[float, float, float, float],
    reason: str,
) -> None:
    system, dash = live
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.sim_hand, JsonCodec(SimHand)) as hands,
        RawClient(dash.port, headers=as_front_door("trainee")) as client,
    ):
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        refused = dash.handlers.refused
        client.gizmo(GIZMO_NAMES["hand"], owner, position=position, wxyz=wxyz)
        wait_until(lambda: "Refused" in panel.status.content, 5.0, "the refusal shown")
        assert reason in panel.status.content and dash.handlers.refused > refused
        handle = dash.drive.clients[owner].gizmos["hand"]
        assert np.all(np.isfinite(handle.position)) and np.allclose(handle.position, _tool(problem)[:3, 3])
        time.sleep(QUIET_S)
        assert hands.messages() == []


def test_needle_drag_sends_nudges_that_compose_to_the_gizmo_pose(
    live: tuple[HeadlessSystem, Dashboard], problem: GraspProblem
) -> None:
    system, dash = live
    start = problem.stitch.T_world_needle(0.0)  # no tracker on this bus: the needle is where the scenario puts it
    target = make_transform(
        axis_angle_matrix(np.array([0.0, 0.0, 1.0]), 0.1) @ start[:3, :3], start[:3, 3] + [0.003, 0.0, 0.001]
    )
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.command("needle_nudge"), JsonCodec(NeedleNudge)) as nudges,
        RawClient(dash.port, headers=as_front_door("trainee")) as client,
    ):
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        _drag(client, GIZMO_NAMES["needle"], owner, target)

        def composed() -> Array:
            T = start.copy()
            for nudge in nudges.messages():
                w = np.asarray(nudge.rotation_rad)
                angle = float(np.linalg.norm(w))
                R = axis_angle_matrix(w / angle, angle) if angle > 0 else np.eye(3)
                T = make_transform(R @ T[:3, :3], T[:3, 3] + np.asarray(nudge.translation_m))
            return T

        wait_until(
            lambda: _close(composed(), target, 1e-9, 1e-9), 5.0, f"nudges reaching the gizmo ({panel.status.content})"
        )
        refused = dash.handlers.refused
        far = target.copy()
        far[:3, 3] += [0.06, 0.0, 0.0]
        _drag(client, GIZMO_NAMES["needle"], owner, far)
        wait_until(lambda: "at most 50 mm" in panel.status.content, 5.0, "the refusal of a needle 6 cm away")
        assert dash.handlers.refused > refused
        time.sleep(QUIET_S)
        assert _close(composed(), target, 1e-9, 1e-9)  # nothing more was sent


def test_let_go_releases_the_master(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    system, dash = live
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.sim_hand, JsonCodec(SimHand)) as hands,
        RawClient(dash.port, headers=as_front_door("trainee")) as client,
    ):
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        client.gizmo(GIZMO_NAMES["hand"], owner, phase="start")
        wait_until(lambda: dash.drive.coupling is not None, 5.0, "holding the master")
        held = len(hands.messages())  # a release published before the hold (the idle hand) does not count
        client.gui_update(panel.inputs["let_go"]._impl.uuid, value=True)
        wait_until(lambda: any(h.mtm_pose is None and h.z is None for h in hands.messages()[held:]), 5.0, "the release")
        wait_until(lambda: dash.drive.coupling is None and dash.drive.T_world_hand is None, 5.0, "the hand let go")


def test_scene_rate_with_five_viewers_while_one_drags(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    """Prints the tick rate (no wall-clock assert): 2 trainees and a supervisor (gizmos, jog keys), 2 observers,
    guidance states on the bus for the force chart, one trainee dragging the hand at 60 Hz."""
    from app.bus.schemas import GuidanceState
    from app.bus.session import STATE, declare_publisher
    from app.dashboard.service import TickStats

    system, dash = live
    roles = ["trainee", "trainee", "supervisor", "observer", "observer"]
    before = set(dash.panels)
    clients = [RawClient(dash.port, headers=as_front_door(role)) for role in roles]
    try:
        wait_until(lambda: len(set(dash.panels) - before) == 5, 10.0, "five panels")
        driver = clients[0]
        owner = min(set(dash.panels) - before)  # the first to connect: clients[0]
        assert dash.panels[owner].role is Role.TRAINEE
        with declare_publisher(
            system.session, system.keys.app.guidance_view, JsonCodec(GuidanceState), qos=STATE
        ) as pub:
            driver.gizmo(GIZMO_NAMES["hand"], owner, phase="start")
            wait_until(lambda: dash.drive.coupling is not None, 5.0, "holding the master")
            dash.stats = TickStats()
            ticks0, t0 = dash.stats.ticks, time.monotonic()
            tool = _tool(problem)
            k = 0
            while time.monotonic() - t0 < 2.0:
                T = tool.copy()
                T[:3, 3] += 0.003 * np.array([math.sin(k / 20), math.cos(k / 20) - 1.0, 0.0])
                driver.gizmo(
                    GIZMO_NAMES["hand"],
                    owner,
                    position=tuple(float(v) for v in T[:3, 3]),
                    wxyz=tuple(float(v) for v in wxyz_from_transform(T)),
                )
                for _ in range(3):
                    pub.put(
                        GuidanceState(
                            stamp=time.time(),
                            seq=k,
                            enabled=True,
                            fault=None,
                            wrench=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                            distance_m=0.01,
                            force_cap_N=3.0,
                            torque_cap_Nm=0.1,
                        )
                    )
                k += 1
                time.sleep(1.0 / 60.0)
            rate = (dash.stats.ticks - ticks0) / (time.monotonic() - t0)
            driver.gizmo(GIZMO_NAMES["hand"], owner, phase="end")
        print(
            f"scene rate with 5 clients (3 with gizmos, one dragging): {rate:.1f} Hz, "
            f"max tick {dash.stats.max_tick_s * 1e3:.1f} ms; force chart redraws {dash.plots.redraws['force']}"
        )
        assert dash.stats.ticks > 0 and all(c.received > 0 for c in clients)
    finally:
        for c in clients:
            c.close()


def test_a_reset_from_anyone_releases_the_hand(
    live: tuple[HeadlessSystem, Dashboard], robot: StandInRobot, problem: GraspProblem
) -> None:
    """The API or a script resets the sim (which rebuilds its dVRK and drops its hand): the dashboard lets go too,
    so the next touch latches eq. (18) afresh instead of pulling the rebuilt master towards a stale target."""
    from app.bus.schemas import Reset

    system, dash = live
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("trainee")) as client:
        owner = new_panel(dash, Role.TRAINEE, before).client.client_id
        client.gizmo(GIZMO_NAMES["hand"], owner, phase="start")
        wait_until(lambda: dash.drive.coupling is not None, 5.0, "holding the master")
        system.publish(system.keys.app.command("reset"), JsonCodec(Reset), Reset(stamp=time.time()))
        wait_until(lambda: dash.drive.coupling is None, 5.0, "the hand let go after a reset on the bus")
