"""``POST /api/v1/stitch/run`` on a real bus with the grasp service's referee: 200 with the matching preview,
403 for an observer, 422 for a bad z, 504 when the grasp service never answers; a preview is no attempt's."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.bus.counters import MessageCounters
from app.bus.schemas import Branch, GraspTaken, JsonCodec, RunStitch
from app.bus.session import (
    EVENT,
    declare_alive,
    declare_publisher,
    declare_subscriber,
    free_tcp_port,
    open_session,
    start_router,
    tcp_endpoint,
)
from app.grasp import GraspProblem
from app.services.grasp import GraspReferee
from app.services.settings import Settings
from tests.api.conftest import FrontDoor, api_settings, serve
from tests.services.referee import SCENARIO, publish_optimum, running_referee, z_star


@pytest.fixture(scope="module")
def referee(bus_endpoint: str) -> Iterator[GraspReferee]:
    with running_referee(bus_endpoint) as running:
        yield running


@pytest.fixture(scope="module")
def optimum_z(bus_endpoint: str, referee: GraspReferee) -> np.ndarray:
    z = z_star(GraspProblem.from_name(SCENARIO))
    with open_session(connect=bus_endpoint) as session:
        publish_optimum(session, referee, z)
    return z


def _wait_alive(door: FrontDoor, service: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    with door.client("observer") as observer:
        while not observer.get("/api/v1/state").json()["services"].get(service):
            if time.monotonic() > deadline:
                raise AssertionError(f"{service} not alive at the front door within {timeout_s} s")
            time.sleep(0.05)


def test_run_stitch_returns_the_preview_of_z_star(
    door: FrontDoor, referee: GraspReferee, optimum_z: np.ndarray
) -> None:
    _wait_alive(door, "grasp")
    with door.client("trainee") as trainee:
        reply = trainee.post("/api/v1/stitch/run")
        assert reply.status_code == 200, reply.text
        body = reply.json()
        latest = trainee.get("/api/v1/stitch").json()["outcome"]
    outcome = body["outcome"]
    assert outcome["kind"] == "preview" and outcome["request_id"] == body["request_id"]
    np.testing.assert_allclose(outcome["z"], optimum_z, atol=1e-12)
    assert len(outcome["trace"]["q"]) == 101
    assert outcome["joint_limit_hit"] is False and outcome["near_singular"] is False
    assert latest == outcome  # GET /stitch gives the newest outcome, preview or not


def test_a_supervisor_may_run_it_from_a_chosen_z(door: FrontDoor, referee: GraspReferee) -> None:
    _wait_alive(door, "grasp")
    with door.client("supervisor") as supervisor:
        reply = supervisor.post("/api/v1/stitch/run", json={"z": [0.3, 0.1]})
    assert reply.status_code == 200, reply.text
    assert reply.json()["outcome"]["z"] == [0.3, 0.1]


def test_an_observer_is_403_and_sends_nothing(door: FrontDoor, referee: GraspReferee) -> None:
    before = referee.ctx.counters.get(referee.ctx.keys.app.command("run_stitch")).accepted
    with door.client("observer") as observer:
        reply = observer.post("/api/v1/stitch/run", json={"z": [0.3, 0.1]})
    assert reply.status_code == 403
    assert referee.ctx.counters.get(referee.ctx.keys.app.command("run_stitch")).accepted == before


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ('{"z": [NaN, 0.0]}', "finite"),
        ('{"z": [0.5]}', "at least 2"),
        ('{"z": ["0.5", 0.0]}', "valid number"),
        ('{"z": [0.5, 0.0], "fast": true}', "Extra inputs"),
    ],
)
def test_malformed_z_is_422_at_the_door(door: FrontDoor, body: str, says: str) -> None:
    with door.client("trainee", headers={"Content-Type": "application/json"}) as trainee:
        reply = trainee.post("/api/v1/stitch/run", content=body)
    assert reply.status_code == 422 and says in reply.text


def test_z_outside_the_grasp_box_is_422_with_the_services_reason(door: FrontDoor, referee: GraspReferee) -> None:
    _wait_alive(door, "grasp")
    refused = referee.previews_refused
    with door.client("trainee") as trainee:
        reply = trainee.post("/api/v1/stitch/run", json={"z": [0.5, 3.0]})  # alpha beyond pi / 2
    assert reply.status_code == 422 and "grasp box" in reply.json()["detail"]
    assert referee.previews_refused == refused + 1


def test_a_preview_is_not_recorded_as_the_attempts_outcome(
    door: FrontDoor, bus_endpoint: str, referee: GraspReferee
) -> None:
    _wait_alive(door, "grasp")
    with door.client("trainee") as trainee, open_session(connect=bus_endpoint) as session:
        attempt = trainee.post("/api/v1/sessions/attempts", json={}).json()
        # The grasp service's verdict on the trainee's grasp, as it publishes it: the attempt is grasped.
        taken = declare_publisher(session, referee.ctx.keys.app.grasp_taken, JsonCodec(GraspTaken), qos=EVENT)
        taken.wait_for_subscribers(5.0)
        taken.put(
            GraspTaken(
                stamp=time.time(), z=(0.3, 0.1), branch=Branch(jaw_flipped=False, roll_turns=0), H=0.2, distance_m=0.0
            )
        )
        deadline = time.monotonic() + 10.0
        while trainee.get(f"/api/v1/sessions/attempts/{attempt['id']}").json()["status"] != "grasped":
            assert time.monotonic() < deadline, "the attempt was not grasped"
            time.sleep(0.05)
        taken.close()
        assert trainee.post("/api/v1/stitch/run", json={"z": [0.3, 0.1]}).status_code == 200
        record = trainee.get(f"/api/v1/sessions/attempts/{attempt['id']}").json()
    assert record["status"] == "grasped" and record["stitch_success"] is None


def test_no_answer_from_the_grasp_service_is_504(tmp_path: Path) -> None:
    """A grasp service that is alive and subscribes but never answers (stuck): a bounded wait, then 504."""
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    with start_router(endpoint), open_session(connect=endpoint) as stuck:
        keys = Settings().bus_keys().app
        token = declare_alive(stuck, keys, "grasp")
        heard: list[RunStitch] = []
        sub = declare_subscriber(
            stuck,
            keys.command("run_stitch"),
            JsonCodec(RunStitch),
            lambda r: heard.append(r.message),
            counters=MessageCounters(),
        )
        (tmp_path / "recordings").mkdir()
        with serve(Settings(connect=endpoint), api_settings(tmp_path, stitch_timeout_s=0.5)) as door:
            _wait_alive(door, "grasp")
            with door.client("trainee") as trainee:
                reply = trainee.post("/api/v1/stitch/run")
        sub.close()
        token.undeclare()
    assert reply.status_code == 504 and "within 0.5 s" in reply.json()["detail"]
    assert len(heard) == 1 and heard[0].z is None  # it was sent: the service did not answer


def test_openapi_documents_run_stitch(door: FrontDoor) -> None:
    with door.client("observer") as observer:
        run = observer.get("/openapi.json").json()["paths"]["/api/v1/stitch/run"]["post"]
    assert "Run stitch" in run["summary"] and "near_singular" in run["description"]
    assert {"403", "422", "504"} <= set(run["responses"])
