"""The learning curve: per trainee, attempts in order; served as a PNG to the right people only."""

from __future__ import annotations

import io
import math
from pathlib import Path

import matplotlib.image
import pytest

from app.api.records import AttemptRecord, RecordsDB
from app.reports.learning_curve import learning_curve_png, series_by_trainee
from tests.api.conftest import FrontDoor


def _attempt(
    db: RecordsDB, trainee: str, *, started_at: float, time_to_grasp_s: float | None, ratio: float | None
) -> AttemptRecord:
    record = db.start(trainee=trainee, scenario="sh26-port", gains=None, now=started_at)
    return db.update(record.id, time_to_grasp_s=time_to_grasp_s, cost_ratio=ratio)


def test_series_are_per_trainee_in_start_order_with_gaps(tmp_path: Path) -> None:
    db = RecordsDB(tmp_path / "records.sqlite3")
    try:
        _attempt(db, "bob", started_at=30.0, time_to_grasp_s=9.0, ratio=1.5)
        _attempt(db, "alice", started_at=20.0, time_to_grasp_s=None, ratio=None)  # abandoned before grasping
        _attempt(db, "alice", started_at=10.0, time_to_grasp_s=12.0, ratio=2.0)
        _attempt(db, "alice", started_at=40.0, time_to_grasp_s=6.0, ratio=1.1)
        series = series_by_trainee(db.attempts())  # newest first from the database
    finally:
        db.close()
    assert sorted(series) == ["alice", "bob"]
    alice = series["alice"]["time_to_grasp_s"]
    assert alice[0] == 12.0 and math.isnan(alice[1]) and alice[2] == 6.0
    assert series["alice"]["cost_ratio"][2] == 1.1 and series["bob"]["cost_ratio"] == [1.5]


def test_png_is_a_real_image_with_and_without_attempts(tmp_path: Path) -> None:
    db = RecordsDB(tmp_path / "records.sqlite3")
    try:
        _attempt(db, "alice", started_at=10.0, time_to_grasp_s=12.0, ratio=2.0)
        records = db.attempts()
    finally:
        db.close()
    for chosen in ([], records):
        image = matplotlib.image.imread(io.BytesIO(learning_curve_png(chosen)), format="png")
        assert image.shape[:2] == (700, 900)


def test_trainee_sees_own_curve_only_and_the_page_links_it(door: FrontDoor) -> None:
    with door.client("trainee") as trainee, door.client("supervisor") as supervisor, door.client() as anonymous:
        own = trainee.get("/api/v1/sessions/learning-curve.png")
        other = trainee.get("/api/v1/sessions/learning-curve.png", params={"trainee": "someone-else"})
        everyone = supervisor.get("/api/v1/sessions/learning-curve.png")
        nobody = anonymous.get("/api/v1/sessions/learning-curve.png")
        assert trainee.post("/api/v1/sessions/attempts", json={}).status_code == 201  # the page plots only data
        page = trainee.get("/sessions")
    assert own.status_code == 200 and own.headers["content-type"] == "image/png"
    assert own.content.startswith(b"\x89PNG")
    assert other.status_code == 403
    assert everyone.status_code == 200 and everyone.content.startswith(b"\x89PNG")
    assert nobody.status_code == 401
    assert page.status_code == 200
    assert 'src="/api/v1/sessions/learning-curve.png?trainee=trainee"' in page.text


@pytest.mark.parametrize("bad", ["../etc", "a" * 65, "x y"])
def test_bad_trainee_names_are_422(door: FrontDoor, bad: str) -> None:
    with door.client("supervisor") as supervisor:
        assert supervisor.get("/api/v1/sessions/learning-curve.png", params={"trainee": bad}).status_code == 422
