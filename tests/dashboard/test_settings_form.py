"""System settings from the panel: checked on the server, sent to the services that own them (guidance
first), a refusal reported with what was already applied; only a supervisor may."""

from __future__ import annotations

import math
from collections.abc import Mapping

import pytest

from app.bus.errors import RemoteError
from app.dashboard.commands import CommandHandlers
from app.dashboard.errors import DashboardError
from app.dashboard.roles import Role
from app.dashboard.settings_form import settings_requests
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY


def test_each_setting_goes_to_the_services_that_own_it() -> None:
    assert settings_requests({"motion_scale": 0.4, "force_cap_N": 2, "samples": 31.0}) == {
        "sim": {"teleoperation_scale": 0.4},
        "guidance": {"teleoperation_scale": 0.4, "force_cap_N": 2.0},
        "optimiser": {"samples": 31},
    }
    assert settings_requests({}) == {}


@pytest.mark.parametrize(
    ("changed", "reason"),
    [
        ({"force_cap_N": math.nan}, "finite number"),
        ({"force_cap_N": 0.0}, "must be in (0, 10]"),
        ({"force_cap_N": 11.0}, "must be in (0, 10]"),
        ({"motion_scale": True}, "finite number"),
        ({"samples": 30.5}, "whole number"),
        ({"samples": 4}, "must be in [5, 1001]"),
        ({"manipulability_weight": -0.1}, "must be in [0, 1000]"),
        ({"wormhole": 1.0}, "unknown settings"),
    ],
)
def test_bad_values_are_refused_before_anything_is_sent(changed: Mapping[str, object], reason: str) -> None:
    with pytest.raises(DashboardError, match=reason.replace("(", r"\(").replace("[", r"\[")):
        settings_requests(changed)


def _handlers(refuse: str | None = None) -> tuple[CommandHandlers, list[tuple[str, dict[str, float | int]]]]:
    sent: list[tuple[str, dict[str, float | int]]] = []

    def configure(service: str, values: Mapping[str, float | int]) -> Mapping[str, object]:
        if service == refuse:
            raise RemoteError(f"needleguide/config/{service}/set", "the gains in force do not fit those caps")
        sent.append((service, dict(values)))
        return dict(values)

    handlers = CommandHandlers(
        publish=lambda name, payload: None,
        limits=EPISODE_SAFETY,
        dt_s=1e-3,
        scenarios=("sh26-port",),
        gains=EPISODE_GAINS,
        configure_service=configure,
    )
    return handlers, sent


def test_a_supervisor_sets_them_guidance_first_and_the_caps_apply_to_the_gains_form() -> None:
    handlers, sent = _handlers()
    outcome = handlers.configure(Role.SUPERVISOR, {"samples": 31, "motion_scale": 0.3, "force_cap_N": 2.0})
    assert outcome.ok, outcome.message
    assert [s for s, _ in sent] == ["guidance", "sim", "optimiser"]
    assert handlers.limits.force_cap_N == 2.0 and handlers.settings["motion_scale"] == 0.3


def test_a_refusal_says_why_and_what_was_applied_and_others_may_not() -> None:
    handlers, sent = _handlers(refuse="sim")
    outcome = handlers.configure(Role.SUPERVISOR, {"motion_scale": 0.3})
    assert not outcome.ok and "sim refused" in outcome.message and "already applied: guidance" in outcome.message
    for role in (Role.TRAINEE, Role.OBSERVER):
        before = len(sent)
        assert not handlers.configure(role, {"force_cap_N": 1.0}).ok and len(sent) == before
    assert handlers.refused == 3
