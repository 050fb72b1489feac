""" "Run stitch" on the dashboard: the playback's frames and flag text on real stitches, the button's role
check, and a preview outcome on the bus played in the live scene (then the live pose back)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from app.bus.cdr import JOINT_STATE
from app.bus.messages import JointStateMsg, Stamp
from app.bus.schemas import JsonCodec, RunStitch, StitchOutcome, StitchRefused
from app.bus.session import EVENT, STATE, declare_publisher
from app.dashboard.errors import DashboardError
from app.dashboard.roles import Role
from app.dashboard.service import Dashboard
from app.dashboard.stitch_preview import HOLD_S, PLAYBACK_S, StitchPlayback, stitch_flag
from app.grasp import GraspProblem
from app.services.grasp import stitch_outcome
from app.services.harness import HeadlessSystem
from app.sim.stitch_execution import execute_grasp
from tests.dashboard.support import Inbox, as_front_door, new_panel, wait_until
from tests.dashboard.test_controls import _handlers
from tests.dashboard.wsclient import RawClient
from tests.services.referee import z_star

TICK_S = 1.0 / 60.0  # the scene's default tick
START_S = 100.0  # a monotonic instant the playback starts at (the tests give it the tick times)


def _preview(problem: GraspProblem, z: np.ndarray | tuple[float, float]) -> StitchOutcome:
    z_pair = (float(z[0]), float(z[1]))
    return stitch_outcome(execute_grasp(problem, z_pair), z_pair, kind="preview", request_id="test")


@pytest.fixture(scope="module")
def clear(port: GraspProblem) -> StitchOutcome:
    return _preview(port, z_star(port))


@pytest.fixture(scope="module")
def at_limit(exp1: GraspProblem) -> StitchOutcome:
    return _preview(exp1, (0.15, 0.0))  # experiment 1's grasp: joint 4 saturates (tests/sim/test_stitch_figures.py)


def _playback(outcome: StitchOutcome, problem: GraspProblem) -> StitchPlayback:
    return StitchPlayback(outcome, started_s=START_S, stitch_duration_s=problem.stitch.duration_s)


def test_frames_advance_through_every_sample_then_the_live_pose_returns(
    clear: StitchOutcome, port: GraspProblem
) -> None:
    playback = _playback(clear, port)
    assert clear.trace is not None and playback.samples == 101
    ticks = np.arange(0.0, PLAYBACK_S + HOLD_S + 0.5, TICK_S)
    frames = [playback.frame(START_S + t) for t in ticks]
    playing = [f for f in frames if f is not None]
    indices = [f.index for f in playing]
    assert indices == sorted(indices) and set(indices) == set(range(101))  # every sample shown, never backwards
    np.testing.assert_allclose(playing[0].q, clear.trace.q[0], atol=1e-12)
    np.testing.assert_allclose(playing[-1].q, clear.trace.q[-1], atol=1e-12)  # held at the end
    s = [f.s for f in playing]
    assert s[0] == pytest.approx(0.0) and s[-1] == pytest.approx(1.0) and s == sorted(s)
    assert all(f is None for f in frames[len(playing) :])  # once over, over
    assert len(playing) == pytest.approx((PLAYBACK_S + HOLD_S) / TICK_S, abs=1)
    assert not playback.finished(START_S + PLAYBACK_S + HOLD_S - 1e-3) and playback.finished(
        START_S + PLAYBACK_S + HOLD_S
    )


def test_a_frame_between_two_samples_interpolates_the_joints(clear: StitchOutcome, port: GraspProblem) -> None:
    playback = _playback(clear, port)
    t = playback.t_s
    k = 40
    wall = START_S + PLAYBACK_S * ((t[k] + t[k + 1]) / 2 - t[0]) / (t[-1] - t[0])  # halfway from sample k to k + 1
    frame = playback.frame(wall)
    assert frame is not None and frame.index == k
    np.testing.assert_allclose(frame.q, (playback.q[k] + playback.q[k + 1]) / 2, atol=1e-9)


def test_flag_text_for_a_limit_contact_and_for_a_clear_stitch(clear: StitchOutcome, at_limit: StitchOutcome) -> None:
    assert stitch_flag(at_limit).startswith("joint-limit contact at joint 4")
    assert clear.min_limit_margin is not None and clear.peak_joint_speed_rad_s is not None
    assert stitch_flag(clear) == (
        f"clear: min margin {clear.min_limit_margin:.1%}, peak speed {clear.peak_joint_speed_rad_s:.2f} rad/s"
    )


def test_flag_text_for_a_near_singular_stitch(exp1: GraspProblem) -> None:
    outcome = _preview(exp1, (0.1, -0.44))  # the outer yaw above 180 deg/s (tests/sim/test_stitch_speed_flag.py)
    assert outcome.near_singular_speed_rad_s is not None
    assert f"near-singular speed {outcome.near_singular_speed_rad_s:.2f} rad/s at joint 1" in stitch_flag(outcome)
    assert "dVRK maximum 3.14 rad/s" in stitch_flag(outcome)


def test_an_outcome_without_a_trace_cannot_be_played(clear: StitchOutcome, port: GraspProblem) -> None:
    old = StitchOutcome(**{**clear.model_dump(), "trace": None})
    with pytest.raises(DashboardError, match="without a trace"):
        _playback(old, port)
    with pytest.raises(DashboardError, match="playback_s"):
        StitchPlayback(clear, started_s=0.0, stitch_duration_s=1.0, playback_s=float("nan"))


def test_run_stitch_is_for_trainee_and_supervisor_only() -> None:
    handlers, sent = _handlers()
    assert not handlers.run_stitch(Role.OBSERVER).ok and sent == []
    assert "observer may not run stitch" in (handlers.last_refusal or "")
    assert handlers.run_stitch(Role.TRAINEE).ok and handlers.run_stitch(Role.SUPERVISOR).ok
    assert [name for name, _ in sent] == ["run_stitch", "run_stitch"]
    first, second = (payload for _, payload in sent)
    assert isinstance(first, RunStitch) and isinstance(second, RunStitch) and first.z is None
    assert first.request_id != second.request_id and handlers.last_stitch_request == second.request_id


@pytest.fixture
def run_stitch_inbox(live: tuple[HeadlessSystem, Dashboard]) -> Iterator[Inbox[RunStitch]]:
    system, _ = live
    with Inbox(system, system.keys.app.command("run_stitch"), JsonCodec(RunStitch)) as inbox:
        yield inbox


def test_the_button_sends_run_stitch_for_a_trainee_and_not_for_an_observer(
    live: tuple[HeadlessSystem, Dashboard], run_stitch_inbox: Inbox[RunStitch]
) -> None:
    _, dash = live
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("observer")) as observer:
        panel = new_panel(dash, Role.OBSERVER, before)
        observer.gui_update(panel.inputs["run_stitch"]._impl.uuid, value=True)  # shown disabled; sent anyway
        wait_until(lambda: panel.refused >= 1, 5.0, "the observer's click refused")
        assert "observer may not" in panel.status.content
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("trainee")) as trainee:
        panel = new_panel(dash, Role.TRAINEE, before)
        trainee.gui_update(panel.inputs["run_stitch"]._impl.uuid, value=True)
        wait_until(lambda: bool(run_stitch_inbox.messages()), 5.0, "run_stitch on the bus")
    (sent,) = run_stitch_inbox.messages()  # the observer's click sent nothing (it came first, on the same bus)
    assert sent.z is None and sent.request_id == dash.handlers.last_stitch_request
    # The grasp service's refusal of this request is shown to the operator.
    system, _ = live
    with declare_publisher(system.session, system.keys.app.stitch_refused, JsonCodec(StitchRefused), qos=EVENT) as pub:
        assert pub.wait_for_subscribers(5.0)
        pub.put(StitchRefused(stamp=1.0, request_id=sent.request_id, code="no_optimum", reason="no feasible z* yet"))
        wait_until(lambda: "refused:** no feasible z* yet" in dash.stitch_status.content, 5.0, "the refusal shown")


def test_a_preview_on_the_bus_is_played_in_the_scene_without_stopping_the_tick(
    live: tuple[HeadlessSystem, Dashboard], clear: StitchOutcome, port: GraspProblem
) -> None:
    """The live PSM keeps publishing throughout: the preview owns the instrument while it plays, then it is back."""
    system, dash = live
    frame = dash.painter.handles["/psm/tool_frame"]
    assert clear.trace is not None
    q_live = np.array([0.2, -0.1, 0.12, 0.3, 0.2, -0.1])
    T_live = port.stitch.T_world_base @ port.kin.fk(q_live)
    T_end = port.stitch.T_world_base @ port.kin.fk(np.asarray(clear.trace.q[-1]))
    app, robot = system.keys.app, system.keys.robot
    with (
        declare_publisher(system.session, app.stitch_outcome, JsonCodec(StitchOutcome), qos=EVENT) as outcomes,
        declare_publisher(system.session, robot.psm_measured_js, JOINT_STATE, qos=STATE) as joints,
    ):
        assert outcomes.wait_for_subscribers(5.0) and joints.wait_for_subscribers(5.0)

        def at(T: np.ndarray) -> bool:
            joints.put(JointStateMsg(stamp=Stamp.now(), name=port.kin.names, position=q_live))
            return bool(np.allclose(frame.position, T[:3, 3], atol=1e-6))

        wait_until(lambda: at(T_live), 10.0, "the live pose")
        outcomes.put(clear)
        wait_until(lambda: dash.playback is not None, 5.0, "the playback started")
        ticks = dash.stats.ticks
        assert "(playing): clear: min margin" in dash.stitch_status.content
        wait_until(lambda: at(T_end), 10.0, "the stitch's last pose, live joints arriving")
        wait_until(lambda: dash.playback is None, 10.0, "the playback over")
        wait_until(lambda: at(T_live), 5.0, "the live pose back")
    assert dash.stats.ticks - ticks >= 30  # the tick ran on while the preview played (over 4 s at 60 Hz)
    assert "(played): clear" in dash.stitch_status.content
    needle = dash.painter.handles["/needle"]
    np.testing.assert_allclose(needle.position, dash._T_world_needle()[:3, 3], atol=1e-9)  # the live needle back
