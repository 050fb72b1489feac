"""One connection's controls (client-scoped viser GUI), with its role enforced on the server.

Each browser gets its own GUI handles, built when it connects. Every input's callback asks the
:class:`~app.dashboard.commands.CommandHandlers` for the sender's role: a change the role may not make
is refused and the input reverted on the server to the last accepted value (so a raw websocket client
that ignores ``disabled`` changes nothing either). Inputs are shown disabled to roles that may not use
them, as a courtesy only. Callbacks that the server's own assignments trigger (``client is None``) are
ignored.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

from app.control.errors import InvalidGain
from app.dashboard.commands import CommandHandlers, Outcome
from app.dashboard.errors import DashboardError
from app.dashboard.gains_form import FIELDS, derived, form_from_gains, validated_gains
from app.dashboard.roles import PERMISSIONS, Action, Role
from app.dashboard.settings_form import SETTINGS

__all__ = ["ClientPanel"]

_BUTTONS = frozenset({"accept", "reset", "apply_gains", "apply_settings", "let_go", "run_stitch"})
_SETTING = "setting:"  # prefix of the system settings' input names (app.dashboard.settings_form.SETTINGS)
_DRIVE_HELP = (
    "Drag the **gizmo at the tool**: it is your hand on the master, so with guidance on you feel, and see, the "
    "pull towards the best grasp: the tool settles between your gizmo and the best grasp. Keys (also in the "
    "command palette, Ctrl/Cmd+K): **J/L** x, **I/K** y, **U/O** z of the tool, 1 mm each. The smaller gizmo at "
    "the needle moves the needle; the best grasp and the cost map follow."
)
_DRIVE_DETAILS = (
    "The master-to-tool mapping of the paper's eq. 18 takes the hand's motion to the robot, scaled; the best "
    "grasp is z* = [n, alpha], and the pull is the Cartesian impedance of eqs. 20-21 towards it."
)
# The gains in plain words, each with the paper's symbol in its tooltip (eqs. 20-22).
_PLAIN = {"mass": "Hand inertia", "stiffness": "Pull strength", "damping": "Damping"}
_GROUP = {"trans": "moving", "rot": "turning"}
_SYMBOL = {"mass": "M", "stiffness": "K_p", "damping": "K_d"}


class ClientPanel:
    """The GUI of one client. ``inputs`` maps control names to handles (tests drive them by uuid)."""

    def __init__(
        self,
        client: Any,
        role: Role,
        handlers: CommandHandlers,
        *,
        scenarios: Sequence[str],
        scenario: str,
        role_for_client: Callable[[int | None], Role],
        let_go: Callable[[Role, int | None], Outcome] | None = None,
        user: str | None = None,
    ) -> None:
        self.client = client
        self.role = role
        self.user = user  # the front door's user of this connection (app.dashboard.roles.user_of), or None
        self.handlers = handlers
        self._role_for = role_for_client
        self._let_go = let_go
        self._lock = threading.Lock()
        self.inputs: dict[str, Any] = {}
        self.committed: dict[str, object] = {}
        self.refused = 0
        gui = client.gui
        allowed = PERMISSIONS[role]
        gui.add_markdown(f"**Role:** {role.value}" + ("  (view only)" if allowed <= {"view"} else ""))
        self.status = gui.add_markdown("")
        with gui.add_folder("Guidance"):
            self._add("guidance", gui.add_checkbox("Guidance on", False, disabled="guidance_enable" not in allowed))
            self._add("accept", gui.add_button("Accept grasp", disabled="accept_grasp" not in allowed))
            self._add("reset", gui.add_button("Reset", disabled="reset" not in allowed))
            self._add(
                "run_stitch",
                gui.add_button(
                    "Run stitch",
                    disabled="run_stitch" not in allowed,
                    hint="Play the stitch from the best grasp (z*): flags joint-limit contact and near-singular speeds",
                ),
            )
        if "drive" in allowed:
            with gui.add_folder("Drive (your hand on the master)"):
                gui.add_markdown(_DRIVE_HELP)
                with gui.add_folder("Details", expand_by_default=False):
                    gui.add_markdown(_DRIVE_DETAILS)
                self._add("let_go", gui.add_button("Let go of the master"))
        with gui.add_folder("Pull strength (gains)"):
            form = form_from_gains(handlers.gains)
            for name, (quantity, group, unit) in FIELDS.items():
                label = f"{_PLAIN[quantity]}, {_GROUP[group]} [{unit}]"
                hint = f"{_SYMBOL[quantity]} {group}: the impedance law's {quantity} (eqs. 20-22)"
                disabled = "set_gains" not in allowed
                self._add(name, gui.add_number(label, form[name], step=0.001, disabled=disabled, hint=hint))
            self.derived = gui.add_markdown("")
            self._add("apply_gains", gui.add_button("Apply gains", disabled="set_gains" not in allowed))
        with gui.add_folder("System settings (supervisor)", expand_by_default=False):
            for name, spec in SETTINGS.items():
                value = handlers.settings.get(name, spec.lower)
                disabled = "configure" not in allowed
                self._add(_SETTING + name, gui.add_number(spec.label, value, step=spec.step, disabled=disabled))
            self._add("apply_settings", gui.add_button("Apply settings", disabled="configure" not in allowed))
        self._add(
            "scenario",
            gui.add_dropdown(
                "Scenario", tuple(scenarios), initial_value=scenario, disabled="set_scenario" not in allowed
            ),
        )
        self._show_preview()

    # ------------------------------------------------------------------ wiring
    def _add(self, name: str, handle: Any) -> None:
        self.inputs[name] = handle
        self.committed[name] = handle.value
        register = handle.on_click if name in _BUTTONS else handle.on_update

        # A coroutine runs inline on viser's event loop, in the order the browser's messages came; plain
        # callbacks would race in its thread pool (an Apply could overtake the value change before it).
        async def on_event(event: Any, name: str = name) -> None:
            self._on_update(name, event)

        register(on_event)

    def _action_of(self, name: str) -> Action:
        if name in FIELDS or name == "apply_gains":
            return "set_gains"
        if name.startswith(_SETTING) or name == "apply_settings":
            return "configure"
        return {
            "guidance": "guidance_enable",
            "accept": "accept_grasp",
            "reset": "reset",
            "scenario": "set_scenario",
            "let_go": "drive",
            "run_stitch": "run_stitch",
        }[name]  # type: ignore[return-value]

    def _sender_role(self, event: Any) -> Role:
        # The sender, not the owner, decides: a message from another connection gets that one's role.
        client_id = getattr(event, "client_id", None)
        return self.role if client_id == self.client.client_id else self._role_for(client_id)

    def _sender_user(self, event: Any) -> str | None:
        # This connection's user from the front door; a message from another connection names nobody.
        return self.user if getattr(event, "client_id", None) == self.client.client_id else None

    def _revert(self, name: str) -> None:
        with self._lock:
            value = self.committed[name]
        handle = self.inputs[name]
        if not _same(handle.value, value):
            handle.value = value

    def _on_update(self, name: str, event: Any) -> None:
        if getattr(event, "client", None) is None:
            return  # our own assignment (a revert or a sync)
        role = self._sender_role(event)
        if self._action_of(name) not in PERMISSIONS[role]:
            self.refused += 1
            self._revert(name)
            self._show(Outcome(False, f"refused: a {role.value} may not change '{name}'"))
            return
        handle = self.inputs[name]
        if name in FIELDS:
            self._show_preview()
            return
        if name.startswith(_SETTING):
            return  # sent with "Apply settings"
        if name == "apply_settings":
            self._apply_settings(role)
            return
        outcome = {
            "guidance": lambda: self.handlers.guidance_enable(role, handle.value),
            "accept": lambda: self.handlers.accept_grasp(role, self._sender_user(event)),
            "reset": lambda: self.handlers.reset(role),
            "apply_gains": lambda: self._apply_gains(role),
            "scenario": lambda: self.handlers.set_scenario(role, handle.value),
            "let_go": lambda: self._release(role, getattr(event, "client_id", None)),
            "run_stitch": lambda: self.handlers.run_stitch(role),
        }[name]()
        if outcome.ok:
            with self._lock:
                self.committed[name] = handle.value
        else:
            self._revert(name)
        self._show(outcome)

    # ------------------------------------------------------------------ gains
    def form_values(self) -> dict[str, object]:
        return {name: self.inputs[name].value for name in FIELDS}

    def _apply_gains(self, role: Role) -> Outcome:
        outcome = self.handlers.set_gains(role, self.form_values())
        if outcome.ok:
            with self._lock:
                self.committed.update(self.form_values())
        else:
            for name in FIELDS:
                self._revert(name)
        self._show_preview()
        return outcome

    def _apply_settings(self, role: Role) -> None:
        """Send the changed settings from a thread of its own (each service answers over the bus, up to
        seconds on a loaded machine: viser's event loop, shared by every viewer, must not wait on that)."""
        with self._lock:
            changed = {
                n: self.inputs[_SETTING + n].value
                for n in SETTINGS
                if not _same(self.inputs[_SETTING + n].value, self.committed[_SETTING + n])
            }
        if not changed:
            self._show(Outcome(True, "no setting changed"))
            return
        self._show(Outcome(True, f"applying {', '.join(sorted(changed))} ..."))

        def apply() -> None:
            outcome = self.handlers.configure(role, changed)
            for n in changed:
                if outcome.ok:
                    with self._lock:
                        self.committed[_SETTING + n] = self.inputs[_SETTING + n].value
                else:
                    self._revert(_SETTING + n)
            self._show(outcome)

        threading.Thread(target=apply, name="dashboard-settings", daemon=True).start()

    def _show_preview(self) -> None:
        try:
            gains = validated_gains(self.form_values(), limits=self.handlers.limits, dt_s=self.handlers.dt_s)
        except (DashboardError, InvalidGain) as exc:
            self.derived.content = f"**Would be refused:** {exc}"
            return
        d = derived(gains)
        self.derived.content = (
            f"The pull settles at {d.natural_frequency_rad_s['trans']:.1f} / {d.natural_frequency_rad_s['rot']:.1f} "
            f"rad/s (omega_n), damping ratio {d.damping_ratio['trans']:.2f} / {d.damping_ratio['rot']:.2f} (zeta), "
            "moving / turning"
        )

    def _release(self, role: Role, client_id: int | None) -> Outcome:
        if self._let_go is None:
            return Outcome(False, "this dashboard has no hand to let go")
        return self._let_go(role, client_id)

    def _show(self, outcome: Outcome) -> None:
        self.status.content = ("" if outcome.ok else "**Refused:** ") + outcome.message

    def show(self, outcome: Outcome) -> None:
        """Show an outcome decided elsewhere (a gizmo or jog refusal) to this client only."""
        self._show(outcome)

    def sync_guidance(self, enabled: bool) -> None:
        """Show the guidance service's own on/off state (called from the tick thread)."""
        with self._lock:
            self.committed["guidance"] = enabled
        if self.inputs["guidance"].value != enabled:
            self.inputs["guidance"].value = enabled


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b
