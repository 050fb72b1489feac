"""Helpers shared by the dashboard tests: the front door's secret and headers, waiting on a condition, finding a
new client's panel, a stand-in robot that publishes the PSM joints and the MTM pose, and an inbox of bus
messages."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Generic, TypeVar

import numpy as np
from pydantic import SecretStr

from app.bus.cdr import JOINT_STATE, POSE_STAMPED
from app.bus.codec import Codec
from app.bus.messages import JointStateMsg, PoseMsg, Stamp
from app.bus.session import STATE, declare_publisher, declare_subscriber
from app.dashboard.roles import ROLE_HEADER, SECRET_HEADER, Role
from app.dashboard.service import Dashboard
from app.grasp import GraspProblem
from app.services.harness import HeadlessSystem
from app.services.settings import Settings

T = TypeVar("T")
FRONT_DOOR_SECRET = secrets.token_urlsafe(32)  # what the front door would present (app.dashboard.gate)


def with_secret(settings: Settings) -> Settings:
    """``settings`` with :data:`FRONT_DOOR_SECRET` as the dashboard's secret (the launcher makes one per run)."""
    return settings.model_copy(update={"dashboard_secret": SecretStr(FRONT_DOOR_SECRET)})


def as_front_door(role: str, **headers: str) -> dict[str, str]:
    """The upgrade headers of the front door's proxy for a browser of ``role``: the secret and the role."""
    return {SECRET_HEADER: FRONT_DOOR_SECRET, ROLE_HEADER: role, **headers}


def wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


def new_panel(dash: Dashboard, role: Role, before: set[int]) -> Any:
    """The panel of the client that connected after ``before`` was taken, with ``role``."""
    wait_until(lambda: any(cid not in before and p.role is role for cid, p in dash.panels.items()), 10.0, "panel")
    return next(p for cid, p in dash.panels.items() if cid not in before and p.role is role)


class Inbox(Generic[T]):
    """Every message on ``key`` while open."""

    def __init__(self, system: HeadlessSystem, key: str, codec: Codec[T]) -> None:
        self.got: list[T] = []
        self._lock = threading.Lock()
        self._sub = declare_subscriber(system.session, key, codec, self._on, counters=system.counters)

    def _on(self, received: Any) -> None:
        with self._lock:
            self.got.append(received.message)

    def messages(self) -> list[T]:
        with self._lock:
            return list(self.got)

    def close(self) -> None:
        self._sub.close()

    def __enter__(self) -> Inbox[T]:
        return self

    def __exit__(self, *_: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()


class StandInRobot:
    """Publishes ``PSM1/measured_js`` = ``q_psm`` and ``MTMR/measured_cp`` = ``T_mtmbase_mtmtip`` at 100 Hz."""

    def __init__(self, system: HeadlessSystem, problem: GraspProblem, q_psm: Any, T_mtmbase_mtmtip: Any) -> None:
        robot = system.keys.robot
        self.q_psm = np.asarray(q_psm, dtype=float)
        self.T_mtm = np.asarray(T_mtmbase_mtmtip, dtype=float)
        self.names = problem.kin.names
        self._js = declare_publisher(system.session, robot.psm_measured_js, JOINT_STATE, qos=STATE)
        self._cp = declare_publisher(system.session, robot.mtm_measured_cp, POSE_STAMPED, qos=STATE)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stand-in-robot", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            stamp = Stamp.now()
            self._js.put(JointStateMsg(stamp=stamp, name=self.names, position=self.q_psm))
            self._cp.put(PoseMsg.from_transform(self.T_mtm, stamp=stamp, frame_id="MTMR_base"))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._js.close()
        self._cp.close()

    def __enter__(self) -> StandInRobot:
        return self

    def __exit__(self, *_: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()
