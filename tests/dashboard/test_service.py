"""The dashboard service against a real Zenoh router and real viser, driven by raw websocket clients."""

from __future__ import annotations

import math
import time
import urllib.request
from collections.abc import Callable

import numpy as np

from app.bus.cdr import JOINT_STATE
from app.bus.messages import JointStateMsg, Stamp
from app.bus.schemas import Gains, GuidanceState, JsonCodec
from app.bus.session import STATE, declare_publisher, declare_subscriber
from app.dashboard.roles import Role
from app.dashboard.service import Dashboard
from app.grasp import GraspProblem
from app.services.harness import HeadlessSystem
from tests.dashboard.support import as_front_door, new_panel, wait_until
from tests.dashboard.wsclient import RawClient


def test_page_is_served_on_loopback_to_the_front_door(live: tuple[HeadlessSystem, Dashboard]) -> None:
    _, dash = live
    request = urllib.request.Request(f"http://127.0.0.1:{dash.port}/", headers=as_front_door("observer"))
    with urllib.request.urlopen(request, timeout=5) as response:
        body = response.read().decode()
        assert response.status == 200 and "text/html" in response.headers["Content-Type"]
    assert "<html" in body.lower()
    assert dash.server.get_host() == "127.0.0.1"


def test_tool_frame_follows_psm_state_on_the_bus(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live
    problem = GraspProblem.from_name("sh26-port")
    q = np.array([0.2, -0.1, 0.12, 0.3, 0.2, -0.1])
    expected = problem.stitch.T_world_base @ problem.kin.fk(q)
    with declare_publisher(system.session, system.keys.robot.psm_measured_js, JOINT_STATE, qos=STATE) as pub:
        assert pub.wait_for_subscribers(5.0)
        frame = dash.painter.handles["/psm/tool_frame"]

        def arrived() -> bool:
            pub.put(JointStateMsg(stamp=Stamp.now(), name=problem.kin.names, position=q))
            return bool(np.allclose(frame.position, expected[:3, 3], atol=1e-6))

        wait_until(arrived, 10.0, "tool frame at FK(q)")
    assert "/psm/shaft" in dash.painter.handles and "/psm/jaws" in dash.painter.handles
    # The tool projected onto the needle's manifold for the heat map (set in the same tick, just after the frame).
    wait_until(lambda: dash.current_z is not None, 5.0, "the current grasp")


class GainsWatch:
    def __init__(self, system: HeadlessSystem) -> None:
        self.got: list[Gains] = []
        self.sub = declare_subscriber(
            system.session,
            system.keys.app.command("gains"),
            JsonCodec(Gains),
            lambda r: self.got.append(r.message),
            counters=system.counters,
        )


def test_observer_cannot_change_a_gain(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live
    watch = GainsWatch(system)
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("observer"), query="?role=supervisor") as client:
        panel = new_panel(dash, Role.OBSERVER, before)
        kp = panel.inputs["Kp_trans"]
        original = kp.value
        client.gui_update(kp._impl.uuid, value=50.0)  # the page shows it disabled; a raw client sends anyway
        client.gui_update(panel.inputs["apply_gains"]._impl.uuid, value=True)
        client.gui_update(panel.inputs["guidance"]._impl.uuid, value=True)
        wait_until(lambda: panel.refused >= 3, 5.0, "three refusals")
        assert kp.value == original and panel.inputs["guidance"].value is False  # reverted on the server
        assert "observer may not" in panel.status.content
    time.sleep(0.3)  # anything published would have arrived by now (loopback p99 < 1 ms)
    assert watch.got == []
    watch.sub.close()


def test_supervisor_unstable_gains_refused_stable_gains_sent(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live
    watch = GainsWatch(system)
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("supervisor")) as client:
        panel = new_panel(dash, Role.SUPERVISOR, before)
        applied = dict(panel.form_values())
        client.gui_update(panel.inputs["M_trans"]._impl.uuid, value=0.1)
        client.gui_update(panel.inputs["Kd_trans"]._impl.uuid, value=900.0)
        wait_until(lambda: panel.inputs["Kd_trans"].value == 900.0, 5.0, "value stored")
        assert "Would be refused" in panel.derived.content and "unstable" in panel.derived.content
        client.gui_update(panel.inputs["apply_gains"]._impl.uuid, value=True)
        wait_until(lambda: "Refused" in panel.status.content, 5.0, "refusal shown")
        assert "unstable" in panel.status.content
        assert panel.form_values() == applied  # the form went back to the gains in force
        client.gui_update(panel.inputs["Kp_trans"]._impl.uuid, value=math.nan)
        client.gui_update(panel.inputs["apply_gains"]._impl.uuid, value=True)
        wait_until(lambda: "finite" in panel.status.content, 5.0, "NaN refused")
        assert watch.got == []
        client.gui_update(panel.inputs["Kd_trans"]._impl.uuid, value=12.5)
        client.gui_update(panel.inputs["apply_gains"]._impl.uuid, value=True)
        wait_until(lambda: bool(watch.got), 5.0, f"gains on the bus ({panel.status.content})")
    assert watch.got[0].damping[:3] == (12.5, 12.5, 12.5)
    watch.sub.close()


def test_scene_rate_with_five_viewers(live: tuple[HeadlessSystem, Dashboard]) -> None:
    _, dash = live
    clients = [RawClient(dash.port, headers=as_front_door("observer")) for _ in range(5)]
    try:
        wait_until(lambda: len(dash.panels) >= 5, 10.0, "five panels")
        ticks0, t0 = dash.stats.ticks, time.monotonic()
        time.sleep(2.0)
        rate = (dash.stats.ticks - ticks0) / (time.monotonic() - t0)
        print(
            f"scene rate with {len(dash.panels)} clients: {rate:.1f} Hz, max tick {dash.stats.max_tick_s * 1e3:.1f} ms"
        )
        assert rate >= 30.0
        assert all(c.received > 0 for c in clients)
    finally:
        for c in clients:
            c.close()


def _guidance_state(**changes: object) -> GuidanceState:
    values: dict[str, object] = {
        "stamp": time.time(), "seq": 1, "enabled": True, "fault": None, "wrench": (1.2, -1.6, 0.0, 0.0, 0.0, 0.0),
        "distance_m": 0.0123, "force_cap_N": 3.0, "torque_cap_Nm": 0.1,
    }  # fmt: skip
    return GuidanceState.model_validate({**values, **changes})


def test_every_viewer_reads_what_the_guidance_does_and_why_it_stopped(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live
    with declare_publisher(
        system.session, system.keys.app.guidance_view, JsonCodec(GuidanceState), qos=STATE
    ) as guidance:
        assert guidance.wait_for_subscribers(5.0)

        def shows(state: GuidanceState, text: str) -> Callable[[], bool]:
            def check() -> bool:
                guidance.put(state.model_copy(update={"stamp": time.time()}))
                return text in dash.guidance_status.content

            return check

        wait_until(
            shows(_guidance_state(), "**Guidance on:** pulling your hand with 2.0 N, 12 mm from the best grasp"),
            10.0,
            "the pull",
        )
        fault = "watchdog: stale MTMR/measured_js 3.4 ms (limit 3 periods)"
        stopped = _guidance_state(enabled=False, fault=fault, wrench=(0.0,) * 6)
        wait_until(shows(stopped, f"**Guidance fault:** {fault}"), 10.0, "the fault text")
        arrow = dash.painter.handles.get("/guidance/force")
        assert arrow is None or not arrow.visible  # no force drawn while faulted
    # The guidance falls silent (its service died): the panel says so instead of keeping its last words.
    wait_until(lambda: "no state from the guidance service" in dash.guidance_status.content, 10.0, "silence shown")
