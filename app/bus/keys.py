"""Every key expression of NeedleGuide, in one place. Nothing outside :mod:`app.bus` formats a key.

Robot-facing keys are the dVRK's CRTK topics exactly as zenoh-bridge-ros2dds exposes them: the ROS 2
topic without its leading ``/``, behind the bridge's namespace if it has one (``/PSM1/measured_js`` is
``PSM1/measured_js``; with the bridge namespace ``/dvrk`` it is ``dvrk/PSM1/measured_js``). Their
payloads are ROS 2 CDR (:mod:`app.bus.cdr`). Application keys live under ``needleguide/`` and carry
versioned JSON (:mod:`app.bus.schemas`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal, TypeVar, overload

from app.bus.errors import InvalidKeyError

__all__ = [
    "APP_ROOT",
    "COMMAND_NAMES",
    "FRAMED_KEY_NAMES",
    "ROBOT_KEY_TABLE",
    "SERVICE_NAMES",
    "WORLD_FRAME",
    "AppKeys",
    "BusKeys",
    "CommandName",
    "FrameRule",
    "FramedKeyName",
    "RobotKey",
    "RobotKeys",
    "ServiceName",
]

APP_ROOT = "needleguide"

ServiceName = Literal["api", "dashboard", "grasp", "guidance", "launcher", "optimiser", "recorder", "sim", "tracker"]
SERVICE_NAMES: tuple[ServiceName, ...] = (
    "api",
    "dashboard",
    "grasp",
    "guidance",
    "launcher",
    "optimiser",
    "recorder",
    "sim",
    "tracker",
)

CommandName = Literal["accept_grasp", "gains", "guidance_enable", "needle_nudge", "reset", "run_stitch", "scenario"]
COMMAND_NAMES: tuple[CommandName, ...] = (
    "accept_grasp",
    "gains",
    "guidance_enable",
    "needle_nudge",
    "reset",
    "run_stitch",
    "scenario",
)

# One key chunk: a ROS name segment. No Zenoh wildcards or special characters ('*', '$', '#', '?', '@').
_CHUNK = re.compile(r"[A-Za-z0-9_\-]+")
_CHUNK_RULE = "use letters, digits, '_' or '-' (no wildcards, no empty '/'-separated parts)"

ArmRole = Literal["psm", "mtm", "needle"]
# Which header frame_id a pose or wrench key carries: "base" is the arm's base frame ``<arm>_base`` (the
# PSM's is centred on its RCM), "tip" the MTM tip frame ``<mtm>_tip`` (the body wrench's axes), "world" the
# scenario's world frame. Joint states, operating states, commands and Empty carry no frame that means
# anything (ROS leaves JointState's empty: joint space has no frame), so their frame_id is not checked.
FrameRule = Literal["base", "tip", "world"]
WORLD_FRAME = "world"  # the needle tracker's frame: the scenario's world frame
_Name = TypeVar("_Name", bound=str)


def _check_path(what: str, value: str, *, allow_empty: bool) -> str:
    if value == "" and allow_empty:
        return value
    if not all(_CHUNK.fullmatch(chunk) for chunk in value.split("/")):
        raise InvalidKeyError(what, value, _CHUNK_RULE)
    return value


@dataclass(frozen=True, slots=True)
class RobotKey:
    """One robot-facing key: which arm it belongs to, its CRTK suffix and its ROS 2 message type."""

    name: str  # attribute name on RobotKeys, e.g. "psm_measured_js"
    role: ArmRole
    suffix: str  # CRTK command path under the arm namespace, e.g. "jaw/measured_js"
    ros_type: str  # e.g. "sensor_msgs/msg/JointState"
    frame: FrameRule | None = None  # the header frame_id its payloads must carry (None: not checked)


_JS = "sensor_msgs/msg/JointState"
_POSE = "geometry_msgs/msg/PoseStamped"
_WRENCH = "geometry_msgs/msg/WrenchStamped"
_STATE = "crtk_msgs/msg/OperatingState"
_COMMAND = "crtk_msgs/msg/StringStamped"
_EMPTY = "std_msgs/msg/Empty"

ROBOT_KEY_TABLE: tuple[RobotKey, ...] = (
    RobotKey("psm_measured_js", "psm", "measured_js", _JS),
    RobotKey("psm_measured_cp", "psm", "measured_cp", _POSE, "base"),
    RobotKey("psm_servo_cp", "psm", "servo_cp", _POSE, "base"),
    RobotKey("psm_jaw_measured_js", "psm", "jaw/measured_js", _JS),
    RobotKey("psm_jaw_servo_jp", "psm", "jaw/servo_jp", _JS),
    RobotKey("psm_operating_state", "psm", "operating_state", _STATE),
    RobotKey("psm_state_command", "psm", "state_command", _COMMAND),
    RobotKey("mtm_measured_js", "mtm", "measured_js", _JS),
    RobotKey("mtm_measured_cp", "mtm", "measured_cp", _POSE, "base"),
    RobotKey("mtm_servo_jf", "mtm", "servo_jf", _JS),
    RobotKey("mtm_body_servo_cf", "mtm", "body/servo_cf", _WRENCH, "tip"),
    RobotKey("mtm_body_measured_cf", "mtm", "body/measured_cf", _WRENCH, "tip"),
    RobotKey("mtm_gripper_measured_js", "mtm", "gripper/measured_js", _JS),
    RobotKey("mtm_operating_state", "mtm", "operating_state", _STATE),
    RobotKey("mtm_hold", "mtm", "hold", _EMPTY),
    RobotKey("mtm_free", "mtm", "free", _EMPTY),
    RobotKey("mtm_state_command", "mtm", "state_command", _COMMAND),
    RobotKey("needle_measured_cp", "needle", "measured_cp", _POSE, "world"),
)
_BY_NAME = {entry.name: entry for entry in ROBOT_KEY_TABLE}
FramedKeyName = Literal[
    "psm_measured_cp", "psm_servo_cp", "mtm_measured_cp", "mtm_body_servo_cf", "mtm_body_measured_cf",
    "needle_measured_cp",
]  # fmt: skip
FRAMED_KEY_NAMES: tuple[FramedKeyName, ...] = (
    "psm_measured_cp",
    "psm_servo_cp",
    "mtm_measured_cp",
    "mtm_body_servo_cf",
    "mtm_body_measured_cf",
    "needle_measured_cp",
)


class _ArmKey:
    """Descriptor: ``RobotKeys().psm_measured_js`` is the concrete key string for that table entry."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.entry = _BY_NAME[name]

    @overload
    def __get__(self, instance: None, owner: type) -> _ArmKey: ...
    @overload
    def __get__(self, instance: RobotKeys, owner: type) -> str: ...
    def __get__(self, instance: RobotKeys | None, owner: type) -> str | _ArmKey:
        if instance is None:
            return self
        return instance.key_of(self.entry)


@dataclass(frozen=True, slots=True)
class RobotKeys:
    """CRTK keys of one PSM, one MTM and the tracked needle, behind the bridge namespace ``prefix``.

    ``prefix`` is the bridge namespace without its leading ``/`` ('' for none, 'dvrk' for ``/dvrk``);
    ``psm``/``mtm`` are the dVRK arm names (``PSM1``…``PSM3``, ``MTML``/``MTMR``). ``frames`` overrides,
    by table name, the frame_id a pose or wrench key must carry (:meth:`frame_of`); ``()`` keeps the rules.
    """

    prefix: str = ""
    psm: str = "PSM1"
    mtm: str = "MTMR"
    needle: str = "needle"
    frames: tuple[tuple[FramedKeyName, str], ...] = ()

    def __post_init__(self) -> None:
        _check_path("bridge prefix", self.prefix, allow_empty=True)
        for what, value in (("PSM name", self.psm), ("MTM name", self.mtm), ("needle name", self.needle)):
            if not _CHUNK.fullmatch(value):
                raise InvalidKeyError(what, value, _CHUNK_RULE + " and a single part")
        for name, frame_id in self.frames:
            _member("framed robot key", name, FRAMED_KEY_NAMES)
            if not isinstance(frame_id, str):
                raise InvalidKeyError(f"frame_id of {name}", repr(frame_id), "a string (may be empty)")

    @classmethod
    def from_namespace(cls, namespace: str, *, psm: str = "PSM1", mtm: str = "MTMR") -> RobotKeys:
        """Keys for a zenoh-bridge-ros2dds started with ``namespace`` ('/', '' or e.g. '/dvrk')."""
        return cls(prefix=namespace.strip("/"), psm=psm, mtm=mtm)

    def arm(self, role: ArmRole) -> str:
        return {"psm": self.psm, "mtm": self.mtm, "needle": self.needle}[role]

    def key_of(self, entry: RobotKey) -> str:
        parts = [self.prefix, self.arm(entry.role), entry.suffix]
        return "/".join(part for part in parts if part)

    def ros_topic(self, entry: RobotKey) -> str:
        """The ROS 2 topic behind a key (without the bridge namespace): ``/PSM1/measured_js``."""
        return f"/{self.arm(entry.role)}/{entry.suffix}"

    def all(self) -> dict[str, str]:
        """Every robot key by table name, e.g. ``{"psm_measured_js": "PSM1/measured_js", ...}``."""
        return {entry.name: self.key_of(entry) for entry in ROBOT_KEY_TABLE}

    def frame_of(self, name: FramedKeyName) -> str:
        """The header frame_id a payload on the key ``name`` must carry: the override in ``frames`` if any,
        else by the table's rule ``PSM1_base``, ``MTMR_base``, ``MTMR_tip`` or ``world`` (what the simulator
        publishes and, for ``measured_cp``, what a dVRK 2.x publishes without a console base frame)."""
        for overridden, frame_id in self.frames:
            if overridden == name:
                return frame_id
        entry = _BY_NAME[_member("framed robot key", name, FRAMED_KEY_NAMES)]
        if entry.frame == "world":
            return WORLD_FRAME
        return f"{self.arm(entry.role)}_{entry.frame}"

    def frames_all(self) -> dict[FramedKeyName, str]:
        """The frame_id every pose and wrench key must carry, by table name."""
        return {name: self.frame_of(name) for name in FRAMED_KEY_NAMES}

    psm_measured_js = _ArmKey()
    psm_measured_cp = _ArmKey()
    psm_servo_cp = _ArmKey()
    psm_jaw_measured_js = _ArmKey()
    psm_jaw_servo_jp = _ArmKey()
    psm_operating_state = _ArmKey()
    psm_state_command = _ArmKey()
    mtm_measured_js = _ArmKey()
    mtm_measured_cp = _ArmKey()
    mtm_servo_jf = _ArmKey()
    mtm_body_servo_cf = _ArmKey()
    mtm_body_measured_cf = _ArmKey()
    mtm_gripper_measured_js = _ArmKey()
    mtm_operating_state = _ArmKey()
    mtm_hold = _ArmKey()
    mtm_free = _ArmKey()
    mtm_state_command = _ArmKey()
    needle_measured_cp = _ArmKey()


@dataclass(frozen=True, slots=True)
class AppKeys:
    """Application keys under ``root`` (``needleguide``), payloads from :mod:`app.bus.schemas`."""

    root: str = APP_ROOT

    def __post_init__(self) -> None:
        _check_path("application root", self.root, allow_empty=False)

    def _key(self, *parts: str) -> str:
        return "/".join((self.root, *parts))

    @property
    def optimiser_optimum(self) -> str:
        return self._key("optimiser", "optimum")

    @property
    def optimiser_costmap(self) -> str:
        return self._key("optimiser", "costmap")

    @property
    def guidance_state(self) -> str:
        return self._key("guidance", "state")

    @property
    def guidance_view(self) -> str:
        """The guidance state at display rate (and at once on a change of enabled, fault or status): what the
        dashboard and the front door read, so the 1 kHz stream is not fanned out to every display."""
        return self._key("guidance", "view")

    @property
    def grasp_taken(self) -> str:
        return self._key("grasp", "taken")

    @property
    def stitch_outcome(self) -> str:
        return self._key("stitch", "outcome")

    @property
    def stitch_refused(self) -> str:
        """Why the grasp service will not run a ``run_stitch`` (payload :class:`~app.bus.schemas.StitchRefused`)."""
        return self._key("stitch", "refused")

    @property
    def sim_hand(self) -> str:
        """The simulated operator's hand (simulator only; payload :class:`~app.bus.schemas.SimHand`)."""
        return self._key("sim", "hand")

    def command(self, name: CommandName) -> str:
        return self._key("command", _member("command name", name, COMMAND_NAMES))

    @property
    def commands_all(self) -> str:
        """Subscribe here to receive every operator command; the last chunk names it."""
        return self._key("command", "*")

    def command_name(self, key: str) -> CommandName:
        """Which command a concrete key carries (inverse of :meth:`command`)."""
        head, _, name = key.rpartition("/")
        if head != self._key("command"):
            raise InvalidKeyError("command key", key, f"expected '{self._key('command', '<name>')}'")
        return _member("command name", name, COMMAND_NAMES)

    def config_get(self, service: ServiceName) -> str:
        return self._key("config", _member("service name", service, SERVICE_NAMES), "get")

    def config_set(self, service: ServiceName) -> str:
        return self._key("config", _member("service name", service, SERVICE_NAMES), "set")

    def alive(self, service: ServiceName) -> str:
        return self._key("alive", _member("service name", service, SERVICE_NAMES))

    @property
    def alive_all(self) -> str:
        return self._key("alive", "*")

    def service_of_alive(self, key: str) -> ServiceName:
        """Which service a liveliness key belongs to (inverse of :meth:`alive`)."""
        head, _, name = key.rpartition("/")
        if head != self._key("alive"):
            raise InvalidKeyError("liveliness key", key, f"expected '{self._key('alive', '<service>')}'")
        return _member("service name", name, SERVICE_NAMES)

    def all(self) -> dict[str, str]:
        """Every concrete application key by a readable name (for docs, ACLs and recording)."""
        out = {
            "optimiser_optimum": self.optimiser_optimum,
            "optimiser_costmap": self.optimiser_costmap,
            "guidance_state": self.guidance_state,
            "guidance_view": self.guidance_view,
            "grasp_taken": self.grasp_taken,
            "stitch_outcome": self.stitch_outcome,
            "stitch_refused": self.stitch_refused,
            "sim_hand": self.sim_hand,
        }
        out.update({f"command_{name}": self.command(name) for name in COMMAND_NAMES})
        return out


def _member(what: str, value: str, allowed: tuple[_Name, ...]) -> _Name:
    for option in allowed:
        if value == option:
            return option
    raise InvalidKeyError(what, value, f"one of {', '.join(allowed)}")


@dataclass(frozen=True, slots=True)
class BusKeys:
    """The robot and application keys a service uses, handed to it as one object."""

    robot: RobotKeys = field(default_factory=RobotKeys)
    app: AppKeys = field(default_factory=AppKeys)
