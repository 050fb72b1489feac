"""Training records in SQLite: one row per attempt, inserted at its start and updated at every event.

An attempt is ``open`` from the trainee's first action, ``grasped`` once a grasp is accepted, and
``completed`` when its stitch outcome arrives; ``abandoned`` when a new attempt starts or it is ended by
hand, ``interrupted`` when the front door finds it unfinished at start-up (it had restarted mid-attempt).
Every write is its own committed transaction (WAL, synchronous FULL), so a browser that closes or a
process that dies loses nothing already seen.

Schema versions (``PRAGMA user_version``): 1, the first; 2 adds ``min_limit_margin_joint`` and
``peak_joint_speed_joint``. Opening a database adds every column of :class:`AttemptRecord` it lacks
(``ALTER TABLE ... ADD COLUMN``, nullable, in one transaction), so an older file keeps its rows, which read
the new fields as null; a file written by a newer version (higher ``user_version``) is refused rather
than half-understood.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

__all__ = [
    "ATTEMPT_FIELDS",
    "SCHEMA_VERSION",
    "AttemptRecord",
    "AttemptStatus",
    "RecordsDB",
    "RecordsSchemaError",
    "TraineeSummary",
]

AttemptStatus = Literal["open", "grasped", "completed", "abandoned", "interrupted"]
UNFINISHED: tuple[AttemptStatus, ...] = ("open", "grasped")
SCHEMA_VERSION = 2


class RecordsSchemaError(RuntimeError):
    """The database was written by a newer NeedleGuide (its schema version is unknown here)."""


class AttemptRecord(BaseModel):
    """One attempt as stored (times are UNIX [s]; z = [n, alpha] with alpha in rad)."""

    model_config = ConfigDict(extra="forbid")

    id: int
    trainee: str
    scenario: str
    status: AttemptStatus
    started_at: float
    grasped_at: float | None = None
    ended_at: float | None = None
    time_to_grasp_s: float | None = None
    z_n: float | None = None
    z_alpha_rad: float | None = None
    z_star_n: float | None = None
    z_star_alpha_rad: float | None = None
    H: float | None = None
    H_star: float | None = None
    cost_ratio: float | None = None  # H(z) / H(z*)
    distance_m: float | None = None  # grasp point to z*'s
    position_residual_mm: float | None = None
    angle_residual_deg: float | None = None
    refusals: int = 0  # accept attempts outside the capture tolerance
    last_refusal: str | None = None
    stitch_success: bool | None = None
    stitch_reason: str | None = None
    joint_limit_hit: bool | None = None
    min_limit_margin: float | None = None  # smallest joint-limit distance along the stitch, fraction of the range
    min_limit_margin_joint: int | None = None  # the joint it was on (1-6); schema version 2
    peak_joint_speed_rad_s: float | None = None  # largest revolute |qdot| during the stitch
    peak_joint_speed_joint: int | None = None  # the joint it was on (1-6); schema version 2
    peak_tracking_error_m: float | None = None
    peak_orientation_error_rad: float | None = None
    gains: dict[str, list[float]] | None = None  # mass, stiffness, damping in force at the start
    updated_at: float


class TraineeSummary(BaseModel):
    trainee: str
    attempts: int
    completed: int
    successes: int
    mean_time_to_grasp_s: float | None
    mean_cost_ratio: float | None
    best_cost_ratio: float | None


ATTEMPT_FIELDS: tuple[str, ...] = tuple(AttemptRecord.model_fields)
_COLUMNS = {  # columns with constraints; every other one is nullable TEXT, INTEGER (bools) or REAL
    "id": "INTEGER PRIMARY KEY AUTOINCREMENT",
    "trainee": "TEXT NOT NULL",
    "scenario": "TEXT NOT NULL",
    "status": "TEXT NOT NULL",
    "started_at": "REAL NOT NULL",
    "refusals": "INTEGER NOT NULL DEFAULT 0",
    "updated_at": "REAL NOT NULL",
}
_TEXT = {"trainee", "scenario", "status", "last_refusal", "stitch_reason", "gains"}
_BOOL = {"stitch_success", "joint_limit_hit"}
_INTEGER = {"min_limit_margin_joint", "peak_joint_speed_joint"}


def _column_sql(name: str) -> str:
    if name in _COLUMNS:
        return f"{name} {_COLUMNS[name]}"
    return f"{name} {'TEXT' if name in _TEXT else 'INTEGER' if name in _BOOL | _INTEGER else 'REAL'}"


class RecordsDB:
    """The attempts table of one SQLite file; safe to call from any thread (one connection, one lock)."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._migrate()

    def _migrate(self) -> None:
        """Create the table, or add the columns an older schema version lacks (module docstring)."""
        with self._transaction() as db:
            version = int(db.execute("PRAGMA user_version").fetchone()[0])
            if version > SCHEMA_VERSION:
                raise RecordsSchemaError(
                    f"{self.path} has records schema version {version}; this NeedleGuide reads up to {SCHEMA_VERSION}"
                )
            columns = ", ".join(_column_sql(name) for name in ATTEMPT_FIELDS)
            db.execute(f"CREATE TABLE IF NOT EXISTS attempts ({columns})")
            present = {row["name"] for row in db.execute("PRAGMA table_info(attempts)")}
            self.added_columns = [name for name in ATTEMPT_FIELDS if name not in present]
            for name in self.added_columns:  # nullable, no default: old rows read null
                db.execute(f"ALTER TABLE attempts ADD COLUMN {_column_sql(name)}")
            db.execute("CREATE INDEX IF NOT EXISTS attempts_trainee ON attempts (trainee, started_at)")
            db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    # ------------------------------------------------------------------ writes
    def start(
        self, *, trainee: str, scenario: str, gains: Mapping[str, Sequence[float]] | None, now: float | None = None
    ) -> AttemptRecord:
        """Insert a new open attempt; an unfinished one is marked ``abandoned`` first (one PSM, one attempt)."""
        now = time.time() if now is None else now
        with self._transaction() as db:
            db.execute(
                "UPDATE attempts SET status='abandoned', ended_at=?, updated_at=? WHERE status IN ('open', 'grasped')",
                (now, now),
            )
            cursor = db.execute(
                "INSERT INTO attempts (trainee, scenario, status, started_at, refusals, gains, updated_at) "
                "VALUES (?, ?, 'open', ?, 0, ?, ?)",
                (trainee, scenario, now, json.dumps(dict(gains)) if gains else None, now),
            )
            attempt_id = int(cursor.lastrowid or 0)
        return self.get(attempt_id)

    def update(self, attempt_id: int, **values: Any) -> AttemptRecord:
        """Set fields of one attempt (names from :class:`AttemptRecord`)."""
        unknown = set(values) - set(ATTEMPT_FIELDS) - {"id"}
        if unknown or "id" in values:
            raise ValueError(f"not attempt fields: {sorted(unknown | ({'id'} & set(values)))}")
        values["updated_at"] = time.time()
        stored = {k: json.dumps(v) if k == "gains" and v is not None else v for k, v in values.items()}
        assignments = ", ".join(f"{name}=?" for name in stored)
        with self._transaction() as db:
            db.execute(f"UPDATE attempts SET {assignments} WHERE id=?", (*stored.values(), attempt_id))
        return self.get(attempt_id)

    def add_refusal(self, attempt_id: int, message: str | None) -> AttemptRecord:
        with self._transaction() as db:
            db.execute(
                "UPDATE attempts SET refusals=refusals+1, last_refusal=?, updated_at=? WHERE id=?",
                (message, time.time(), attempt_id),
            )
        return self.get(attempt_id)

    def mark_interrupted(self, now: float | None = None) -> int:
        """Mark every unfinished attempt ``interrupted`` (at start-up); returns how many there were."""
        now = time.time() if now is None else now
        with self._transaction() as db:
            cursor = db.execute(
                "UPDATE attempts SET status='interrupted', ended_at=?, updated_at=? "
                "WHERE status IN ('open', 'grasped')",
                (now, now),
            )
            return cursor.rowcount

    # ------------------------------------------------------------------ reads
    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[AttemptRecord]:
        with self._lock:
            rows = self._db.execute(sql, params).fetchall()
        return [_record(row) for row in rows]

    def get(self, attempt_id: int) -> AttemptRecord:
        rows = self._rows("SELECT * FROM attempts WHERE id=?", (attempt_id,))
        if not rows:
            raise KeyError(attempt_id)
        return rows[0]

    def current(self) -> AttemptRecord | None:
        """The unfinished attempt, if any."""
        rows = self._rows("SELECT * FROM attempts WHERE status IN ('open', 'grasped') ORDER BY id DESC LIMIT 1")
        return rows[0] if rows else None

    def attempts(self, *, trainee: str | None = None, limit: int = 1000) -> list[AttemptRecord]:
        """Newest first."""
        if trainee is None:
            return self._rows("SELECT * FROM attempts ORDER BY id DESC LIMIT ?", (limit,))
        return self._rows("SELECT * FROM attempts WHERE trainee=? ORDER BY id DESC LIMIT ?", (trainee, limit))

    def summaries(self) -> list[TraineeSummary]:
        sql = (
            "SELECT trainee, COUNT(*) AS attempts, SUM(status='completed') AS completed, "
            "SUM(COALESCE(stitch_success, 0)) AS successes, AVG(time_to_grasp_s) AS mean_time_to_grasp_s, "
            "AVG(cost_ratio) AS mean_cost_ratio, MIN(cost_ratio) AS best_cost_ratio "
            "FROM attempts GROUP BY trainee ORDER BY trainee"
        )
        with self._lock:
            rows = self._db.execute(sql).fetchall()
        return [TraineeSummary(**dict(row)) for row in rows]

    def csv(self, *, trainee: str | None = None) -> str:
        """Every attempt (oldest first) as CSV with a header row; gains as JSON in one column."""
        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(ATTEMPT_FIELDS)
        for record in reversed(self.attempts(trainee=trainee, limit=1_000_000)):
            row = record.model_dump()
            writer.writerow(
                json.dumps(row[name]) if name == "gains" and row[name] is not None else _cell(row[name])
                for name in ATTEMPT_FIELDS
            )
        return out.getvalue()


def _cell(value: Any) -> Any:
    if isinstance(value, str) and value[:1] in ("=", "+", "-", "@"):  # no formulas in a spreadsheet
        return "'" + value
    return "" if value is None else value


def _record(row: sqlite3.Row) -> AttemptRecord:
    data = dict(row)
    if data.get("gains") is not None:
        data["gains"] = json.loads(data["gains"])
    for name in _BOOL:
        if data.get(name) is not None:
            data[name] = bool(data[name])
    return AttemptRecord(**data)
