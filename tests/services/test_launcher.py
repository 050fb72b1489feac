"""The launcher: an embedded router, one process per service, restarts that show, clean stop."""

from __future__ import annotations

import io
import os
import signal
import sys
import time

import pytest

from app.bus.session import free_tcp_port, open_session, tcp_endpoint
from app.services.launcher import Launcher, service_command
from app.services.settings import Settings


def _sleeper(name: str, connect: str) -> list[str]:
    # A stand-in service: a real process that runs until signalled and prints where it would connect.
    return [sys.executable, "-c", f"import time,sys; print('{name} {connect}'); sys.stdout.flush(); time.sleep(120)"]


def _wait(predicate, timeout_s: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_service_command_is_the_cli_invocation() -> None:
    assert service_command("guidance", "tcp/127.0.0.1:7447")[1:] == [
        "-m", "app.cli", "service", "guidance", "--connect", "tcp/127.0.0.1:7447",
    ]  # fmt: skip


def test_embedded_router_accepts_clients_and_a_killed_service_is_restarted_alone() -> None:
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    out = io.StringIO()
    launcher = Launcher(Settings(), services=("sim", "optimiser"), listen=endpoint, out=out, command=_sleeper)
    with launcher:
        with open_session(connect=endpoint):  # the router is up and reachable
            pass
        sim, optimiser = launcher.services["sim"], launcher.services["optimiser"]
        optimiser_pid, sim_pid = optimiser.pid, sim.pid
        assert sim_pid is not None
        os.kill(sim_pid, signal.SIGKILL)
        assert _wait(lambda: launcher.supervise_once() or sim.pid not in (None, sim_pid))
        assert sim.restarts == 1
        assert sim.exit_codes == [-signal.SIGKILL]
        assert optimiser.pid == optimiser_pid  # the others keep running
        assert "service sim exited with code -9" in out.getvalue()
        assert "started sim" in out.getvalue() and "(restart #1)" in out.getvalue()
    assert all(s.process is None for s in launcher.services.values())
    assert "stopped" in out.getvalue()


def test_a_service_that_keeps_dying_backs_off() -> None:
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())

    def crasher(name: str, connect: str) -> list[str]:
        return [sys.executable, "-c", "raise SystemExit(7)"]

    launcher = Launcher(Settings(), services=("sim",), listen=endpoint, out=io.StringIO(), command=crasher)
    with launcher:
        sim = launcher.services["sim"]
        assert _wait(lambda: launcher.supervise_once() or len(sim.exit_codes) >= 3, timeout_s=20)
        assert set(sim.exit_codes) == {7}
        assert sim.backoff_s > 1.0  # 0.5 s, doubled per quick death


def test_services_get_the_settings_in_their_environment(tmp_path) -> None:  # type: ignore[no-untyped-def]
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    marker = tmp_path / "env.txt"

    def env_dump(name: str, connect: str) -> list[str]:
        code = f"import os; open({str(marker)!r}, 'w').write(os.environ['NEEDLEGUIDE_SCENARIO'])"
        return [sys.executable, "-c", code + "; import time; time.sleep(60)"]

    with Launcher(
        Settings(scenario="sh26-port"), services=("sim",), listen=endpoint, out=io.StringIO(), command=env_dump
    ):
        assert _wait(lambda: marker.exists() and marker.read_text() == "sh26-port")


def test_unknown_service_and_bad_endpoint_are_refused_by_the_cli(capsys) -> None:  # type: ignore[no-untyped-def]
    from app.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["service", "nope"])
    assert exc.value.code == 2
    assert main(["service", "sim", "--connect", "nowhere"]) == 2
    assert "not explicit" in capsys.readouterr().err


def test_up_without_headless_adds_the_dashboard_and_the_front_door() -> None:
    from app.services.launcher import UI_SERVICES, services_for

    assert services_for(Settings()) == ("sim", "optimiser", "guidance", "grasp")
    assert services_for(Settings(), headless=False) == ("sim", "optimiser", "guidance", "grasp", *UI_SERVICES)
    assert UI_SERVICES == ("dashboard", "api")
    assert "sim" not in services_for(Settings(profile="dvrk"), headless=False)  # a real dVRK: no simulator


def test_the_embedded_front_door_gets_one_fresh_token_per_role(monkeypatch: pytest.MonkeyPatch) -> None:
    from app.api.settings import ApiSettings, generate_tokens
    from app.services.launcher import plan_front_door

    plan = plan_front_door(ApiSettings(port=18470))
    assert plan.url == "http://127.0.0.1:18470/"
    assert set(plan.links) == {"trainee", "supervisor", "observer"}
    monkeypatch.setenv("NEEDLEGUIDE_API_TOKENS", plan.env["NEEDLEGUIDE_API_TOKENS"])
    child = ApiSettings()  # what the api process reads from the environment the launcher gives it
    for role, link in plan.links.items():
        token = link.removeprefix("http://127.0.0.1:18470/?token=")
        assert child.tokens[token].role == role
    assert plan_front_door(ApiSettings(port=18470)).links != plan.links  # fresh every time
    configured = plan_front_door(ApiSettings(tokens=generate_tokens()))
    assert configured.links == {} and configured.env == {}  # configured tokens are never printed


def test_the_children_read_the_launchers_settings_back_complex_fields_included(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What the launcher hands its services as NEEDLEGUIDE_* variables parses back to the same settings:
    the frames table and the teleoperation registration too, which pydantic-settings reads as JSON."""
    from app.services.launcher import _environment

    half = 0.5**0.5
    given = Settings(
        teleoperation_registration_xyzw=(0.0, 0.0, half, half),
        frames={"psm_measured_cp": "Cart"},
        teleoperation_scale=0.3,
    )
    for name, value in _environment(given).items():
        if name.startswith("NEEDLEGUIDE_"):
            monkeypatch.setenv(name, value)
    again = Settings()
    assert again.teleoperation_registration_xyzw == given.teleoperation_registration_xyzw
    assert again.frames == {"psm_measured_cp": "Cart"} and again.teleoperation_scale == 0.3


def _env_printer(name: str, connect: str) -> list[str]:
    # A stand-in service that prints the dashboard secret it was given (or "-"), then waits to be stopped.
    code = "import os,sys,time; print(sys.argv[1], os.environ.get('NEEDLEGUIDE_DASHBOARD_SECRET', '-')); "
    return [sys.executable, "-c", code + "sys.stdout.flush(); time.sleep(120)", name]


def _printed(capfd: pytest.CaptureFixture[str], out: list[str], services: tuple[str, ...]) -> dict[str, str]:
    """What the stand-in services printed so far (``out`` keeps what was read before): service -> secret."""
    out.append(capfd.readouterr().out)
    pairs = [line.split() for line in "".join(out).splitlines()]
    return {p[0]: p[1] for p in pairs if len(p) == 2 and p[0] in services}


def test_a_fresh_dashboard_secret_per_run_for_the_dashboard_and_the_front_door_only(
    capfd: pytest.CaptureFixture[str],
) -> None:
    from app.services.launcher import UI_SERVICES

    services = ("sim", "grasp", *UI_SERVICES)
    runs = []
    for _ in range(2):
        endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
        launcher = Launcher(Settings(), services=services, listen=endpoint, out=io.StringIO(), command=_env_printer)
        out: list[str] = []
        with launcher:
            assert _wait(lambda: len(_printed(capfd, out, services)) == len(services))  # noqa: B023
        runs.append((launcher.dashboard_secret, _printed(capfd, out, services)))
    for secret, printed in runs:
        assert secret is not None and len(secret) >= 43
        assert printed == {"sim": "-", "grasp": "-", "dashboard": secret, "api": secret}
    assert runs[0][0] != runs[1][0]  # a new run, a new secret
    headless = Launcher(Settings(), services=("sim",), listen="tcp/127.0.0.1:1", out=io.StringIO())
    assert headless.dashboard_secret is None  # no dashboard, no secret


def test_up_never_runs_the_dashboard_insecure() -> None:
    assert "--insecure-dev" not in service_command("dashboard", "tcp/127.0.0.1:7447")
