"""The views in a real browser: Debian's headless Chromium, through the front door, against the running system.

The whole system runs as real processes (router, sim, optimiser, guidance, grasp, dashboard, api); the
browser signs in with each role's link and uses the pages as a person would. The bus is watched from the
test to see what the clicks did; the training records are read from the real SQLite file.
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from app.api.records import RecordsDB
from app.api.settings import generate_tokens
from app.bus.schemas import GraspTaken, JsonCodec, Optimum, SimHand
from app.bus.session import free_tcp_port, get_config
from app.services.harness import HeadlessSystem
from app.services.launcher import services_for
from app.services.settings import Settings
from tests.browser.conftest import artifacts_dir, screenshot

START_TIMEOUT_S = 180.0  # seven processes importing numpy, Pinocchio and numba on two loaded cores
PAGE_TIMEOUT_MS = 300_000  # software WebGL at load 10: the first frames took 30-42 s, on the slow CI kind > 120 s
VISER_LOADER_EVAL = "uncaught: Evaluating a string as JavaScript violates the following Content Security Policy"
STITCH_PLAYED = re.compile(r"Run stitch from z = .*\(played\): (clear: min margin|joint-limit|near-singular)")
README_VIEWPORT = {"width": 1400, "height": 860}
# viser's notices (Mantine notifications: "Software WebGL rendering detected" on a machine without a GPU)
# cover a corner of the scene; the picture is of the scene.
REMOVE_NOTICES = "() => document.querySelectorAll('[class*=\"Notification-root\"]').forEach(n => n.remove())"
MAX_ACCEPTS = 3  # the grasp service refuses a tool outside the capture tolerance; settle and try again


@dataclass
class RunningSystem:
    bus: HeadlessSystem
    url: str  # http://127.0.0.1:PORT
    tokens: dict[str, str]  # role -> token
    database: Path

    def link(self, role: str, path: str = "/") -> str:
        return f"{self.url}{path}?token={self.tokens[role]}"


def _wait_healthy(url: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/v1/health", timeout=2.0) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"the front door at {url} did not answer within {timeout_s} s")
        time.sleep(0.2)


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningSystem]:
    tmp = tmp_path_factory.mktemp("browser")
    grants = generate_tokens()
    api_port = free_tcp_port()
    database = tmp / "records.sqlite3"
    env = {
        "NEEDLEGUIDE_API_TOKENS": json.dumps({token: grant.model_dump() for token, grant in grants.items()}),
        "NEEDLEGUIDE_API_PORT": str(api_port),
        "NEEDLEGUIDE_API_DATABASE_URL": f"sqlite:///{database}",
        "NEEDLEGUIDE_API_RECORDINGS_DIR": str(tmp / "recordings"),
    }
    # The robot streams at the tests' 250 Hz (tests/conftest.py): these tests are about the pages, the front
    # door and the records; 5 periods of watchdog slack (20 ms). The scene at 10 updates a second: at 60, the
    # software-rendered page on two loaded cores fell behind the messages and never drew a frame (screenshots
    # and the panel's buttons timed out after 120 s); at 30, two of the five tests still did in CI.
    settings = Settings(scenario="sh26-port", stale_periods=5, dashboard_port=free_tcp_port(), dashboard_rate_hz=10.0)
    bus = HeadlessSystem(settings, services=services_for(settings, headless=False), extra_env=env)
    try:
        bus.start(timeout_s=START_TIMEOUT_S)
        url = f"http://127.0.0.1:{api_port}"
        _wait_healthy(url, START_TIMEOUT_S)
        tokens: dict[str, str] = {grant.role: token for token, grant in grants.items()}
        yield RunningSystem(bus=bus, url=url, tokens=tokens, database=database)
    finally:
        bus.stop()


def _open_view(context: Any, system: RunningSystem, role: str, *, dpr: float = 0.25) -> Any:
    """Sign in with ``role``'s link, follow the landing page's link to the 3D view, wait until it is live.

    ``dpr``: the pixel density viser renders at; software WebGL on a 2-core machine: a quarter keeps the page
    lighter (a viser option)."""
    page = context.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    problems: list[str] = []  # what the page itself reports: uncaught errors, console errors (CSP refusals)
    page.on("pageerror", lambda error: problems.append(f"uncaught: {error} {error.stack}"))
    page.on("console", lambda m: problems.append(f"{m.text} {m.location}") if m.type == "error" else None)
    page.problems = problems
    page.goto(system.link(role))
    assert page.url.rstrip("/") == system.url, "the sign-in link must land on the front page without the token"
    screenshot(page, f"landing-{role}")
    link = page.get_by_role("link", name="3D guidance view")
    assert link.get_attribute("href") == "/view/"
    page.goto(f"{system.url}/view/?fixedDpr={dpr:g}")
    try:
        page.get_by_text(f"Role: {role}").wait_for()
    except Exception:
        screenshot(page, f"failed-{role}")
        (artifacts_dir() / f"failed-{role}.txt").write_text(page.inner_text("body"))
        raise
    page.get_by_text("Joint-limit and dexterity score").wait_for()  # the cost map legend: the map has arrived
    # Let the scene's first frames (shader compilation, the environment map) pass before using the page.
    for _ in range(2):
        page.evaluate("() => new Promise(done => requestAnimationFrame(() => done(true)))")
    return page


def test_no_token_no_page(context: Any, system: RunningSystem) -> None:
    page = context.new_page()
    for path in ("/", "/view/", "/sessions"):
        response = page.goto(system.url + path)
        assert response is not None and response.status == 401, path
        assert "viser" not in page.content().lower()
    screenshot(page, "no-token")


def test_the_sign_in_page_explains_the_links_and_takes_a_pasted_token(context: Any, system: RunningSystem) -> None:
    page = context.new_page()
    response = page.goto(system.url + "/")
    assert response is not None and response.status == 401
    page.get_by_role("heading", name="Sign in").wait_for()
    assert "sign in as trainee" in page.inner_text("body")  # what the links printed by needleguide up look like
    screenshot(page, "sign-in")
    page.get_by_label("Token").fill(system.tokens["observer"])
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("Signed in as").wait_for()
    assert page.url.rstrip("/") == system.url  # the pasted token left the address, as the link's does
    assert "(observer)" in page.inner_text("header")


def test_trainee_view_loads_through_the_front_door_with_the_needle_and_the_cost_map(
    context: Any, system: RunningSystem
) -> None:
    page = _open_view(context, system, "trainee")
    page.get_by_role("button", name="Accept grasp").wait_for()
    # The page runs under the front door's Content-Security-Policy without a refusal or an uncaught error,
    # but one known refusal: code in viser's bundle, called from its WebAssembly, evaluates a string, which the
    # policy refuses ('unsafe-eval' stays out of it); everything these tests use works without it.
    (artifacts_dir() / "view-trainee-console.txt").write_text("\n".join(page.problems))
    unexpected = [p for p in page.problems if not p.startswith(VISER_LOADER_EVAL)]
    assert unexpected == [], unexpected
    # "Run stitch": the grasp service plays the stitch from z*, the scene replays it and ends on its flag.
    page.get_by_role("button", name="Run stitch").click()
    page.get_by_text(STITCH_PLAYED).wait_for()
    screenshot(page, "view-trainee-stitch-played")
    # The needle is in the browser's own 3D scene: viser's scene tree (behind the panel's settings icon)
    # lists it, with its tube, the cost band drawn on it and the ghost grippers.
    page.locator("svg[class*='tabler-icon-adjustments']").first.click()
    page.get_by_text("/needle", exact=True).click()
    for child in ("/tube", "/costband", "/ghost"):
        page.get_by_text(child, exact=True).wait_for()
    screenshot(page, "view-trainee-scene-tree")
    assert page.get_by_role("button", name="Accept grasp").is_enabled()
    # The heat map image of the cost map is in the panel.
    heat_map = page.get_by_role("img").filter(has_not_text="")
    assert heat_map.count() >= 1
    path = screenshot(page, "view-trainee")
    assert path.stat().st_size > 10_000


def _records(database: Path) -> list[dict[str, Any]]:
    with sqlite3.connect(database) as db:
        db.row_factory = sqlite3.Row
        return [dict(row) for row in db.execute("SELECT * FROM attempts ORDER BY id")]


def test_a_grasp_accepted_through_the_page_is_recorded_in_the_database(context: Any, system: RunningSystem) -> None:
    bus, app = system.bus, system.bus.keys.app
    optimum = bus.wait_for(app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible, timeout_s=120.0)
    assert optimum.z_star is not None
    page = _open_view(context, system, "trainee")
    # The trainee's hand (the simulated operator) reaches for z*, pulled by the guidance; then the trainee
    # clicks the page's button, as a person would, and the grasp service judges the tool against the needle.
    taken: GraspTaken | None = None
    for _ in range(MAX_ACCEPTS):
        # (Again before each try: a watchdog trip of the loaded machine re-latches eq. 18, and the hand's
        # reach is computed through the mapping in force when it is sent.)
        bus.publish(app.sim_hand, JsonCodec(SimHand), SimHand(stamp=time.time(), z=optimum.z_star))
        bus.settle_hand(timeout_s=30.0)
        with bus.expect(app.grasp_taken, JsonCodec(GraspTaken)) as answer:
            page.get_by_role("button", name="Accept grasp").click()
            taken = answer.wait(timeout_s=60.0)
        if taken.accepted:
            break
    assert taken is not None and taken.accepted, taken
    page.get_by_text("accept requested").wait_for()
    deadline = time.monotonic() + 30.0
    while True:
        rows = [r for r in _records(system.database) if r["z_n"] is not None]
        if rows or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert rows, f"no attempt with a grasp in {system.database}: {_records(system.database)}"
    record = rows[-1]
    assert record["trainee"] == "trainee"
    assert record["status"] in ("grasped", "completed")
    assert (record["z_n"], record["z_alpha_rad"]) == pytest.approx(taken.z)
    assert record["cost_ratio"] == pytest.approx(taken.H / optimum.H, rel=1e-6)
    screenshot(page, "view-trainee-accepted")


def test_an_observer_page_cannot_change_a_gain(context: Any, system: RunningSystem) -> None:
    before = get_config(system.bus.session, system.bus.keys.app, "guidance").values["stiffness"]
    page = _open_view(context, system, "observer")
    field = page.get_by_label("Pull strength, moving [N/m]")
    apply = page.get_by_role("button", name="Apply gains")
    assert field.is_disabled() and apply.is_disabled()
    screenshot(page, "view-observer")
    # Past what the page allows: enable the inputs in the DOM and send a change and an Apply anyway. The
    # dashboard judges the sender's connection (observer), refuses both, and puts the value back.
    field.evaluate("el => { el.disabled = false; el.removeAttribute('data-disabled'); }")
    apply.evaluate("el => { el.disabled = false; el.removeAttribute('data-disabled'); }")
    field.fill("5")
    field.press("Enter")
    apply.click()
    page.get_by_text("Refused: a observer may not change").first.wait_for()
    assert get_config(system.bus.session, system.bus.keys.app, "guidance").values["stiffness"] == before
    screenshot(page, "view-observer-refused")


def test_the_3d_view_at_full_resolution_for_the_readme(chromium: Any, system: RunningSystem) -> None:
    """The observer's view (the scene without gizmos) at the README's size: docs/img/ takes it (scripts/screenshots)."""
    context = chromium.new_context(viewport=README_VIEWPORT)
    try:
        page = _open_view(context, system, "observer", dpr=1.0)
        page.get_by_text("Role: observer").wait_for()
        page.evaluate(REMOVE_NOTICES)
        for _ in range(3):
            page.evaluate("() => new Promise(done => requestAnimationFrame(() => done(true)))")
        path = artifacts_dir() / "readme-3d-view.png"
        page.screenshot(path=str(path), timeout=PAGE_TIMEOUT_MS)
        assert path.stat().st_size > 50_000  # a drawn scene, not an empty canvas
    finally:
        context.close()


def test_a_supervisor_sets_the_force_cap_and_the_motion_scale_from_the_page(
    context: Any, system: RunningSystem
) -> None:
    bus = system.bus
    page = _open_view(context, system, "supervisor")
    page.get_by_text("System settings (supervisor)").click()
    for label, value in (("Force cap [N]", "4"), ("Motion scale (PSM/MTM)", "0.25")):
        field = page.get_by_label(label)
        field.fill(value)
        field.press("Enter")
    page.get_by_role("button", name="Apply settings").click()
    page.get_by_text(re.compile(r"set guidance .*force_cap_N = 4.*; sim teleoperation_scale = 0.25")).wait_for()
    screenshot(page, "view-supervisor-settings")
    guidance = get_config(bus.session, bus.keys.app, "guidance").values
    sim = get_config(bus.session, bus.keys.app, "sim").values
    assert guidance["force_cap_N"] == 4.0 and guidance["teleoperation_scale"] == 0.25
    assert sim["teleoperation_scale"] == 0.25


def _practised(database: Path, trainee: str, times_to_grasp_s: list[float]) -> None:
    """Completed attempts of ``trainee`` written to the front door's own records file, an hour ago onwards."""
    db = RecordsDB(database)
    try:
        start = time.time() - 3600.0
        for k, seconds in enumerate(times_to_grasp_s):
            attempt = db.start(trainee=trainee, scenario="sh26-port", gains=None, now=start + 300.0 * k)
            db.update(
                attempt.id,
                status="completed",
                grasped_at=attempt.started_at + seconds,
                ended_at=attempt.started_at + seconds + 5.0,
                time_to_grasp_s=seconds,
                cost_ratio=1.0 + 0.02 * seconds,
                position_residual_mm=0.05 * seconds,
                stitch_success=True,
                joint_limit_hit=k == 0,
            )
    finally:
        db.close()


def test_a_trainees_session_history_shows_their_progress_first(context: Any, system: RunningSystem) -> None:
    _practised(system.database, "trainee", [41.0, 28.5, 19.0, 22.0, 14.5])
    page = context.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    page.goto(system.link("trainee", "/sessions"))
    page.get_by_role("heading", name="Your progress").wait_for()
    cells = page.locator("table.progress tbody tr").first.locator("td").all_inner_texts()
    own = [r for r in _records(system.database) if r["trainee"] == "trainee"]  # with any grasp taken above
    best_s = min(r["time_to_grasp_s"] for r in own if r["time_to_grasp_s"] is not None)
    assert cells[0] == "trainee" and cells[1] == str(len(own)) and cells[6] == f"{best_s:.1f}"
    assert page.get_by_role("img", name=re.compile("Learning curve")).count() == 1
    assert not page.locator("details.glossary").get_attribute("open")  # the glossary is folded
    screenshot(page, "sessions-trainee")
