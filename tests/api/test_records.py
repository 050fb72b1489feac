"""Training records: written as an attempt progresses, exported as CSV, and kept across a restart."""

from __future__ import annotations

import csv
import io
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.api.attempts import UNASSIGNED, AttemptTracker
from app.api.records import ATTEMPT_FIELDS, SCHEMA_VERSION, RecordsDB, RecordsSchemaError
from app.bus.schemas import Branch, GraspTaken, Optimum, StitchOutcome
from app.services.settings import Settings
from tests.api.conftest import api_settings, serve

BRANCH = Branch(jaw_flipped=False, roll_turns=0)
OPTIMUM = Optimum(stamp=1.0, feasible=True, z_star=(0.6, 0.2), H=4.0, branch=BRANCH)


def _taken(
    *, accepted: bool, stamp: float, H: float | None = 5.0, message: str | None = None, user: str | None = None
) -> GraspTaken:
    return GraspTaken(
        stamp=stamp,
        z=(0.62, 0.25),
        branch=BRANCH,
        H=H,
        distance_m=0.0012,
        accepted=accepted,
        position_residual_mm=0.4,
        angle_residual_deg=1.5,
        message=message,
        user=user,
    )


@pytest.fixture
def db(tmp_path: Path) -> Iterator[RecordsDB]:
    records = RecordsDB(tmp_path / "records.sqlite3")
    yield records
    records.close()


def test_an_attempt_is_written_at_each_event(db: RecordsDB) -> None:
    tracker = AttemptTracker(db, scenario=lambda: "sh26-port", optimum=lambda: OPTIMUM)
    tracker.note_gains([1.5] * 6, [100.0] * 6, [20.0] * 6)
    started = tracker.ensure("alice")
    assert db.get(started.id).status == "open" and started.gains is not None
    tracker.on_taken(_taken(accepted=False, stamp=started.started_at + 3.0, message="=4.1 mm off; come closer"))
    tracker.on_taken(_taken(accepted=True, stamp=started.started_at + 7.5))
    grasped = db.get(started.id)
    assert grasped.status == "grasped" and grasped.refusals == 1
    assert grasped.time_to_grasp_s == pytest.approx(7.5, abs=1e-6)
    assert grasped.cost_ratio == pytest.approx(5.0 / 4.0)
    assert (grasped.z_star_n, grasped.z_star_alpha_rad) == (0.6, 0.2)
    tracker.on_outcome(
        StitchOutcome(
            stamp=started.started_at + 9.0,
            success=True,
            z=(0.62, 0.25),
            max_tracking_error_m=0.0021,
            max_orientation_error_rad=0.03,
            joint_limit_hit=False,
        )
    )
    done = db.get(started.id)
    assert done.status == "completed" and done.stitch_success is True and done.joint_limit_hit is False
    assert done.peak_tracking_error_m == pytest.approx(0.0021)
    # The next action starts a new attempt; a grasp heard only on the bus gets an unassigned one.
    tracker.on_taken(_taken(accepted=True, stamp=time.time()))
    latest = db.attempts(limit=1)[0]
    assert latest.trainee == UNASSIGNED and latest.status == "grasped"
    # One accepted from the 3D view carries who clicked: the new attempt is theirs.
    tracker.on_outcome(OUTCOME.model_copy(update={"stamp": time.time()}))
    tracker.on_taken(_taken(accepted=True, stamp=time.time(), user="bob"))
    named = db.attempts(limit=1)[0]
    assert named.id != latest.id and named.trainee == "bob" and named.status == "grasped"

    rows = list(csv.DictReader(io.StringIO(db.csv())))
    assert [r["id"] for r in rows] == [str(started.id), str(latest.id), str(named.id)]
    assert tuple(rows[0]) == ATTEMPT_FIELDS
    assert rows[0]["cost_ratio"] == "1.25" and rows[0]["trainee"] == "alice"
    assert rows[0]["last_refusal"].startswith("'=")  # a spreadsheet does not run it as a formula


def test_a_new_attempt_abandons_the_unfinished_one(db: RecordsDB) -> None:
    first = db.start(trainee="bob", scenario="paper-exp1", gains=None)
    second = db.start(trainee="bob", scenario="paper-exp1", gains=None)
    assert db.get(first.id).status == "abandoned" and db.current() == db.get(second.id)
    summary = db.summaries()
    assert [(s.trainee, s.attempts) for s in summary] == [("bob", 2)]


def test_records_survive_a_restart_and_the_unfinished_attempt_is_interrupted(bus_endpoint: str, tmp_path: Path) -> None:
    api = api_settings(tmp_path)
    settings = Settings(connect=bus_endpoint)
    with serve(settings, api) as door, door.client("trainee") as trainee:
        created = trainee.post("/api/v1/sessions/attempts", json={})
        assert created.status_code == 201
        attempt_id = created.json()["id"]
        assert trainee.get(f"/api/v1/sessions/attempts/{attempt_id}").json()["status"] == "open"
    # The front door went away mid-attempt; a new one on the same database finds it unfinished.
    with serve(settings, api) as door, door.client("supervisor") as supervisor:
        record = supervisor.get(f"/api/v1/sessions/attempts/{attempt_id}").json()
        mine = supervisor.get("/api/v1/sessions/attempts", params={"trainee": "trainee"}).json()
        exported = supervisor.get("/api/v1/sessions/export.csv")
        assert supervisor.post(f"/api/v1/sessions/attempts/{attempt_id}/end", json={}).status_code == 409
        assert supervisor.get("/api/v1/sessions/attempts/999").status_code == 404
    assert record["status"] == "interrupted" and record["ended_at"] >= record["started_at"]
    assert [r["id"] for r in mine] == [attempt_id]
    assert exported.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(exported.text)))
    assert rows[-1]["id"] == str(attempt_id) and rows[-1]["status"] == "interrupted"


OUTCOME = StitchOutcome(
    stamp=1.0,
    success=False,
    reason="joints [4] saturated",
    z=(0.62, 0.25),
    max_tracking_error_m=0.0013,
    max_orientation_error_rad=0.02,
    joint_limit_hit=True,
    min_limit_margin=0.0,
    min_limit_margin_joint=4,
    peak_joint_speed_rad_s=75.9,
    peak_joint_speed_joint=4,
)


def _completed(db: RecordsDB, outcome: StitchOutcome = OUTCOME) -> int:
    tracker = AttemptTracker(db, scenario=lambda: "paper-exp1", optimum=lambda: OPTIMUM)
    attempt = tracker.ensure("carol")
    tracker.on_taken(_taken(accepted=True, stamp=attempt.started_at + 4.0))
    tracker.on_outcome(outcome.model_copy(update={"stamp": attempt.started_at + 6.0}))
    return attempt.id


def test_stitch_figures_are_stored_and_exported(db: RecordsDB) -> None:
    record = db.get(_completed(db))
    assert record.status == "completed" and record.joint_limit_hit is True
    assert (record.min_limit_margin, record.min_limit_margin_joint) == (0.0, 4)
    assert (record.peak_joint_speed_rad_s, record.peak_joint_speed_joint) == (75.9, 4)
    assert record.peak_tracking_error_m == pytest.approx(0.0013)
    (row,) = csv.DictReader(io.StringIO(db.csv()))
    assert row["min_limit_margin"] == "0.0" and row["min_limit_margin_joint"] == "4"
    assert row["peak_joint_speed_rad_s"] == "75.9" and row["peak_joint_speed_joint"] == "4"


def test_an_outcome_from_an_older_grasp_service_leaves_the_figures_empty(db: RecordsDB) -> None:
    old = StitchOutcome(
        **OUTCOME.model_dump(
            exclude={"min_limit_margin", "min_limit_margin_joint", "peak_joint_speed_rad_s", "peak_joint_speed_joint"}
        )
    )
    record = db.get(_completed(db, old))
    assert record.status == "completed" and record.min_limit_margin is None and record.peak_joint_speed_joint is None


V1_FIELDS = [f for f in ATTEMPT_FIELDS if f not in ("min_limit_margin_joint", "peak_joint_speed_joint")]


def _v1_database(path: Path) -> None:
    """A records file as schema version 1 wrote it, with one finished attempt."""
    con = sqlite3.connect(path)
    types = {name: "REAL" for name in V1_FIELDS} | {
        "id": "INTEGER PRIMARY KEY AUTOINCREMENT",
        "trainee": "TEXT NOT NULL",
        "scenario": "TEXT NOT NULL",
        "status": "TEXT NOT NULL",
        "started_at": "REAL NOT NULL",
        "refusals": "INTEGER NOT NULL DEFAULT 0",
        "updated_at": "REAL NOT NULL",
        "last_refusal": "TEXT",
        "stitch_reason": "TEXT",
        "gains": "TEXT",
        "stitch_success": "INTEGER",
        "joint_limit_hit": "INTEGER",
    }
    columns = ", ".join(f"{name} {types[name]}" for name in V1_FIELDS)
    con.execute(f"CREATE TABLE attempts ({columns})")
    con.execute(
        "INSERT INTO attempts (trainee, scenario, status, started_at, refusals, updated_at, stitch_success, "
        "joint_limit_hit, min_limit_margin, peak_joint_speed_rad_s) VALUES ('dave', 'sh26-port', 'completed', 10.0, 0, "
        "20.0, 1, 0, 0.045, 6.99)"
    )
    con.execute("PRAGMA user_version=1")
    con.commit()
    con.close()


def test_a_version_1_database_is_migrated_in_place(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite3"
    _v1_database(path)
    db = RecordsDB(path)
    try:
        assert db.added_columns == ["min_limit_margin_joint", "peak_joint_speed_joint"]
        (old,) = db.attempts()
        assert old.trainee == "dave" and old.stitch_success is True and old.min_limit_margin == 0.045
        assert old.min_limit_margin_joint is None and old.peak_joint_speed_joint is None
        assert db.update(old.id, min_limit_margin_joint=5).min_limit_margin_joint == 5
        assert db.start(trainee="erin", scenario="sh26-port", gains=None).status == "open"
    finally:
        db.close()
    again = RecordsDB(path)
    try:
        assert again.added_columns == [] and len(again.attempts()) == 2
    finally:
        again.close()
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 2
    con.close()


def test_a_database_from_a_newer_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "future.sqlite3"
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    con.close()
    with pytest.raises(RecordsSchemaError, match="schema version 3"):
        RecordsDB(path)


def test_the_history_page_shows_the_stitch_figures(bus_endpoint: str, tmp_path: Path) -> None:
    api = api_settings(tmp_path)
    db = RecordsDB(api.database_path)
    _completed(db)
    db.close()
    with serve(Settings(connect=bus_endpoint), api) as door, door.client("supervisor") as supervisor:
        page = supervisor.get("/sessions")
    assert page.status_code == 200
    for header in ("min limit margin [of range]", "peak joint speed [rad/s]", "on joint", "limit contact"):
        assert f"<th>{header}</th>" in page.text
    assert "<td>75.9</td>" in page.text and "<td>True</td>" in page.text
