"""Deployment files: every service command is a valid invocation, the Zenoh configs parse, the
compose topology is the launcher's, and the router's access-control list holds on a live router."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from app.bus.cdr import JOINT_STATE
from app.bus.endpoints import tcp_endpoint
from app.bus.keys import RobotKeys
from app.bus.messages import JointStateMsg, Stamp
from app.bus.session import free_tcp_port
from app.cli import SERVICE_MODULES, build_parser
from app.services.launcher import services_for
from app.services.settings import Settings

DOCKER = Path(__file__).resolve().parents[1] / "docker"


def _compose(name: str) -> dict:
    return yaml.safe_load((DOCKER / name).read_text())


@pytest.mark.parametrize("file", ["compose.yaml", "compose.dvrk.yaml"])
def test_every_service_command_is_a_valid_invocation(file: str) -> None:
    parser = build_parser()
    for name, service in _compose(file)["services"].items():
        command = service.get("command")
        if not command or command[0] != "service":
            continue
        args = parser.parse_args(command)  # exits (fails the test) on an invalid invocation
        assert args.name == name and args.name in SERVICE_MODULES
        assert args.connect.startswith("tls/")


def test_compose_runs_the_launchers_topology() -> None:
    services = _compose("compose.yaml")["services"]
    commands = {n for n, s in services.items() if s.get("command", [""])[0] == "service"}
    assert commands == set(services_for(Settings(), headless=False))  # `needleguide up`'s six services
    assert "router" in services
    dvrk = _compose("compose.dvrk.yaml")["services"]
    assert dvrk["sim"]["profiles"] == ["simulator-only"]  # no simulator next to a real robot
    assert "bridge" in dvrk


def test_browsers_reach_only_the_front_door() -> None:
    from app.api.settings import ApiSettings

    services = _compose("compose.yaml")["services"]
    api, dashboard = services["api"], services["dashboard"]
    assert api["network_mode"] == "service:dashboard"  # the proxy reaches viser on 127.0.0.1 in one namespace
    api_port = ApiSettings(port=int(api["environment"]["NEEDLEGUIDE_API_PORT"])).port
    dashboard_port = int(dashboard["environment"]["NEEDLEGUIDE_DASHBOARD_PORT"])
    assert int(api["environment"]["NEEDLEGUIDE_DASHBOARD_PORT"]) == dashboard_port
    assert dashboard["ports"] == [f"127.0.0.1:{api_port}:{api_port}"]  # the front door, on the host's loopback
    published = [p for s in services.values() for p in s.get("ports", [])]
    assert not any(p.endswith(f":{dashboard_port}") for p in published)  # viser is never published
    assert "ports" not in api  # a service in another's namespace publishes through it


@pytest.mark.parametrize("file", ["compose.yaml", "compose.dvrk.yaml"])
def test_every_service_environment_is_valid_settings(file: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from app.api.settings import ApiSettings

    known = {f"NEEDLEGUIDE_{f.upper()}" for f in Settings.model_fields}
    known |= {f"NEEDLEGUIDE_API_{f.upper()}" for f in ApiSettings.model_fields}
    base = _compose("compose.yaml")["services"]
    for name, service in _compose(file)["services"].items():
        if name not in base or base[name].get("command", [""])[0] != "service":
            continue
        with monkeypatch.context() as env:
            for key, value in {**base[name].get("environment", {}), **service.get("environment", {})}.items():
                assert key in known, f"{file}: {name} sets {key}, which no setting reads"
                env.setenv(key, str(value))
            Settings()  # raises on a bad value
            if name == "api":
                ApiSettings()


@pytest.mark.parametrize("file", ["router.json5", "client.json5"])
def test_zenoh_configs_parse(file: str) -> None:
    zenoh.Config.from_json5((DOCKER / "zenoh" / file).read_text())


def _router_without_tls(port: int, credentials: Path) -> zenoh.Config:
    """The hardened router config on loopback TCP (no certificates in tests), same auth and ACL."""
    config = zenoh.Config.from_json5((DOCKER / "zenoh" / "router.json5").read_text())
    config.insert_json5("listen/endpoints", f'["{tcp_endpoint("127.0.0.1", port)}"]')
    config.insert_json5("transport/link/tls", "{}")
    config.insert_json5("transport/auth/usrpwd/dictionary_file", f'"{credentials}"')
    return config


def _client(port: int, user: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", f'["{tcp_endpoint("127.0.0.1", port)}"]')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("transport/auth/usrpwd", f'{{user: "{user}", password: "pw-{user}"}}')
    return zenoh.open(config)


def test_only_the_guidance_user_can_command_the_master(tmp_path: Path) -> None:
    credentials = tmp_path / "credentials.txt"
    credentials.write_text("".join(f"{u}:pw-{u}\n" for u in ("guidance", "optimiser", "sim")))
    port = free_tcp_port()
    keys = RobotKeys()
    received: dict[str, list[bytes]] = {keys.mtm_servo_jf: [], keys.mtm_measured_js: []}
    got = threading.Event()
    with zenoh.open(_router_without_tls(port, credentials)), _client(port, "sim") as sim:

        def on_sample(sample: zenoh.Sample) -> None:
            received[str(sample.key_expr)].append(sample.payload.to_bytes())
            got.set()

        subs = [sim.declare_subscriber(k, on_sample) for k in received]
        with _client(port, "optimiser") as rogue, _client(port, "guidance") as guidance:
            effort = JOINT_STATE.encode(JointStateMsg(stamp=Stamp.now(), name=("j",), effort=np.array([0.5])))
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and len(received[keys.mtm_servo_jf]) < 3:
                rogue.put(keys.mtm_servo_jf, b"rogue" + effort)
                rogue.put(keys.mtm_measured_js, effort)  # other keys stay open to this user
                guidance.put(keys.mtm_servo_jf, effort)
                got.wait(0.05)
        for sub in subs:
            sub.undeclare()
    assert len(received[keys.mtm_servo_jf]) >= 3
    assert received[keys.mtm_measured_js], "the ACL must not block the optimiser's other traffic"
    assert all(not r.startswith(b"rogue") for r in received[keys.mtm_servo_jf]), (
        "a non-guidance user reached the master"
    )


def test_an_unknown_user_cannot_connect(tmp_path: Path) -> None:
    credentials = tmp_path / "credentials.txt"
    credentials.write_text("guidance:pw-guidance\n")
    port = free_tcp_port()
    with zenoh.open(_router_without_tls(port, credentials)), pytest.raises(zenoh.ZError):
        _client(port, "mallory").close()
