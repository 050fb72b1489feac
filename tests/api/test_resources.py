"""Cost map (JSON and PNG), scenarios, recordings and OpenAPI through the front door on a bare bus."""

from __future__ import annotations

import numpy as np

from app.grasp import GraspProblem
from app.optimiser import compute_cost_map
from tests.api.conftest import FrontDoor

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_costmap_json_is_the_optimisers_map(door: FrontDoor) -> None:
    with door.client("observer") as observer:
        response = observer.get("/api/v1/costmap", params={"scenario": "paper-exp1", "grid": 8})
    assert response.status_code == 200
    body = response.json()
    expected = compute_cost_map(GraspProblem.from_name("paper-exp1").cost, 8)
    H = np.array([[np.inf if h is None else h for h in row] for row in body["H"]])
    assert H.shape == (8, 8)
    np.testing.assert_allclose(H, expected.H, rtol=1e-9)
    np.testing.assert_allclose(body["n"], expected.n)
    assert 0.0 < body["feasible_fraction"] <= 1.0
    assert body["usable_n"] == [0.0, 1.0]  # the paper's needle: the whole of it


def test_costmap_png_is_a_png_and_is_cached(door: FrontDoor) -> None:
    with door.client("trainee") as trainee:
        first = trainee.get("/api/v1/costmap.png", params={"grid": 16})
        second = trainee.get("/api/v1/costmap.png", params={"grid": 16})
        assert trainee.get("/api/v1/costmap.png", params={"grid": 4096}).status_code == 422
        assert trainee.get("/api/v1/costmap", params={"scenario": "no-such-scenario"}).status_code == 404
        assert trainee.get("/api/v1/costmap", params={"scenario": "../etc"}).status_code == 422
    assert first.status_code == 200 and first.headers["content-type"] == "image/png"
    assert first.content.startswith(PNG_SIGNATURE) and len(first.content) > 5000
    assert second.content == first.content
    assert second.elapsed < first.elapsed


def test_scenarios_are_listed(door: FrontDoor) -> None:
    with door.client("observer") as observer:
        body = observer.get("/api/v1/scenarios").json()
    names = {s["name"] for s in body["scenarios"]}
    assert {"paper-exp1", "sh26-port"} <= names and body["current"] == "sh26-port"
    with door.client("supervisor") as supervisor:
        unknown = supervisor.put("/api/v1/scenarios/current", json={"name": "mars"})
    assert unknown.status_code == 422 and "paper-exp1" in unknown.json()["detail"]


def test_recordings_are_listed_and_only_they_can_be_fetched(door: FrontDoor) -> None:
    directory = door.api.recordings_dir
    (directory / "run-1.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 32)
    (directory / "notes.txt").write_text("not a recording")
    with door.client("observer") as observer:
        listing = observer.get("/api/v1/recordings").json()
        fetched = observer.get("/api/v1/recordings/run-1.mcap")
        refused = [observer.get(f"/api/v1/recordings/{name}").status_code for name in ("notes.txt", "..%2F..%2Fx.mcap")]
    assert [r["name"] for r in listing["recordings"]] == ["run-1.mcap"]
    assert fetched.status_code == 200 and fetched.content.startswith(b"\x89MCAP")
    assert refused == [404, 404]


def test_openapi_lists_every_resource(door: FrontDoor) -> None:
    with door.client("observer") as observer:
        paths = set(observer.get("/openapi.json").json()["paths"])
    for resource in ("health", "state", "scenarios", "gains", "grasp/accept", "stitch", "sessions/attempts", "costmap"):
        assert f"/api/v1/{resource}" in paths, resource
