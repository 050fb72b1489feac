"""Server-side rules of the controls: roles from the request, permissions, gains validation."""

from __future__ import annotations

import math

import pytest

from app.bus.schemas import Gains, Payload
from app.dashboard.commands import CommandHandlers
from app.dashboard.gains_form import FIELDS, derived, form_from_gains, gains_from_form
from app.dashboard.roles import PERMISSIONS, USER_HEADER, Role, role_from_request, user_from_headers
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

ROLE_CASES = [  # (headers, path, the role behind the front door, the role of an --insecure-dev dashboard)
    ({}, "/", Role.OBSERVER, Role.OBSERVER),
    ({"X-NeedleGuide-Role": "trainee"}, "/", Role.TRAINEE, Role.TRAINEE),
    ({"X-NeedleGuide-Role": "Supervisor "}, "/", Role.SUPERVISOR, Role.SUPERVISOR),
    ({"X-NeedleGuide-Role": "admin"}, "/?role=supervisor", Role.OBSERVER, Role.OBSERVER),  # no fall-through
    ({}, "/?role=trainee", Role.OBSERVER, Role.TRAINEE),  # the query names a role in insecure dev mode only
    ({}, "/?role=supervisor", Role.OBSERVER, Role.SUPERVISOR),
    ({}, "/?role=root", Role.OBSERVER, Role.OBSERVER),
    ({}, "/?role=", Role.OBSERVER, Role.OBSERVER),
]


@pytest.mark.parametrize(("headers", "path", "expected", "insecure_dev"), ROLE_CASES)
def test_role_from_request(headers: dict[str, str], path: str, expected: Role, insecure_dev: Role) -> None:
    assert role_from_request(headers, path) is expected
    assert role_from_request(headers, path, query_allowed=True) is insecure_dev


@pytest.mark.parametrize(
    ("headers", "expected"),
    [
        ({}, None),
        ({USER_HEADER: "alice.b-1"}, "alice.b-1"),
        ({USER_HEADER: "a b"}, None),
        ({USER_HEADER: "x" * 65}, None),
    ],
)
def test_user_from_request(headers: dict[str, str], expected: str | None) -> None:
    assert user_from_headers(headers) == expected


def test_an_accept_carries_who_clicked() -> None:
    handlers, sent = _handlers()
    assert handlers.accept_grasp(Role.TRAINEE, "alice").ok and handlers.accept_grasp(Role.SUPERVISOR).ok
    assert [(name, getattr(p, "user", "-")) for name, p in sent] == [("accept_grasp", "alice"), ("accept_grasp", None)]


def _handlers() -> tuple[CommandHandlers, list[tuple[str, Payload]]]:
    sent: list[tuple[str, Payload]] = []
    handlers = CommandHandlers(
        publish=lambda name, payload: sent.append((name, payload)),
        limits=EPISODE_SAFETY,
        dt_s=1e-3,
        scenarios=("sh26-port", "paper-exp1"),
        gains=EPISODE_GAINS,
    )
    return handlers, sent


def test_observer_changes_nothing() -> None:
    handlers, sent = _handlers()
    form = form_from_gains(EPISODE_GAINS)
    outcomes = [
        handlers.set_gains(Role.OBSERVER, form),
        handlers.guidance_enable(Role.OBSERVER, True),
        handlers.accept_grasp(Role.OBSERVER),
        handlers.reset(Role.OBSERVER),
        handlers.set_scenario(Role.OBSERVER, "paper-exp1"),
    ]
    assert not any(o.ok for o in outcomes) and sent == [] and handlers.refused == 5
    assert outcomes[0].message == "an observer may not set gains; allowed for: supervisor"
    assert PERMISSIONS[Role.OBSERVER] == frozenset({"view"})


def test_trainee_drives_but_does_not_set_gains() -> None:
    handlers, sent = _handlers()
    assert handlers.accept_grasp(Role.TRAINEE).ok and handlers.guidance_enable(Role.TRAINEE, False).ok
    assert not handlers.set_gains(Role.TRAINEE, form_from_gains(EPISODE_GAINS)).ok
    assert [name for name, _ in sent] == ["accept_grasp", "guidance_enable"]


def test_supervisor_stable_gains_are_sent() -> None:
    handlers, sent = _handlers()
    form = form_from_gains(EPISODE_GAINS) | {"Kd_trans": 10.0}
    outcome = handlers.set_gains(Role.SUPERVISOR, form)
    assert outcome.ok, outcome.message
    ((name, payload),) = sent
    assert name == "gains" and isinstance(payload, Gains) and payload.damping[:3] == (10.0, 10.0, 10.0)
    assert "omega_n" in outcome.message


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"Kd_trans": 900.0, "M_trans": 0.1}, "unstable"),  # K_d dt / m = 9: the sampled loop diverges
        ({"Kp_trans": 500.0}, "above the cap"),  # 500 N/m x 3 cm = 15 N > 3 N
        ({"Kp_trans": math.nan}, "finite"),
        ({"M_rot": math.inf}, "finite"),
        ({"Kd_rot": -1.0}, "greater than 0"),
        ({"M_trans": "1.5"}, "must be a number"),
        ({"M_trans": True}, "must be a number"),
    ],
)
def test_bad_gains_are_refused_with_a_reason(change: dict[str, object], reason: str) -> None:
    handlers, sent = _handlers()
    outcome = handlers.set_gains(Role.SUPERVISOR, form_from_gains(EPISODE_GAINS) | change)
    assert not outcome.ok and reason in outcome.message and sent == []


def test_form_round_trip_and_derived_values() -> None:
    form = form_from_gains(EPISODE_GAINS)
    assert set(form) == set(FIELDS)
    gains = gains_from_form(form)
    d = derived(gains)
    assert d.natural_frequency_rad_s["trans"] == pytest.approx(math.sqrt(form["Kp_trans"] / form["M_trans"]))
    assert d.damping_ratio["rot"] == pytest.approx(form["Kd_rot"] / (2 * math.sqrt(form["Kp_rot"] * form["M_rot"])))


def test_unknown_scenario_is_refused() -> None:
    handlers, sent = _handlers()
    assert not handlers.set_scenario(Role.SUPERVISOR, "../etc").ok
    assert not handlers.set_scenario(Role.SUPERVISOR, 3).ok
    assert handlers.set_scenario(Role.SUPERVISOR, "paper-exp1").ok and len(sent) == 1
