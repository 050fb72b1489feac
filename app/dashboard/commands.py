"""Operator commands from the dashboard: permission, validation, then one bus message each.

The server-side handlers behind every control. A browser's request reaches the bus only through
:class:`CommandHandlers`: first :func:`~app.dashboard.roles.check_permission` for the connection's
role, then the value checks, then ``publish``. Each call returns a :class:`Outcome` whose message the
page shows; nothing raises into viser's callback threads.
"""

from __future__ import annotations

import dataclasses
import re
import threading
import time
import uuid
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from app.bus.schemas import AcceptGrasp, Gains, GuidanceEnable, Payload, Reset, RunStitch, Scenario, SimHand
from app.control.errors import InvalidGain
from app.control.gains import ImpedanceGains
from app.control.safety import SafetyLimits
from app.dashboard.errors import DashboardError, PermissionRefused
from app.dashboard.gains_form import derived, validated_gains
from app.dashboard.hand import needle_nudge, sim_hand
from app.dashboard.roles import Role, check_permission
from app.dashboard.settings_form import settings_requests
from app.errors import NeedleGuideError

__all__ = ["CONFIGURE_ORDER", "CommandHandlers", "Configure", "Outcome", "Publish"]

Publish = Callable[[str, Payload], None]  # (command name, or "hand" for needleguide/sim/hand; payload)
# (service, values) -> its configuration after the change; raises RemoteError/BusTimeout (app.bus.session)
Configure = Callable[[str, Mapping[str, float | int]], Mapping[str, object]]
CONFIGURE_ORDER = ("guidance", "sim", "optimiser")  # the guidance first: it refuses most (caps vs gains)
_SCENARIO_NAME = re.compile(r"[A-Za-z0-9_\-]{1,64}")


@dataclass(frozen=True)
class Outcome:
    ok: bool
    message: str


@dataclass
class CommandHandlers:
    """Permission + validation in front of ``publish``; counts what it refused."""

    publish: Publish
    limits: SafetyLimits
    dt_s: float  # guidance loop period the gains are checked at
    scenarios: Collection[str]
    gains: ImpedanceGains = field(default_factory=ImpedanceGains)
    refused: int = 0
    last_refusal: str | None = None
    last_stitch_request: str | None = None  # request id of the newest run_stitch sent from here
    configure_service: Configure | None = None  # the config link (None: settings cannot be changed here)
    settings: dict[str, float] = field(default_factory=dict)  # newest known system settings (settings_form)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def refuse(self, reason: str) -> Outcome:
        """Count and return a refusal decided elsewhere (a malformed gizmo pose, a gizmo of another client)."""
        return self._refuse(reason)

    def _refuse(self, reason: str) -> Outcome:
        with self._lock:
            self.refused += 1
            self.last_refusal = reason
        return Outcome(False, reason)

    def _run(self, role: Role, action: str, body: Callable[[], Outcome]) -> Outcome:
        try:
            check_permission(role, action)  # type: ignore[arg-type]
            return body()
        except (PermissionRefused, DashboardError, InvalidGain) as exc:
            return self._refuse(str(exc))

    def set_gains(self, role: Role, form: Mapping[str, object]) -> Outcome:
        def body() -> Outcome:
            gains = validated_gains(form, limits=self.limits, dt_s=self.dt_s)
            self.publish(
                "gains",
                Gains(
                    stamp=time.time(),
                    mass=tuple(float(v) for v in gains.mass),  # type: ignore[arg-type]
                    stiffness=tuple(float(v) for v in gains.stiffness),  # type: ignore[arg-type]
                    damping=tuple(float(v) for v in gains.damping),  # type: ignore[arg-type]
                ),
            )
            with self._lock:
                self.gains = gains
            d = derived(gains)
            return Outcome(
                True,
                "gains sent: the pull settles at {:.1f} / {:.1f} rad/s (omega_n), damping ratio {:.2f} / {:.2f} "
                "(zeta), moving / turning".format(
                    d.natural_frequency_rad_s["trans"],
                    d.natural_frequency_rad_s["rot"],
                    d.damping_ratio["trans"],
                    d.damping_ratio["rot"],
                ),
            )

        return self._run(role, "set_gains", body)

    def guidance_enable(self, role: Role, enabled: object) -> Outcome:
        def body() -> Outcome:
            if not isinstance(enabled, bool):
                raise DashboardError(f"guidance on/off must be true or false, got {type(enabled).__name__}")
            self.publish("guidance_enable", GuidanceEnable(stamp=time.time(), enabled=enabled))
            return Outcome(True, f"guidance {'on' if enabled else 'off'} requested")

        return self._run(role, "guidance_enable", body)

    def accept_grasp(self, role: Role, user: str | None = None) -> Outcome:
        """Ask the grasp service to take the grasp; ``user`` (who clicked) names the attempt's trainee."""

        def body() -> Outcome:
            self.publish("accept_grasp", AcceptGrasp(stamp=time.time(), user=user))
            return Outcome(True, "accept requested: the grasp service judges the tool against the needle")

        return self._run(role, "accept_grasp", body)

    def run_stitch(self, role: Role) -> Outcome:
        """Preview the stitch from z* (``needleguide/command/run_stitch``); the scene plays the answer."""

        def body() -> Outcome:
            request_id = uuid.uuid4().hex
            self.publish("run_stitch", RunStitch(stamp=time.time(), request_id=request_id))
            with self._lock:
                self.last_stitch_request = request_id
            return Outcome(True, "stitch requested: the grasp service plays it from the best grasp, the scene shows it")

        return self._run(role, "run_stitch", body)

    def configure(self, role: Role, changed: Mapping[str, object]) -> Outcome:
        """Set the changed system settings (:mod:`app.dashboard.settings_form`) on the services that own
        them, the guidance first; blocks on each service's answer, so call it off viser's event loop. A
        service's refusal is the outcome's message, with what was applied before it."""

        def body() -> Outcome:
            requests = settings_requests(changed)
            if not requests:
                return Outcome(True, "no setting changed")
            if self.configure_service is None:
                raise DashboardError("this dashboard has no configuration link to the services")
            done: list[str] = []
            for service in CONFIGURE_ORDER:
                values = requests.get(service)  # type: ignore[call-overload]
                if not values:
                    continue
                try:
                    self.configure_service(service, values)
                except NeedleGuideError as exc:  # refused (RemoteError) or no answer (BusTimeout)
                    applied = f" (already applied: {'; '.join(done)})" if done else ""
                    raise DashboardError(f"{service} refused {dict(values)}: {exc}{applied}") from exc
                done.append(f"{service} " + ", ".join(f"{k} = {v:g}" for k, v in values.items()))
            caps = {
                k: float(v) for k, v in requests.get("guidance", {}).items() if k in ("force_cap_N", "torque_cap_Nm")
            }
            with self._lock:
                self.settings.update({name: float(value) for name, value in changed.items()})  # type: ignore[arg-type]
                if caps:  # the gains form is checked against the caps in force
                    self.limits = dataclasses.replace(self.limits, **caps)
            return Outcome(True, "set " + "; ".join(done))

        return self._run(role, "configure", body)

    def reset(self, role: Role) -> Outcome:
        def body() -> Outcome:
            self.publish("reset", Reset(stamp=time.time()))
            return Outcome(True, "reset requested")

        return self._run(role, "reset", body)

    def set_scenario(self, role: Role, name: object) -> Outcome:
        def body() -> Outcome:
            if not isinstance(name, str) or not _SCENARIO_NAME.fullmatch(name) or name not in self.scenarios:
                raise DashboardError(f"scenario must be one of {', '.join(sorted(self.scenarios))}, got {name!r}")
            self.publish("scenario", Scenario(stamp=time.time(), name=name))
            return Outcome(True, f"scenario {name} requested")

        return self._run(role, "set_scenario", body)

    # ------------------------------------------------------------------ what the trainee touches
    def drive_hand(self, role: Role, T_mtmbase_mtmtip: ArrayLike) -> Outcome:
        """Send the simulated hand to an MTM tip pose (MTM base frame): ``needleguide/sim/hand``."""

        def body() -> Outcome:
            T = np.asarray(T_mtmbase_mtmtip, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise DashboardError("the MTM target must be a finite 4x4 transform")
            self.publish("hand", sim_hand(T))
            return Outcome(True, "hand on the master")

        return self._run(role, "drive", body)

    def release_hand(self, role: Role) -> Outcome:
        """The simulated hand lets go of the master (``SimHand`` with no target)."""

        def body() -> Outcome:
            self.publish("hand", SimHand(stamp=time.time()))
            return Outcome(True, "let go of the master")

        return self._run(role, "drive", body)

    def nudge_needle(self, role: Role, translation_m: ArrayLike, rotation_rad: ArrayLike) -> Outcome:
        """Move the simulated needle (world axes): ``needleguide/command/needle_nudge``; the optimiser follows."""

        def body() -> Outcome:
            self.publish("needle_nudge", needle_nudge(translation_m, rotation_rad))
            return Outcome(True, "needle moved: the optimiser re-optimises")

        return self._run(role, "move_needle", body)
