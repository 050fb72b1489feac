"""Bad input: 413 for oversized bodies, 429 past the command rate, 422 for invalid values, never a 500."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.services.settings import Settings
from tests.api.conftest import FrontDoor, api_settings, serve

TABLE_I = {"mass": [1.5] * 6, "stiffness": [100.0] * 6, "damping": [20.0] * 6}


def test_oversized_bodies_are_refused(door: FrontDoor) -> None:
    big = b'{"trainee": "' + b"a" * (70 * 1024) + b'"}'
    with door.client("trainee") as trainee:
        declared = trainee.post("/api/v1/sessions/attempts", content=big, headers={"Content-Type": "application/json"})

        def chunks() -> Iterator[bytes]:
            for start in range(0, len(big), 4096):
                yield big[start : start + 4096]

        streamed = trainee.post(
            "/api/v1/sessions/attempts", content=chunks(), headers={"Content-Type": "application/json"}
        )
    assert declared.status_code == 413 and "65536" in declared.json()["detail"]
    assert streamed.status_code == 413  # chunked: no Content-Length to trust


def test_commands_are_rate_limited_per_token(bus_endpoint: str, tmp_path: Path) -> None:
    api = api_settings(tmp_path, command_rate_per_s=20.0, command_burst=20)
    with (
        serve(Settings(connect=bus_endpoint), api) as d,
        d.client("supervisor") as supervisor,
        d.client("trainee") as trainee,
    ):
        # A command that is cheap after the checks: with no grasp service on this bus, an accept is a 503 at once.
        codes = [supervisor.post("/api/v1/grasp/accept").status_code for _ in range(30)]
        # Another token has its own bucket; reads are not commands.
        other = trainee.post("/api/v1/sessions/attempts", json={}).status_code
        read = supervisor.get("/api/v1/state").status_code
    assert codes[:20] == [503] * 20, codes  # the burst (30 requests take far less than the 1 s a refill takes)
    assert 429 in codes[20:]
    assert other == 201 and read == 200


@pytest.mark.parametrize(
    ("body", "says"),
    [
        (
            '{"mass": [NaN, 1.5, 1.5, 1.5, 1.5, 1.5], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1]}',
            "finite",
        ),
        ('{"mass": [1.5, 1.5], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1]}', "at least 6"),
        ('{"mass": ["1.5",1,1,1,1,1], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1]}', "valid number"),
        ('{"mass": [1,1,1,1,1,1], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1], "x": 1}', "Extra"),
        ('{"mass": [-1,1,1,1,1,1], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1]}', "greater than"),
        ('{"mass": [1,1,1,1,1,1], "stiffness": [1e9,100,100,1,1,1], "damping": [20,20,20,1,1,1]}', "less than"),
        ('{"mass": [1,1,1,1,1,1], "stiffness": [100,100,100,1,1,1], "damping": [20,20,20,1,1,1e400]}', "finite"),
        ("not json", "JSON"),
    ],
)
def test_malformed_gains_are_422(door: FrontDoor, body: str, says: str) -> None:
    with door.client("supervisor") as supervisor:
        response = supervisor.put("/api/v1/gains", content=body, headers={"Content-Type": "application/json"})
    assert response.status_code == 422, response.text
    assert says.lower() in json.dumps(response.json()).lower()


@pytest.mark.parametrize(
    ("gains", "says"),
    [
        # K_p = 1000 N/m at the 30 mm working error asks 30 N of a 3 N cap.
        ({**TABLE_I, "stiffness": [1000.0, 100.0, 100.0, 1.0, 1.0, 1.0]}, "above the cap 3 N"),
        # K_d dt / m = 20 * 1e-3 / 0.005 = 4: the sampled loop diverges at 1 kHz.
        ({"mass": [0.005] * 6, "stiffness": [100.0] * 3 + [1.0] * 3, "damping": [20.0] * 6}, "unstable"),
    ],
)
def test_unstable_or_over_cap_gains_are_refused_with_the_reason(door: FrontDoor, gains: dict, says: str) -> None:
    with door.client("supervisor") as supervisor:
        response = supervisor.put("/api/v1/gains", json=gains)
    assert response.status_code == 422
    assert says in response.json()["detail"]


def test_valid_gains_without_a_guidance_service_are_503(door: FrontDoor) -> None:
    gains = {**TABLE_I, "stiffness": [100.0] * 3 + [1.0] * 3}
    with door.client("supervisor") as supervisor:
        assert supervisor.put("/api/v1/gains", json=gains).status_code == 503
        assert supervisor.get("/api/v1/gains").status_code == 503


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=7) | st.dictionaries(st.text(max_size=12), inner, max_size=4),
    max_leaves=20,
)
_field_bodies = st.fixed_dictionaries(
    {},
    optional={
        "mass": _json,
        "stiffness": _json,
        "damping": _json,
        "name": _json,
        "trainee": _json,
        "status": _json,
    },
)
_targets = st.sampled_from(
    [
        ("PUT", "/api/v1/gains"),
        ("PUT", "/api/v1/scenarios/current"),
        ("POST", "/api/v1/sessions/attempts"),
        ("POST", "/api/v1/sessions/attempts/1/end"),
        ("GET", "/api/v1/costmap"),
    ]
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(target=_targets, body=_json | _field_bodies, raw=st.booleans(), query=st.text(max_size=10))
def test_fuzzed_requests_never_500(
    door: FrontDoor, target: tuple[str, str], body: object, raw: bool, query: str
) -> None:
    method, path = target
    content = json.dumps(body, allow_nan=True).encode() if not raw else str(body).encode()
    params = {"grid": query, "scenario": query} if method == "GET" else None
    with door.client("supervisor") as supervisor:
        response = supervisor.request(
            method, path, content=content, params=params, headers={"Content-Type": "application/json"}
        )
    assert response.status_code < 500 or response.status_code == 503, (response.status_code, response.text)
    if response.status_code == 503:
        assert path in ("/api/v1/gains", "/api/v1/scenarios/current")  # valid, but nobody on the bus to take it
    assert math.isfinite(len(response.content))
