"""Authentication, roles, Origin and CORS: 401 without a valid token (or with one in the URL), 403 for the wrong
role or origin."""

from __future__ import annotations

import pytest

from tests.api.conftest import FrontDoor

READS = [
    "/api/v1/state",
    "/api/v1/scenarios",
    "/api/v1/stitch",
    "/api/v1/sessions/attempts",
    "/api/v1/sessions/trainees",
    "/api/v1/sessions/export.csv",
    "/api/v1/recordings",
    "/api/v1/costmap?grid=4",
    "/",
    "/sessions",
    "/docs",
    "/openapi.json",
]
# (method, path, body): every state-changing endpoint, with a body that is valid for it.
CHANGES = [
    ("PUT", "/api/v1/gains", {"mass": [1.5] * 6, "stiffness": [100.0] * 6, "damping": [20.0] * 6}),
    ("PUT", "/api/v1/scenarios/current", {"name": "paper-exp1"}),
    ("POST", "/api/v1/grasp/accept", None),
    ("POST", "/api/v1/stitch/run", None),
    ("POST", "/api/v1/sessions/attempts", {}),
    ("POST", "/api/v1/sessions/attempts/1/end", {"status": "abandoned"}),
]


def test_health_needs_no_token(door: FrontDoor) -> None:
    with door.client() as client:
        response = client.get("/api/v1/health")
    assert response.status_code == 200
    assert response.json() == {"status": "ok", "bus": True}


@pytest.mark.parametrize("path", READS)
def test_reads_need_a_valid_token(door: FrontDoor, path: str) -> None:
    with door.client() as anonymous, door.client(headers={"Authorization": "Bearer " + "x" * 43}) as forged:
        missing, wrong = anonymous.get(path), forged.get(path)
    assert missing.status_code == 401 and wrong.status_code == 401
    assert missing.headers["www-authenticate"] == "Bearer"
    with door.client("observer") as observer:
        assert observer.get(path).status_code == 200


@pytest.mark.parametrize(("method", "path", "body"), CHANGES)
def test_an_observer_changes_nothing(door: FrontDoor, method: str, path: str, body: object) -> None:
    with door.client() as anonymous, door.client("observer") as observer:
        assert anonymous.request(method, path, json=body).status_code == 401
        response = observer.request(method, path, json=body)
    assert response.status_code == 403, response.text
    assert "observer" in response.json()["detail"]


def test_trainee_limits(door: FrontDoor) -> None:
    gains = CHANGES[0][2]
    with door.client("trainee") as trainee:
        assert trainee.put("/api/v1/scenarios/current", json={"name": "paper-exp1"}).status_code == 403
        refused = trainee.put("/api/v1/gains", json=gains)
        assert refused.status_code == 403, refused.text
        assert refused.json()["detail"] == "a trainee may not set gains; allowed for: supervisor"
        assert trainee.post("/api/v1/sessions/attempts", json={"trainee": "someone-else"}).status_code == 403


@pytest.mark.parametrize("path", [p for p in READS if p.startswith("/api/v1/")])
def test_a_token_in_the_url_of_the_api_is_refused_and_says_why(door: FrontDoor, path: str) -> None:
    with door.client() as anonymous, door.client("observer") as observer:
        for client in (anonymous, observer):  # even beside a valid header: the URL already leaked it
            response = client.get(path, params={"token": door.tokens["observer"]})
            assert response.status_code == 401, response.text
            assert "a token in the URL is accepted only by a sign-in link" in response.json()["detail"]


def test_a_query_token_on_a_change_is_refused(door: FrontDoor) -> None:
    with door.client() as anonymous:
        response = anonymous.post("/api/v1/sessions/attempts", params={"token": door.tokens["supervisor"]}, json={})
    assert response.status_code == 401 and "sign-in link" in response.json()["detail"]


def test_the_sign_in_link_sets_the_cookie_which_then_signs_requests_in(door: FrontDoor) -> None:
    with door.client() as browser:
        signed_in = browser.get("/", params={"token": door.tokens["supervisor"]})
        assert signed_in.status_code == 200 and "supervisor" in signed_in.text
        assert "token=" not in str(signed_in.url)  # the redirect took the token out of the address
        cookie = browser.cookies.get("needleguide_token")
        assert cookie == door.tokens["supervisor"]
        assert browser.get("/api/v1/state").status_code == 200  # the cookie signs API reads in
        # A cookie alone does not change state: a page must also send the front door's Origin.
        assert browser.post("/api/v1/sessions/attempts", json={}).status_code == 403
        ok = browser.post("/api/v1/sessions/attempts", json={}, headers={"Origin": door.origin})
        assert ok.status_code == 201 and ok.json()["trainee"] == "supervisor"
        assert browser.get("/", params={"token": "y" * 43}).status_code == 401


def test_a_foreign_origin_is_refused_and_cors_is_closed(door: FrontDoor) -> None:
    with door.client("supervisor") as supervisor:
        foreign = supervisor.post("/api/v1/sessions/attempts", json={}, headers={"Origin": "http://evil.example"})
        assert foreign.status_code == 403 and "origin" in foreign.json()["detail"]
        read = supervisor.get("/api/v1/state", headers={"Origin": "http://evil.example"})
        assert read.status_code == 200 and "access-control-allow-origin" not in read.headers
        preflight = supervisor.options(
            "/api/v1/gains",
            headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "PUT"},
        )
        assert "access-control-allow-origin" not in preflight.headers


def test_pages_send_security_headers(door: FrontDoor) -> None:
    with door.client("observer") as observer:
        page = observer.get("/sessions")
    assert page.status_code == 200 and "<table>" in page.text
    assert page.headers["x-frame-options"] == "DENY"
    assert "default-src 'self'" in page.headers["content-security-policy"]
    assert page.headers["referrer-policy"] == "no-referrer"
