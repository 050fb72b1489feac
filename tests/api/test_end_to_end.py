"""The front door on the real headless system: gains set through the API reach the guidance, and a grasp
accepted through the API (after the simulated hand was driven over the bus) is recorded with its stitch."""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.bus.schemas import JsonCodec, Optimum, SimHand
from app.bus.session import get_config
from app.services.harness import HeadlessSystem
from app.services.settings import Settings
from tests.api.conftest import FrontDoor, api_settings, serve

# Translational K_p lowered from Table I's 100 N/m; rotational axes as the guidance service's defaults.
GAINS = {
    "mass": [1.5, 1.5, 1.5, 0.002, 0.002, 0.002],
    "stiffness": [80.0, 80.0, 80.0, 1.0, 1.0, 1.0],
    "damping": [20.0, 20.0, 20.0, 0.07, 0.07, 0.07],
}


@pytest.fixture(scope="module")
def system() -> Iterator[HeadlessSystem]:
    # 5 periods (20 ms at the tests' 250 Hz) of watchdog slack, as in tests/services/test_end_to_end.py.
    with HeadlessSystem(Settings(scenario="sh26-port", stale_periods=5)) as running:
        yield running


@pytest.fixture(scope="module")
def live(system: HeadlessSystem, tmp_path_factory: pytest.TempPathFactory) -> Iterator[FrontDoor]:
    # The verdict waits on the grasp service, which shares two cores with the real-time services:
    # 20 s, not the default 5, on a loaded machine.
    api = api_settings(Path(tmp_path_factory.mktemp("live")), accept_timeout_s=20.0)
    with serve(system.settings, api) as door:
        yield door


MAX_ACCEPTS = 3


def _wait_state(door: FrontDoor, ready: str, timeout_s: float = 90.0) -> dict:  # cold kernel cache in CI
    deadline = time.monotonic() + timeout_s
    with door.client("observer") as observer:
        while time.monotonic() < deadline:
            state = observer.get("/api/v1/state").json()
            if ready == "optimum" and state["optimum"] and state["optimum"]["message"]["feasible"]:
                return state
            time.sleep(0.1)
    raise AssertionError(f"no {ready} in /api/v1/state within {timeout_s} s")


def test_gains_set_through_the_api_are_in_force(system: HeadlessSystem, live: FrontDoor) -> None:
    with live.client("supervisor") as supervisor, live.client("trainee") as trainee:
        before = supervisor.get("/api/v1/gains")
        assert before.status_code == 200, before.text
        changed = supervisor.put("/api/v1/gains", json=GAINS)
        assert changed.status_code == 200, changed.text
        assert changed.json()["confirmed"] is True
        assert trainee.put("/api/v1/gains", json=GAINS).status_code == 403  # the supervisor tunes the controller
    in_force = get_config(system.session, system.keys.app, "guidance").values
    for name, values in GAINS.items():
        np.testing.assert_allclose(in_force[name], values)  # type: ignore[arg-type]
    omega = changed.json()["natural_frequency_rad_s"][0]
    assert omega == pytest.approx(np.sqrt(80.0 / 1.5))


def test_a_grasp_accepted_through_the_api_is_recorded(system: HeadlessSystem, live: FrontDoor) -> None:
    state = _wait_state(live, "optimum")
    assert all(state["services"][s] for s in ("sim", "optimiser", "guidance", "grasp", "api"))
    optimum = Optimum.model_validate_json(json.dumps(state["optimum"]["message"]))
    assert optimum.z_star is not None
    with live.client("trainee") as trainee:
        attempt = trainee.post("/api/v1/sessions/attempts", json={}).json()
        # The trainee's hand (the simulated operator) reaches for z*, pulled by the guidance; the jaws close
        # once it has settled, and again after more settling if the grasp service refused (it says how far off).
        keys = system.keys.app
        for _ in range(MAX_ACCEPTS):
            # The reach again before each try: a watchdog trip of the loaded machine re-latches eq. 18, and
            # the hand's reach is computed through the mapping in force when it is sent.
            system.publish(keys.sim_hand, JsonCodec(SimHand), SimHand(stamp=time.time(), z=optimum.z_star))
            system.settle_hand(timeout_s=20.0)
            result = trainee.post("/api/v1/grasp/accept", params={"wait_stitch": "true"})
            assert result.status_code == 200, result.text
            body = result.json()
            if body["grasp"]["accepted"]:
                break
        record = trainee.get(f"/api/v1/sessions/attempts/{attempt['id']}").json()
        exported = trainee.get("/api/v1/sessions/export.csv", params={"trainee": "trainee"}).text
        # A bounded load loop on the state endpoint, with the whole system running (reported as a figure).
        latencies = []
        for _ in range(200):
            start = time.perf_counter()
            assert trainee.get("/api/v1/state").status_code == 200
            latencies.append(time.perf_counter() - start)
    grasp, stitch = body["grasp"], body["stitch"]
    assert body["attempt_id"] == attempt["id"]
    assert grasp["accepted"], grasp["message"]
    assert stitch is not None and stitch["success"]
    assert record["status"] == "completed" and record["trainee"] == "trainee"
    assert record["cost_ratio"] == pytest.approx(grasp["H"] / optimum.H, rel=1e-9)
    assert record["time_to_grasp_s"] > 0.5
    assert record["position_residual_mm"] == pytest.approx(grasp["position_residual_mm"])
    assert record["peak_tracking_error_m"] == pytest.approx(stitch["max_tracking_error_m"])
    assert record["joint_limit_hit"] is stitch["joint_limit_hit"]
    # The grasp service's figures reach the record as sent (a stitch without limit contact keeps a margin).
    assert record["min_limit_margin"] == pytest.approx(stitch["min_limit_margin"]) and record["min_limit_margin"] > 0
    assert record["peak_joint_speed_rad_s"] == pytest.approx(stitch["peak_joint_speed_rad_s"])
    assert record["peak_joint_speed_joint"] == stitch["peak_joint_speed_joint"] in range(1, 7)
    assert record["gains"] is not None and record["gains"]["stiffness"][0] == 80.0
    rows = list(csv.DictReader(io.StringIO(exported)))
    assert rows[-1]["id"] == str(attempt["id"]) and rows[-1]["status"] == "completed"
    p50, p99 = np.percentile(latencies, [50, 99])
    print(f"GET /api/v1/state with the system running: p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms (200 requests)")
