"""Writes training attempts as they progress, from the trainee's actions and the bus's events.

The grasp taken and the stitch outcome are heard on the bus, so an accept sent from the 3D dashboard is
recorded as well as one sent through the API. The cost ratio is H(z)/H(z*) with z* the newest optimum the
front door had heard when the grasp was taken (eq. 8 for both).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence

from app.api.records import AttemptRecord, RecordsDB
from app.bus.schemas import GraspTaken, Optimum, StitchOutcome

__all__ = ["UNASSIGNED", "AttemptTracker"]

UNASSIGNED = "unassigned"  # trainee of an attempt heard about on the bus from nobody the front door named
_log = logging.getLogger("app.api")


class AttemptTracker:
    """Glue between events and :class:`RecordsDB`; one unfinished attempt at a time."""

    def __init__(
        self,
        db: RecordsDB,
        *,
        scenario: Callable[[], str],
        optimum: Callable[[], Optimum | None],
    ) -> None:
        self.db = db
        self._scenario = scenario
        self._optimum = optimum
        self._lock = threading.Lock()
        self.gains: dict[str, list[float]] | None = None  # newest gains known to be in force

    def note_gains(self, mass: Sequence[float], stiffness: Sequence[float], damping: Sequence[float]) -> None:
        self.gains = {"mass": list(mass), "stiffness": list(stiffness), "damping": list(damping)}

    def start(self, trainee: str) -> AttemptRecord:
        with self._lock:
            return self.db.start(trainee=trainee, scenario=self._scenario(), gains=self.gains)

    def ensure(self, trainee: str) -> AttemptRecord:
        """The unfinished attempt, or a new one for ``trainee`` (a trainee's first action starts it)."""
        with self._lock:
            current = self.db.current()
            if current is not None and current.status == "open":
                return current
            return self.db.start(trainee=trainee, scenario=self._scenario(), gains=self.gains)

    def on_taken(self, taken: GraspTaken) -> None:
        try:
            with self._lock:
                attempt = self.db.current()
                if attempt is None or attempt.status != "open":
                    # Accepted from the 3D view without an attempt started: the trainee is who clicked.
                    trainee = taken.user or UNASSIGNED
                    attempt = self.db.start(trainee=trainee, scenario=self._scenario(), gains=self.gains)
                if not taken.accepted:
                    self.db.add_refusal(attempt.id, taken.message)
                    return
                optimum = self._optimum()
                H_star = optimum.H if optimum is not None and optimum.feasible else None
                z_star = optimum.z_star if optimum is not None and optimum.feasible else None
                ratio = taken.H / H_star if taken.H is not None and H_star not in (None, 0.0) else None
                self.db.update(
                    attempt.id,
                    status="grasped",
                    grasped_at=taken.stamp,
                    time_to_grasp_s=max(0.0, taken.stamp - attempt.started_at),
                    z_n=taken.z[0],
                    z_alpha_rad=taken.z[1],
                    z_star_n=z_star[0] if z_star else None,
                    z_star_alpha_rad=z_star[1] if z_star else None,
                    H=taken.H,
                    H_star=H_star,
                    cost_ratio=ratio,
                    distance_m=taken.distance_m,
                    position_residual_mm=taken.position_residual_mm,
                    angle_residual_deg=taken.angle_residual_deg,
                )
        except Exception:  # a bus callback: log, never raise into zenoh's thread
            _log.exception("recording a grasp taken failed")

    def on_outcome(self, outcome: StitchOutcome) -> None:
        if outcome.kind == "preview":  # a "Run stitch" from z* or a chosen z: no attempt grasped anything
            return
        try:
            with self._lock:
                attempt = self.db.current()
                if attempt is None or attempt.status != "grasped":
                    _log.warning("stitch outcome with no grasped attempt; not recorded")
                    return
                self.db.update(
                    attempt.id,
                    status="completed",
                    ended_at=outcome.stamp,
                    stitch_success=outcome.success,
                    stitch_reason=outcome.reason,
                    joint_limit_hit=outcome.joint_limit_hit,
                    peak_tracking_error_m=outcome.max_tracking_error_m,
                    peak_orientation_error_rad=outcome.max_orientation_error_rad,
                    min_limit_margin=outcome.min_limit_margin,
                    min_limit_margin_joint=outcome.min_limit_margin_joint,
                    peak_joint_speed_rad_s=outcome.peak_joint_speed_rad_s,
                    peak_joint_speed_joint=outcome.peak_joint_speed_joint,
                )
        except Exception:
            _log.exception("recording a stitch outcome failed")
