"""The sign-in page: a browser without a valid token gets a page that says how to sign in; API clients get JSON."""

from __future__ import annotations

import re

import pytest

from tests.api.conftest import FrontDoor

BROWSER_ACCEPT = "text/html,application/xhtml+xml,application/xml;q=0.9,*/*;q=0.8"  # what Chromium sends


@pytest.mark.parametrize("path", ["/", "/sessions"])
def test_a_browser_without_a_token_gets_the_sign_in_page(door: FrontDoor, path: str) -> None:
    with door.client(headers={"Accept": BROWSER_ACCEPT}) as browser:
        page = browser.get(path)
    assert page.status_code == 401
    assert page.headers["content-type"].startswith("text/html")
    assert page.headers["www-authenticate"] == "Bearer"
    assert re.search(rf'<form class="signin" method="get" action="{path}">', page.text)
    assert '<input id="token" name="token" type="password"' in page.text
    assert f"{door.url}/?token=" in page.text  # what a sign-in link looks like, at this address
    assert 'class="problem"' not in page.text  # nothing was wrong: no token was sent
    assert "<script" not in page.text


@pytest.mark.parametrize("accept", [None, "application/json", "*/*"])
def test_an_api_client_still_gets_the_json_401(door: FrontDoor, accept: str | None) -> None:
    with door.client(headers={"Accept": accept} if accept else None) as client:
        response = client.get("/")
    assert response.status_code == 401
    assert response.json()["detail"].startswith("a token is required")


def test_a_pasted_token_signs_in_as_the_link_does(door: FrontDoor) -> None:
    with door.client(headers={"Accept": BROWSER_ACCEPT}) as browser:
        signed_in = browser.get("/", params={"token": door.tokens["trainee"]})  # what the form submits
        assert signed_in.status_code == 200
        assert "Signed in as" in signed_in.text and "(trainee)" in signed_in.text
        assert "token=" not in str(signed_in.url)
        assert browser.cookies.get("needleguide_token") == door.tokens["trainee"]
        assert browser.get("/sessions").status_code == 200  # the cookie carries the sign-in to the other page


def test_an_old_or_wrong_token_says_so_on_the_sign_in_page(door: FrontDoor) -> None:
    with door.client(headers={"Accept": BROWSER_ACCEPT}) as browser:
        pasted = browser.get("/", params={"token": "not-a-token"})
        assert pasted.status_code == 401 and 'class="problem"' in pasted.text
        assert "the token is not valid" in pasted.text and "latest" in pasted.text
        assert browser.cookies.get("needleguide_token") is None  # no cookie for a bad token
        browser.cookies.set("needleguide_token", "x" * 43)  # a cookie left by an earlier start
        stale = browser.get("/sessions")
    assert stale.status_code == 401 and "the token is not valid" in stale.text


def test_the_landing_page_says_what_the_optimiser_is_doing(door: FrontDoor) -> None:
    with door.client("trainee", headers={"Accept": BROWSER_ACCEPT}) as browser:
        page = browser.get("/")
    assert page.status_code == 200
    # the test's bus has no optimiser: the page says what it is waiting for
    assert '<p class="status">Waiting for the optimiser&#x27;s first optimum' in page.text
