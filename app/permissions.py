"""Who may do what: the one permission table of the front door's REST API and of the 3D dashboard.

Three roles (:class:`Role`), one set of actions (:data:`Action`) and one mapping (:data:`PERMISSIONS`). The
REST routers (``app.api.deps.command``/``reader``) and the dashboard's handlers
(``app.dashboard.commands.CommandHandlers``) both ask :func:`check_permission`, so the two interfaces cannot
disagree; ``docs/dashboard.md`` carries :func:`permission_table_markdown`, checked by a test.

The trainee drives and grasps; the supervisor also runs the programme: the gains, the scenario and the system
settings. The trainee may not change the gains: in the paper (Selvaggio et al., IROS 2019) the impedance gains
K_p, K_d "are to be opportunely designed" (section V) and are fixed with the other parameters of the
experiments (section VI-A, Table I); the operator feels the cues and does not tune the controller. In a
training programme that designer is the supervisor, not the trainee whose grasps are being measured.
Moving the simulated needle is a trainee's action too: it stands in for the needle moving in the tissue,
watching z* and the cost map follow it is part of the training, and the records compare each grasp with the
optimum for the needle where it was, so it cannot flatter an attempt. The observer sees everything and changes nothing.

Pure data and functions: no I/O, no web framework, so every layer may import it.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from typing import Literal, get_args

from app.errors import NeedleGuideError

__all__ = [
    "ACTIONS",
    "ACTION_TEXT",
    "PERMISSIONS",
    "Action",
    "PermissionRefused",
    "Role",
    "check_permission",
    "may",
    "parse_role",
    "permission_table_markdown",
    "roles_allowed",
]


class Role(StrEnum):
    TRAINEE = "trainee"
    SUPERVISOR = "supervisor"
    OBSERVER = "observer"


Action = Literal[
    "view",
    "drive",
    "move_needle",
    "guidance_enable",
    "accept_grasp",
    "run_stitch",
    "reset",
    "record_attempt",
    "set_gains",
    "set_scenario",
    "configure",
]
ACTIONS: tuple[Action, ...] = get_args(Action)

# What each action is, in both interfaces (the docs' table is made from this).
ACTION_TEXT: Mapping[Action, str] = {
    "view": "see the live scene, the state, the cost map and the training records (every `GET`)",
    "drive": 'the hand gizmo, the jog keys, "Let go of the master"',
    "move_needle": "the needle gizmo",
    "guidance_enable": "guidance on/off",
    "accept_grasp": '"Accept grasp", `POST /api/v1/grasp/accept`',
    "run_stitch": '"Run stitch", `POST /api/v1/stitch/run`',
    "reset": '"Reset"',
    "record_attempt": "start and end one's attempts, `POST /api/v1/sessions/attempts[/{id}/end]`",
    "set_gains": "the gains form, `PUT /api/v1/gains`",
    "set_scenario": "the scenario, `PUT /api/v1/scenarios/current`",
    "configure": '"System settings": force and torque caps, motion scale, the optimiser\'s H',
}

_TRAINEE: frozenset[Action] = frozenset(
    {"view", "drive", "move_needle", "guidance_enable", "accept_grasp", "run_stitch", "reset", "record_attempt"}
)
PERMISSIONS: Mapping[Role, frozenset[Action]] = {
    Role.TRAINEE: _TRAINEE,
    Role.SUPERVISOR: frozenset(ACTIONS),  # every action there is
    Role.OBSERVER: frozenset({"view"}),
}


class PermissionRefused(NeedleGuideError):
    """A role does not allow the action asked for (the REST API answers it with 403)."""


def parse_role(value: object) -> Role | None:
    """The role named by ``value`` (case and surrounding spaces ignored), or None if it names none."""
    if not isinstance(value, str):
        return None
    try:
        return Role(value.strip().lower())
    except ValueError:
        return None


def may(role: Role, action: Action) -> bool:
    return action in PERMISSIONS[role]


def roles_allowed(action: Action) -> tuple[Role, ...]:
    """The roles that may do ``action``, in :class:`Role` order."""
    return tuple(role for role in Role if action in PERMISSIONS[role])


def check_permission(role: Role, action: Action) -> None:
    """Raise :class:`PermissionRefused` unless ``role`` may do ``action``; the message names who may."""
    if action not in ACTION_TEXT:
        raise PermissionRefused(f"unknown action {action!r}; one of {', '.join(ACTIONS)}")
    if not may(role, action):
        allowed = ", ".join(r.value for r in roles_allowed(action))
        article = "an" if role.value[0] in "aeiou" else "a"
        raise PermissionRefused(f"{article} {role.value} may not {action.replace('_', ' ')}; allowed for: {allowed}")


def permission_table_markdown() -> str:
    """:data:`PERMISSIONS` as the Markdown table of ``docs/dashboard.md``."""
    head = "| action | what | " + " | ".join(role.value for role in Role) + " |"
    rule = "|---|---|" + "---|" * len(Role)
    rows = [
        f"| `{action}` | {ACTION_TEXT[action]} | " + " | ".join("yes" if may(r, action) else "no" for r in Role) + " |"
        for action in ACTIONS
    ]
    return "\n".join([head, rule, *rows])
