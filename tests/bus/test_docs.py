"""docs/bus.md documents every key the code can build."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.bus.keys import COMMAND_NAMES, SERVICE_NAMES, AppKeys, RobotKeys

DOC = (Path(__file__).resolve().parents[2] / "docs" / "bus.md").read_text()


@pytest.mark.parametrize("key", sorted({*RobotKeys().all().values(), *AppKeys().all().values()}))
def test_every_key_is_documented(key: str) -> None:
    assert f"`{key}`" in DOC


def test_patterns_services_and_commands_are_documented() -> None:
    for pattern in (
        "needleguide/config/<service>/get",
        "needleguide/config/<service>/set",
        "needleguide/alive/<service>",
    ):
        assert f"`{pattern}`" in DOC
    for name in (*SERVICE_NAMES, *COMMAND_NAMES):
        assert f"`{name}`" in DOC or f"/{name}`" in DOC
