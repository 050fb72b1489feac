"""The one permission table (app/permissions.py): its shape, its refusals, and the docs' copy of it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.permissions import (
    ACTION_TEXT,
    ACTIONS,
    PERMISSIONS,
    PermissionRefused,
    Role,
    check_permission,
    may,
    parse_role,
    permission_table_markdown,
    roles_allowed,
)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "dashboard.md"
TABLE = re.compile(r"<!-- permissions table:[^\n]*-->\n(?P<table>.*?)\n<!-- end of the permissions table -->", re.S)


def test_the_docs_table_is_the_permission_table() -> None:
    found = TABLE.search(DOCS.read_text(encoding="utf-8"))
    assert found is not None, "docs/dashboard.md lost its permissions table markers"
    assert found["table"] == permission_table_markdown(), (
        "docs/dashboard.md's table differs from app/permissions.py; paste permission_table_markdown() there"
    )


def test_every_action_is_described_and_every_role_has_a_row_of_it() -> None:
    assert set(ACTION_TEXT) == set(ACTIONS) and set(PERMISSIONS) == set(Role)
    assert all(actions <= set(ACTIONS) for actions in PERMISSIONS.values())
    rows = permission_table_markdown().splitlines()[2:]
    assert [row.split("|")[1].strip(" `") for row in rows] == list(ACTIONS)


def test_who_may_do_what() -> None:
    assert PERMISSIONS[Role.SUPERVISOR] == frozenset(ACTIONS)
    assert PERMISSIONS[Role.OBSERVER] == frozenset({"view"})
    assert not may(Role.TRAINEE, "set_gains")  # the supervisor tunes the controller, not the trainee
    assert not may(Role.TRAINEE, "configure") and not may(Role.TRAINEE, "set_scenario")
    assert may(Role.TRAINEE, "drive") and may(Role.TRAINEE, "accept_grasp") and may(Role.TRAINEE, "move_needle")
    assert roles_allowed("set_gains") == (Role.SUPERVISOR,)
    assert roles_allowed("view") == tuple(Role)


def test_a_refusal_names_who_may() -> None:
    with pytest.raises(PermissionRefused, match=r"^a trainee may not set gains; allowed for: supervisor$"):
        check_permission(Role.TRAINEE, "set_gains")
    with pytest.raises(PermissionRefused, match=r"^an observer may not drive; allowed for: trainee, supervisor$"):
        check_permission(Role.OBSERVER, "drive")
    with pytest.raises(PermissionRefused, match="unknown action"):
        check_permission(Role.SUPERVISOR, "launch_missiles")  # type: ignore[arg-type]
    check_permission(Role.SUPERVISOR, "configure")


@pytest.mark.parametrize(
    ("text", "role"),
    [("trainee", Role.TRAINEE), (" Supervisor ", Role.SUPERVISOR), ("root", None), ("", None), (None, None), (3, None)],
)
def test_parse_role(text: object, role: Role | None) -> None:
    assert parse_role(text) is role
