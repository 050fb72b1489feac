"""The gizmos a trainee drags (client-scoped viser transform controls) and the jog keys, enforced on the server.

Each connection whose role may ``drive`` gets its own hand gizmo (``/drive/hand``, at the PSM tool tip),
each one that may ``move_needle`` its own needle gizmo (``/drive/needle``, at the needle frame); an
observer's connection gets none, so it has nothing to drag, and viser routes a gizmo message only to
the scope that owns the named node. Every callback still checks, on the server, that the sender owns
the gizmo and that its role allows the action, then validates the pose (:func:`~app.dashboard.hand.browser_pose`:
finite, unit quaternion, inside the workspace) and the message through its schema; a refusal is counted
(:class:`~app.dashboard.commands.CommandHandlers`), shown to that client, and its gizmo is put back.

Hand. The first touch (drag or jog) while nothing holds the master asks for the MTM's pose: a
subscription to ``MTMR/measured_cp`` lives only until one sample arrives (the sim publishes it at
1 kHz; the dashboard does not decode it otherwise), then the tick thread latches eq. (18) from it and
the PSM's measured tool pose (:class:`~app.dashboard.hand.HandCoupling`) and sends the held target.
From then on the hand holds the master: every gizmo pose becomes a ``needleguide/sim/hand`` MTM target,
at most :data:`~app.dashboard.hand.HAND_RATE_HZ` per second (the newest pose waits for the tick when one
is not due yet; a drag's end is sent at once). "Let go" (or a reset or scenario sent from this
dashboard) releases it; the gizmos then follow the tool again.

Needle. A drag sends :func:`~app.dashboard.hand.needle_step` nudges from the pose last sent towards the
gizmo, at most :data:`~app.dashboard.hand.NEEDLE_RATE_HZ` per second; the optimiser re-optimises in its
own process and the tick redraws the optimum and the cost map as they arrive, so the scene never waits
for a solve.

Callbacks are coroutines (in order on viser's event loop, never blocking it); the tick thread calls
:meth:`DriveControls.tick`. One lock guards the shared state.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from app.bus.messages import PoseMsg
from app.bus.session import Latest
from app.dashboard.commands import CommandHandlers, Outcome
from app.dashboard.errors import DashboardError, PermissionRefused
from app.dashboard.hand import (
    GRAB_TIMEOUT_S,
    HAND_RATE_HZ,
    NEEDLE_RATE_HZ,
    HandCoupling,
    RateLimit,
    browser_pose,
    check_hand_reach,
    check_needle_offset,
    jogged,
    needle_step,
    wxyz_from_transform,
)
from app.dashboard.roles import PERMISSIONS, Action, Role
from app.kinematics.se3 import Array

__all__ = ["FOLLOW_PERIOD_S", "GIZMO_NAMES", "JOG_KEYS", "DriveControls"]

Kind = Literal["hand", "needle"]
GIZMO_NAMES: dict[Kind, str] = {"hand": "/drive/hand", "needle": "/drive/needle"}
_ACTION: dict[Kind, Action] = {"hand": "drive", "needle": "move_needle"}
FOLLOW_PERIOD_S = 0.1  # [s] idle gizmos are moved to the tool / the needle at most 10 times a second
NEEDLE_REBASE_S = 0.5  # [s] after this long without a nudge a drag starts from the measured needle pose
_MOVED_M, _MOVED_RAD = 1e-5, 1e-3  # an idle gizmo is moved only when its target moved more than this
# Jog keys: (hotkey, tool axis, sign, label). Not W A S D Q E or the arrows, which steer viser's camera.
JOG_KEYS: tuple[tuple[str, int, float, str], ...] = (
    ("L", 0, 1.0, "Jog tool +x"),
    ("J", 0, -1.0, "Jog tool -x"),
    ("I", 1, 1.0, "Jog tool +y"),
    ("K", 1, -1.0, "Jog tool -y"),
    ("O", 2, 1.0, "Jog tool +z (advance)"),
    ("U", 2, -1.0, "Jog tool -z (retract)"),
)
_GIZMO_SCALE_M = {"hand": 0.02, "needle": 0.015}


@dataclass
class _Client:
    client: Any
    role: Role
    gizmos: dict[Kind, Any] = field(default_factory=dict)
    shown: dict[Kind, Array] = field(default_factory=dict)  # the pose the server last gave each gizmo
    dragging: set[Kind] = field(default_factory=set)
    commands: dict[str, Any] = field(default_factory=dict)  # jog label -> viser CommandHandle


@dataclass
class _Target:
    T_world: Array
    client_id: int
    role: Role


@dataclass
class _Grab:
    client_id: int
    requested_s: float  # monotonic


def _moved(a: Array, b: Array) -> bool:
    if float(np.linalg.norm(a[:3, 3] - b[:3, 3])) > _MOVED_M:
        return True
    cos = (float(np.trace(a[:3, :3] @ b[:3, :3].T)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, cos))) > _MOVED_RAD


class DriveControls:
    """Per-client gizmos and jog commands; the hand's coupling to the master; needle nudges."""

    def __init__(
        self,
        handlers: CommandHandlers,
        *,
        role_for: Callable[[int | None], Role],
        notify: Callable[[int, Outcome], None],
        subscribe_mtm: Callable[[], Latest[PoseMsg]],
        scale: float,
        T_world_psmbase: Array,
        T_world_needle_start: Array,
        registration: Array | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.handlers = handlers
        self._role_for = role_for
        self._notify = notify
        self._subscribe_mtm = subscribe_mtm
        self.scale = scale
        self._clock = clock
        self._lock = threading.RLock()
        self.clients: dict[int, _Client] = {}
        self.coupling: HandCoupling | None = None
        # R_c of eq. (18): configured, else learned at the first grab and kept (as the guidance keeps it)
        self.registration = registration
        self.T_world_hand: Array | None = None  # where the hand holds the master (world), None: let go
        self._grab: _Grab | None = None
        self._mtm: Latest[PoseMsg] | None = None
        self._hand_target: _Target | None = None
        self._hand_rate = RateLimit(1.0 / HAND_RATE_HZ)
        self._needle_target: _Target | None = None
        self._needle_sent: Array | None = None  # the needle pose after the nudges sent so far
        self._needle_sent_s = -math.inf
        self._needle_rate = RateLimit(1.0 / NEEDLE_RATE_HZ)
        self._follow_due_s = -math.inf
        self.T_world_tip: Array | None = None
        self.T_world_needle = np.array(T_world_needle_start, dtype=float)
        self.set_scenario(T_world_psmbase, T_world_needle_start)

    # ------------------------------------------------------------------ setup
    def set_scenario(self, T_world_psmbase: Array, T_world_needle_start: Array) -> None:
        """A new scenario: where the PSM base and the needle's start are; the hand lets go (the sim rebuilt)."""
        with self._lock:
            self.T_world_psmbase = np.array(T_world_psmbase, dtype=float)
            self.T_world_needle_start = np.array(T_world_needle_start, dtype=float)
            self.T_world_needle = self.T_world_needle_start.copy()
            self.release()

    def add_client(self, client: Any, role: Role) -> None:
        """Gizmos and jog keys for the actions ``role`` has; nothing for an observer."""
        entry = _Client(client, role)
        allowed = PERMISSIONS[role]
        kinds: tuple[Kind, ...] = ("hand", "needle")
        for kind in kinds:
            if _ACTION[kind] not in allowed:
                continue
            start = self.T_world_tip if kind == "hand" else self.T_world_needle
            T = start if start is not None else self.T_world_psmbase
            handle = client.scene.add_transform_controls(
                GIZMO_NAMES[kind],
                scale=_GIZMO_SCALE_M[kind],
                depth_test=False,
                position=tuple(float(v) for v in T[:3, 3]),
                wxyz=tuple(float(v) for v in wxyz_from_transform(T)),
            )
            handle.on_update(self._gizmo_callback(kind, client.client_id))
            entry.gizmos[kind] = handle
            entry.shown[kind] = np.array(T, dtype=float)
        if "drive" in allowed:
            for hotkey, axis, sign, label in JOG_KEYS:
                command = client.gui.add_command(label, description="1 mm along the tool's own axis", hotkey=hotkey)
                command.on_trigger(self._jog_callback(client.client_id, axis, sign))
                entry.commands[label] = command
        with self._lock:
            self.clients[client.client_id] = entry

    def _gizmo_callback(self, kind: Kind, owner: int) -> Callable[[Any], Coroutine[Any, Any, None]]:
        async def on_update(event: Any) -> None:
            self.gizmo_event(kind, owner, event.client_id, event.phase, event.target.position, event.target.wxyz)

        return on_update

    def _jog_callback(self, owner: int, axis: int, sign: float) -> Callable[[Any], Coroutine[Any, Any, None]]:
        async def on_trigger(event: Any) -> None:
            self.jog(owner, event.client_id, axis, sign)

        return on_trigger

    def remove_client(self, client_id: int) -> None:
        with self._lock:
            self.clients.pop(client_id, None)

    # ------------------------------------------------------------------ events (viser's event loop)
    def _check(self, kind: Kind, owner: int, sender: int | None) -> Role:
        role = self._role_for(sender)
        if sender != owner:
            raise PermissionRefused(f"client {sender} may not move client {owner}'s {kind} gizmo")
        if _ACTION[kind] not in PERMISSIONS[role]:
            raise PermissionRefused(f"a {role.value} may not {_ACTION[kind].replace('_', ' ')}")
        return role

    def _refuse(self, kind: Kind, owner: int, sender: int | None, reason: str) -> None:
        outcome = self.handlers.refuse(reason)
        self._put_back(owner, kind)
        self._notify(sender if sender is not None else owner, outcome)

    def gizmo_event(
        self, kind: Kind, owner: int, sender: int | None, phase: str, position: Any, wxyz: Any
    ) -> Outcome | None:
        """One message of a gizmo drag (``phase`` start/update/end); returns the refusal, if any."""
        try:
            role = self._check(kind, owner, sender)
            T = browser_pose(position, wxyz)
            if kind == "hand":
                check_hand_reach(T, self.T_world_psmbase[:3, 3])
            else:
                check_needle_offset(T, self.T_world_needle_start)
        except (PermissionRefused, DashboardError) as exc:
            self._refuse(kind, owner, sender, str(exc))
            return Outcome(False, str(exc))
        assert sender is not None  # _check: sender == owner
        with self._lock:
            entry = self.clients.get(owner)
            if entry is not None:
                if phase == "end":
                    entry.dragging.discard(kind)
                else:
                    entry.dragging.add(kind)
                entry.shown[kind] = T
        if kind == "hand":
            self._hand_to(T, sender, role)
            self._flush_hand(force=phase == "end")
        else:
            self._needle_to(T, sender, role)
            self._flush_needle(force=phase == "end")
        return None

    def jog(self, owner: int, sender: int | None, axis: int, sign: float) -> Outcome | None:
        """A jog key: the hand 1 mm along the tool's own axis, through the same checks as a drag."""
        try:
            role = self._check("hand", owner, sender)
            with self._lock:
                entry = self.clients.get(owner)
                shown = entry.shown.get("hand") if entry is not None else None
                base = self.T_world_hand if self.T_world_hand is not None else shown
            if base is None:
                raise DashboardError("no tool pose yet to jog from")
            T = jogged(base, axis, sign)
            check_hand_reach(T, self.T_world_psmbase[:3, 3])
        except (PermissionRefused, DashboardError) as exc:
            self._refuse("hand", owner, sender, str(exc))
            return Outcome(False, str(exc))
        assert sender is not None
        with self._lock:
            if entry is not None:
                entry.shown["hand"] = T
                self._show(entry, "hand", T)
        self._hand_to(T, sender, role)
        self._flush_hand(force=True)
        return None

    def let_go(self, role: Role, client_id: int | None) -> Outcome:
        """The hand lets go of the master (the panel's button)."""
        outcome = self.handlers.release_hand(role)
        if outcome.ok:
            self.release()
        return outcome

    def release(self) -> None:
        """Forget the coupling and any pending target (the sim's hand was released or rebuilt)."""
        with self._lock:
            self.coupling, self.T_world_hand, self._grab, self._hand_target = None, None, None, None
            self._close_mtm()

    # ------------------------------------------------------------------ hand
    def _hand_to(self, T: Array, sender: int, role: Role) -> None:
        with self._lock:
            self._hand_target = _Target(T, sender, role)
            if self.coupling is None and self._grab is None:
                self._grab = _Grab(sender, self._clock())
                if self._mtm is None:
                    self._mtm = self._subscribe_mtm()

    def _flush_hand(self, *, force: bool) -> None:
        with self._lock:
            target, coupling = self._hand_target, self.coupling
            now = self._clock()
            if target is None or coupling is None or not (force or self._hand_rate.ready(now)):
                return
            self._hand_target = None
            self._hand_rate.mark(now)
            outcome = self.handlers.drive_hand(target.role, coupling.mtm_from_gizmo(target.T_world))
            if outcome.ok:
                self.T_world_hand = target.T_world
        if not outcome.ok:
            self._put_back(target.client_id, "hand")
            self._notify(target.client_id, outcome)

    def _complete_grab(self, now_s: float) -> None:
        """Latch eq. (18) once the MTM's pose has arrived (tick thread)."""
        with self._lock:
            grab = self._grab
            if grab is None:
                return
            received = self._mtm.get() if self._mtm is not None else None
            if received is not None and received.arrival_s >= grab.requested_s and self.T_world_tip is not None:
                self.coupling = HandCoupling.latch(
                    received.message.to_transform(), self.T_world_tip, self.T_world_psmbase, self.scale,
                    self.registration,
                )  # fmt: skip
                self.registration = self.coupling.mapping.R_mtmbase_psmbase
                self._grab = None
                self._close_mtm()
                outcome = Outcome(True, "holding the master: drag the gizmo or use the jog keys; 'Let go' releases it")
            elif now_s - grab.requested_s > GRAB_TIMEOUT_S:
                self._grab, self._hand_target = None, None
                self._close_mtm()
                missing = "tool pose (PSM1/measured_js)" if self.T_world_tip is None else "MTM pose (MTMR/measured_cp)"
                outcome = self.handlers.refuse(
                    f"no {missing} within {GRAB_TIMEOUT_S:g} s: is the simulated dVRK running?"
                )
            else:
                return
        self._notify(grab.client_id, outcome)
        if outcome.ok:
            self._flush_hand(force=True)
        else:
            self._put_back(grab.client_id, "hand")

    def _close_mtm(self) -> None:
        if self._mtm is not None:
            self._mtm.close()
            self._mtm = None

    # ------------------------------------------------------------------ needle
    def _needle_to(self, T: Array, sender: int, role: Role) -> None:
        with self._lock:
            if self._needle_sent is None or self._clock() - self._needle_sent_s > NEEDLE_REBASE_S:
                self._needle_sent = self.T_world_needle.copy()  # the measured pose, unless nudges are in flight
            self._needle_target = _Target(T, sender, role)

    def _flush_needle(self, *, force: bool) -> None:
        with self._lock:
            target, base = self._needle_target, self._needle_sent
            now = self._clock()
            if target is None or base is None or not (force or self._needle_rate.ready(now)):
                return
            translation, rotation, reached = needle_step(base, target.T_world)
            self._needle_rate.mark(now)
            if not _moved(reached, base):
                self._needle_target = None
                return
            outcome = self.handlers.nudge_needle(target.role, translation, rotation)
            if outcome.ok:
                self._needle_sent, self._needle_sent_s = reached, now
                if not _moved(reached, target.T_world):
                    self._needle_target = None
            else:
                self._needle_target = None
        if not outcome.ok:
            self._put_back(target.client_id, "needle")
            self._notify(target.client_id, outcome)

    # ------------------------------------------------------------------ tick thread
    def tick(self, *, T_world_tip: Array | None, T_world_needle: Array) -> None:
        """Latch a pending grab, send what waited for the rate limit, move idle gizmos (tick thread)."""
        now = self._clock()
        with self._lock:
            self.T_world_tip = None if T_world_tip is None else np.array(T_world_tip, dtype=float)
            self.T_world_needle = np.array(T_world_needle, dtype=float)
        self._complete_grab(now)
        self._flush_hand(force=False)
        self._flush_needle(force=False)
        if now >= self._follow_due_s:
            self._follow_due_s = now + FOLLOW_PERIOD_S
            self._follow()

    def _follow(self) -> None:
        with self._lock:
            hand = self.T_world_hand  # held: where the hand is; taking hold: where it is going; else the tool
            if hand is None and self._hand_target is not None:
                hand = self._hand_target.T_world
            if hand is None:
                hand = self.T_world_tip
            targets: dict[Kind, Array | None] = {"hand": hand, "needle": self.T_world_needle}
            for entry in self.clients.values():
                for kind in entry.gizmos:
                    T = targets[kind]
                    if T is None or kind in entry.dragging or not _moved(T, entry.shown[kind]):
                        continue
                    entry.shown[kind] = T.copy()
                    self._show(entry, kind, T)

    def _put_back(self, client_id: int, kind: Kind) -> None:
        with self._lock:
            entry = self.clients.get(client_id)
            if entry is None or kind not in entry.gizmos:
                return
            if kind == "hand" and self.T_world_hand is not None:
                entry.shown[kind] = self.T_world_hand.copy()
            elif kind == "hand" and self.T_world_tip is not None:
                entry.shown[kind] = self.T_world_tip.copy()
            elif kind == "needle":
                entry.shown[kind] = (self._needle_sent if self._needle_sent is not None else self.T_world_needle).copy()
            entry.dragging.discard(kind)
            self._show(entry, kind, entry.shown[kind])

    @staticmethod
    def _show(entry: _Client, kind: Kind, T: Array) -> None:
        handle = entry.gizmos[kind]
        handle.position = tuple(float(v) for v in T[:3, 3])
        handle.wxyz = tuple(float(v) for v in wxyz_from_transform(T))
