"""Key expressions: the CRTK names behind the bridge prefix, the application keys, and what is refused."""

from __future__ import annotations

import pytest

from app.bus.errors import InvalidKeyError
from app.bus.keys import COMMAND_NAMES, ROBOT_KEY_TABLE, SERVICE_NAMES, AppKeys, RobotKeys

# (table name, key with no prefix) for the default arms PSM1/MTMR: the dVRK topics minus the leading '/'.
EXPECTED_ROBOT_KEYS = {
    "psm_measured_js": "PSM1/measured_js",
    "psm_measured_cp": "PSM1/measured_cp",
    "psm_servo_cp": "PSM1/servo_cp",
    "psm_jaw_measured_js": "PSM1/jaw/measured_js",
    "psm_jaw_servo_jp": "PSM1/jaw/servo_jp",
    "psm_operating_state": "PSM1/operating_state",
    "psm_state_command": "PSM1/state_command",
    "mtm_measured_js": "MTMR/measured_js",
    "mtm_measured_cp": "MTMR/measured_cp",
    "mtm_servo_jf": "MTMR/servo_jf",
    "mtm_body_servo_cf": "MTMR/body/servo_cf",
    "mtm_body_measured_cf": "MTMR/body/measured_cf",
    "mtm_gripper_measured_js": "MTMR/gripper/measured_js",
    "mtm_operating_state": "MTMR/operating_state",
    "mtm_hold": "MTMR/hold",
    "mtm_free": "MTMR/free",
    "mtm_state_command": "MTMR/state_command",
    "needle_measured_cp": "needle/measured_cp",
}


@pytest.mark.parametrize(("name", "key"), sorted(EXPECTED_ROBOT_KEYS.items()))
def test_robot_keys_without_prefix_are_the_ros_topics_without_slash(name: str, key: str) -> None:
    keys = RobotKeys()
    assert getattr(keys, name) == key
    entry = next(e for e in ROBOT_KEY_TABLE if e.name == name)
    assert keys.ros_topic(entry) == "/" + key


@pytest.mark.parametrize(("namespace", "prefix"), [("", ""), ("/", ""), ("/dvrk", "dvrk"), ("/lab/dvrk/", "lab/dvrk")])
def test_bridge_namespace_becomes_the_prefix(namespace: str, prefix: str) -> None:
    keys = RobotKeys.from_namespace(namespace)
    expected = {name: f"{prefix}/{key}" if prefix else key for name, key in EXPECTED_ROBOT_KEYS.items()}
    assert keys.all() == expected


def test_arm_names_are_configurable() -> None:
    keys = RobotKeys(prefix="dvrk", psm="PSM2", mtm="MTML")
    assert keys.psm_servo_cp == "dvrk/PSM2/servo_cp"
    assert keys.mtm_body_servo_cf == "dvrk/MTML/body/servo_cf"
    assert keys.needle_measured_cp == "dvrk/needle/measured_cp"


def test_table_covers_every_descriptor() -> None:
    assert set(RobotKeys().all()) == set(EXPECTED_ROBOT_KEYS)


@pytest.mark.parametrize("prefix", ["*", "dvrk/**", "a//b", "/dvrk", "dv rk", "x$y", "a?b"])
def test_prefix_with_wildcards_or_empty_parts_is_refused(prefix: str) -> None:
    with pytest.raises(InvalidKeyError, match="bridge prefix"):
        RobotKeys(prefix=prefix)


@pytest.mark.parametrize("arm", ["", "PSM1/jaw", "*", "MTM R"])
def test_bad_arm_name_is_refused(arm: str) -> None:
    with pytest.raises(InvalidKeyError):
        RobotKeys(psm=arm)


def test_application_keys() -> None:
    app = AppKeys()
    assert app.optimiser_optimum == "needleguide/optimiser/optimum"
    assert app.optimiser_costmap == "needleguide/optimiser/costmap"
    assert app.guidance_state == "needleguide/guidance/state"
    assert app.grasp_taken == "needleguide/grasp/taken"
    assert app.stitch_outcome == "needleguide/stitch/outcome"
    assert app.command("accept_grasp") == "needleguide/command/accept_grasp"
    assert app.commands_all == "needleguide/command/*"
    assert app.config_get("guidance") == "needleguide/config/guidance/get"
    assert app.config_set("optimiser") == "needleguide/config/optimiser/set"
    assert app.alive("sim") == "needleguide/alive/sim"
    assert app.alive_all == "needleguide/alive/*"


@pytest.mark.parametrize("name", COMMAND_NAMES)
def test_command_name_inverts_command(name: str) -> None:
    app = AppKeys()
    assert app.command_name(app.command(name)) == name  # type: ignore[arg-type]


@pytest.mark.parametrize("service", SERVICE_NAMES)
def test_service_of_alive_inverts_alive(service: str) -> None:
    app = AppKeys()
    assert app.service_of_alive(app.alive(service)) == service  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "call",
    [
        lambda a: a.command("launch_missiles"),
        lambda a: a.config_get("nobody"),
        lambda a: a.alive("*"),
        lambda a: a.command_name("needleguide/command/unknown"),
        lambda a: a.command_name("other/command/reset"),
        lambda a: a.service_of_alive("needleguide/alive/sim/extra"),
    ],
)
def test_unknown_names_are_refused(call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InvalidKeyError, match="invalid"):
        call(AppKeys())


def test_application_root_is_configurable_and_checked() -> None:
    assert AppKeys(root="lab1/needleguide").guidance_state == "lab1/needleguide/guidance/state"
    with pytest.raises(InvalidKeyError):
        AppKeys(root="")
