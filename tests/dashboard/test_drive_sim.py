"""The trainee's gizmo drives the real simulated dVRK: the hand pulls the MTM (eq. 19 plant), teleoperation
moves the PSM, and the tool arrives at the gizmo; a needle drag makes the optimiser re-optimise while the
scene keeps ticking. Real processes (sim, optimiser), a real router, the dashboard in this process."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.bus.schemas import JsonCodec, Optimum
from app.bus.session import free_tcp_port
from app.dashboard.driving import GIZMO_NAMES
from app.dashboard.hand import wxyz_from_transform
from app.dashboard.roles import Role
from app.dashboard.service import Dashboard, TickStats, main
from app.services.harness import HeadlessSystem
from app.services.settings import Settings
from tests.dashboard.support import Inbox, as_front_door, new_panel, wait_until, with_secret
from tests.dashboard.wsclient import RawClient


@pytest.fixture(scope="module")
def simulated() -> Iterator[tuple[HeadlessSystem, Dashboard]]:
    with HeadlessSystem(Settings(scenario="sh26-port"), services=("sim", "optimiser")) as system:
        ready: list[Dashboard] = []
        thread = threading.Thread(
            target=main,
            args=(with_secret(system.settings),),
            kwargs={"port": free_tcp_port(), "on_ready": ready.append},
            daemon=True,
        )
        thread.start()
        system.wait_alive(["dashboard"], timeout_s=30.0)
        wait_until(lambda: bool(ready), 30.0, "dashboard ready")
        dash = ready[0]
        wait_until(lambda: dash.instrument is not None, 30.0, "the simulated PSM on the bus")
        yield system, dash
        dash.ctx.stop.set()
        thread.join(timeout=10.0)


def _send(client: RawClient, owner: int, kind: str, T: np.ndarray, phase: str = "update") -> None:
    client.gizmo(
        GIZMO_NAMES[kind],  # type: ignore[index]
        owner,
        phase=phase,
        position=tuple(float(v) for v in T[:3, 3]),
        wxyz=tuple(float(v) for v in wxyz_from_transform(T)),
    )


def test_the_tool_follows_the_hand_gizmo_through_the_simulated_master(
    simulated: tuple[HeadlessSystem, Dashboard],
) -> None:
    _, dash = simulated
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("trainee")) as client:
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        assert dash.instrument is not None
        start = dash.instrument.T_world_tip.copy()
        _send(client, owner, "hand", start, "start")
        wait_until(lambda: dash.drive.coupling is not None, 10.0, f"holding the master ({panel.status.content})")
        target = start.copy()
        target[:3, 3] += [0.004, -0.003, 0.002]  # 5.4 mm at the tool, 27 mm at the master (scale 0.2)
        for k in range(1, 11):  # a drag in ten steps
            step = start.copy()
            step[:3, 3] += (target[:3, 3] - start[:3, 3]) * k / 10
            _send(client, owner, "hand", step)
            time.sleep(0.02)
        _send(client, owner, "hand", target, "end")

        def error_mm() -> float:
            assert dash.instrument is not None
            return float(np.linalg.norm(dash.instrument.T_world_tip[:3, 3] - target[:3, 3]) * 1e3)

        wait_until(lambda: error_mm() < 0.5, 30.0, "the tool at the gizmo (within 0.5 mm)")
        print(f"tool {error_mm():.3f} mm from the gizmo after the drag")


def test_a_needle_drag_reoptimises_while_the_scene_keeps_ticking(simulated: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = simulated
    before = set(dash.panels)
    with (
        Inbox(system, system.keys.app.optimiser_optimum, JsonCodec(Optimum)) as optima,
        RawClient(dash.port, headers=as_front_door("trainee")) as client,
    ):
        panel = new_panel(dash, Role.TRAINEE, before)
        owner = panel.client.client_id
        wait_until(lambda: bool(optima.messages()), 30.0, "an optimum")
        start = dash._T_world_needle().copy()
        dash.stats = TickStats()
        _send(client, owner, "needle", start, "start")
        for k in range(1, 21):
            T = start.copy()
            T[:3, 3] += [0.0002 * k, 0.0, 0.0001 * k]  # 4 mm over 1 s
            _send(client, owner, "needle", T)
            time.sleep(0.05)
        moved_at = time.time()  # the drag's last pose goes out now: an optimum for it has a later needle stamp
        _send(client, owner, "needle", T, "end")
        wait_until(
            lambda: float(np.linalg.norm(dash._T_world_needle()[:3, 3] - T[:3, 3])) < 1e-6, 10.0, "the needle moved"
        )
        wait_until(
            lambda: any(o.needle_stamp is not None and o.needle_stamp >= moved_at - 0.05 for o in optima.messages()),
            30.0,
            "an optimum for the moved needle",
        )
        print(
            f"during the needle drag: scene {dash.stats.rate_hz():.1f} Hz, "
            f"max tick {dash.stats.max_tick_s * 1e3:.1f} ms, {len(optima.messages())} optima"
        )
        assert dash.stats.ticks > 0
