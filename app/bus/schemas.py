"""JSON payloads of the ``needleguide/`` keys: versioned, strict pydantic v2 models.

Every model carries ``"v": 1`` (a reader refuses a version it does not know), forbids unknown fields,
refuses NaN and infinity, and does not coerce types (``"1"`` is not a number, ``1`` is not a bool).
``stamp`` is wall-clock UNIX time [s], the clock of the ROS headers. Vectors are JSON arrays: wrenches
``[fx, fy, fz, tx, ty, tz]`` in N and N·m, grasps ``z = [n, alpha]`` (eq. 5: the arc fraction along the
needle [-] and the grasp angle about it [rad]). Encode with :func:`encode`, decode with a
:class:`JsonCodec` (or :func:`decode`), which raises only :class:`~app.bus.errors.MessageRejected`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Generic, Literal, Self, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from app.bus.codec import DEFAULT_JSON_MAX_BYTES, check_size
from app.bus.errors import InvalidKeyError, MessageRejected
from app.bus.keys import AppKeys, CommandName, ServiceName

__all__ = [
    "COMMAND_MAX_BYTES",
    "COMMAND_SCHEMAS",
    "MAX_COSTMAP_SIDE",
    "MAX_GRIPPER_RAD",
    "MAX_HAND_REACH_S",
    "MAX_NUDGE_ROTATION_RAD",
    "MAX_NUDGE_TRANSLATION_M",
    "MAX_OPTIMUM_HISTORY",
    "MAX_TRACE_SAMPLES",
    "AcceptGrasp",
    "Branch",
    "CommandCodec",
    "Config",
    "ConfigError",
    "ConfigSet",
    "ConfigValue",
    "Costmap",
    "FaultKindName",
    "Gains",
    "GraspCandidate",
    "GraspTaken",
    "GuidanceEnable",
    "GuidanceState",
    "Iterate",
    "JsonCodec",
    "LoopStats",
    "NeedleNudge",
    "Optimum",
    "Payload",
    "Pose",
    "Reset",
    "RunStitch",
    "Scenario",
    "SimHand",
    "StitchOutcome",
    "StitchRefused",
    "StitchTrace",
    "decode",
    "encode",
]

MAX_COSTMAP_SIDE = 256  # cells per axis; 256 x 256 fits DEFAULT_JSON_MAX_BYTES only sparsely, 128 x 128 always
MAX_NUDGE_TRANSLATION_M = 0.05  # [m] one nudge moves the simulated needle by at most 5 cm
MAX_NUDGE_ROTATION_RAD = 3.141592653589793  # [rad] rotation-vector norm of one nudge
COMMAND_MAX_BYTES = 16 * 1024  # an operator command is a few hundred bytes
MAX_HAND_REACH_S = 30.0  # [s] longest reach the simulated hand accepts
MAX_GRIPPER_RAD = 1.2  # [rad] about 70 degrees, beyond the MTM gripper's 60-degree opening
MAX_OPTIMUM_HISTORY = 256  # iterates of the descent an optimum carries (the descent stops at 200 steps)
MAX_TRACE_SAMPLES = 101  # samples of the joint trace a stitch outcome carries
_MAX_TEXT = 512  # characters in a reason, name or fault description

Stamp = Annotated[float, Field(ge=0.0, description="UNIX time [s]")]
Text = Annotated[str, Field(max_length=_MAX_TEXT)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$")]
User = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")]  # a user name, as app.api.settings.TokenGrant
GraspZ = tuple[float, float]  # [n [-], alpha [rad]]
Vector3 = tuple[float, float, float]
Vector6 = tuple[float, float, float, float, float, float]
Positive6 = tuple[
    Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)],
    Annotated[float, Field(gt=0)],
]
ConfigValue = bool | int | float | str | list[float]


class Payload(BaseModel):
    """Base of every JSON payload: version 1, strict, frozen, no unknown fields, no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)

    v: Literal[1] = 1


class Branch(Payload):
    """Which inverse-kinematics branch a grasp uses (app.grasp.cost.Branch)."""

    jaw_flipped: bool
    roll_turns: int


class GraspCandidate(Payload):
    z: GraspZ
    H: float  # cost, eq. 8 [-]
    branch: Branch


class Pose(Payload):
    """A frame's pose in another: position [m] and unit quaternion [x, y, z, w] (as ROS)."""

    position_m: Vector3
    quaternion_xyzw: tuple[float, float, float, float]

    @model_validator(mode="after")
    def _unit(self) -> Self:
        norm2 = sum(c * c for c in self.quaternion_xyzw)
        if abs(norm2 - 1.0) > 2e-3:  # |q| = 1 +- 1e-3, the CDR messages' tolerance
            raise ValueError("quaternion_xyzw must be a unit quaternion (norm 1 +- 1e-3)")
        return self


class CostDefinition(Payload):
    """Which H (eqs. 8-11) an optimum minimised: h = (1/lambda) sum h_j + w_s h_s integrated over N stitch
    samples. Whoever compares an H with z*'s (the grasp service's H(z), the records' H(z)/H(z*)) uses it."""

    samples: Annotated[int, Field(ge=5, le=1001)]
    joint_limit_lambda: Annotated[float, Field(gt=0.0, le=1e3)]
    manipulability_weight: Annotated[float, Field(ge=0.0, le=1e3)]


class Iterate(Payload):
    """One accepted iterate of the projected descent (eq. 12-13): the grasp and its cost."""

    z: GraspZ
    H: float  # cost, eq. 8 [-]


class Optimum(Payload):
    """``needleguide/optimiser/optimum``: z* and the ranked alternatives, or why there is none."""

    stamp: Stamp
    feasible: bool
    z_star: GraspZ | None = None
    H: float | None = None
    branch: Branch | None = None
    alternatives: list[GraspCandidate] = Field(default_factory=list, max_length=64)  # ranked, best first, z* excluded
    reason: Text | None = None  # why no grasp is feasible
    needle_stamp: Stamp | None = None  # stamp of the needle pose this optimum was computed for
    solve_time_s: Annotated[float, Field(ge=0.0)] | None = None
    # PSM tool-tip pose of z* in the PSM base (RCM) frame, needle at needle_stamp's pose (stitch start, s = 0),
    # on z*'s branch: the guidance maps it through eq. 18 to its MTM target. Optional: added in v1, readers of
    # older senders see None.
    T_psmbase_tip: Pose | None = None
    # The descent that found z*: its start, then every accepted iterate, so H never increases along it (eq. 12-13
    # with Armijo). Optional: added in v1, older senders leave it empty.
    history: list[Iterate] = Field(default_factory=list, max_length=MAX_OPTIMUM_HISTORY)
    # The H this optimum minimised (weights and samples, settable on the optimiser). Optional: added in v1,
    # older senders leave it out and readers then assume the scenario's own.
    cost: CostDefinition | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        present = [self.z_star is not None, self.H is not None, self.branch is not None]
        if self.feasible and not all(present):
            raise ValueError("a feasible optimum needs z_star, H and branch")
        if not self.feasible and (any(present) or self.T_psmbase_tip is not None or self.reason is None):
            raise ValueError("an infeasible optimum has no z_star, H, branch or T_psmbase_tip, and gives a reason")
        return self


class Costmap(Payload):
    """``needleguide/optimiser/costmap``: ``H[i][j]`` at ``(n[i], alpha[j])``; null where infeasible."""

    stamp: Stamp
    n: list[float] = Field(min_length=1, max_length=MAX_COSTMAP_SIDE)
    alpha: list[float] = Field(min_length=1, max_length=MAX_COSTMAP_SIDE)
    H: list[list[float | None]]

    @model_validator(mode="after")
    def _shape(self) -> Self:
        if len(self.H) != len(self.n) or any(len(row) != len(self.alpha) for row in self.H):
            raise ValueError(f"H must be {len(self.n)} rows of {len(self.alpha)} (len(n) x len(alpha))")
        return self


class LoopStats(Payload):
    """Timing of the guidance loop, in each :class:`GuidanceState` (read by ``needleguide bench bus``)."""

    latency_s: Annotated[float, Field(ge=0.0)] | None  # MTM state arrival -> command publish, this period
    compute_s: Annotated[float, Field(ge=0.0)]  # work of this period, inputs read to state published
    loops: Annotated[int, Field(ge=0)]  # periods run since the service started
    deadline_misses: Annotated[int, Field(ge=0)]  # periods whose work ended after the period did (cumulative)
    rejected: Annotated[int, Field(ge=0)]  # input messages refused so far (malformed, NaN, oversized, wrong shape)
    # Header stamp of the MTMR/measured_js this period's command was computed from: state.stamp minus it is
    # the latency from the MTM state's publication to the command (same clock on one machine).
    input_stamp: Stamp | None = None


# Why the cue is not live: the values of app.control.guidance_machine.FaultKind (a test keeps them equal).
# "waiting", "not_ready", "off", "no_target" and "dropout" clear by themselves; the rest latch until an enable.
FaultKindName = Literal[
    "waiting", "not_ready", "off", "no_target", "dropout",
    "watchdog", "link_delay", "nan_input", "driver_lost", "optimiser_gone",
]  # fmt: skip


class GuidanceState(Payload):
    """``needleguide/guidance/state``, at the loop rate: the cue actually commanded and why."""

    stamp: Stamp
    seq: Annotated[int, Field(ge=0)]  # +1 per loop period; a gap is a lost message
    enabled: bool
    fault: Text | None  # null, or why guidance is off, for people (e.g. "input gap: MTMR/measured_js 3.1 ms")
    fault_kind: FaultKindName | None = None  # null exactly when fault is; what programs read
    dropouts: Annotated[int, Field(ge=0)] = 0  # short input gaps since the service started (none latched)
    latched_faults: Annotated[int, Field(ge=0)] = 0  # faults latched since the service started
    wrench: Vector6  # [N, N·m], tip wrench commanded, base axes; zeros when disabled or faulted
    distance_m: Annotated[float, Field(ge=0.0)] | None  # to the target grasp; null without a target
    orientation_error_rad: Annotated[float, Field(ge=0.0)] | None = None
    energy_J: Annotated[float, Field(ge=0.0)] | None = None  # passivity tank; null when the tank is off
    status: Literal["ok", "capped", "rate_limited", "nan_input", "stale_input"] = "ok"
    force_cap_N: Annotated[float, Field(gt=0.0)]
    torque_cap_Nm: Annotated[float, Field(gt=0.0)]
    mode: Literal["servo_jf", "body/servo_cf"] = "servo_jf"
    stats: LoopStats | None = None  # optional: added in v1, older senders leave it out


class GraspTaken(Payload):
    """``needleguide/grasp/taken``: the grasp the operator closed the jaws on, projected onto the manifold.

    Published for every accept attempt: ``accepted`` false (and ``message`` saying how far off) when the
    tool was outside the capture tolerance; then no stitch follows."""

    stamp: Stamp
    z: GraspZ
    branch: Branch
    H: float | None  # cost at z; null if infeasible
    distance_m: Annotated[float, Field(ge=0.0)]  # from z* when accepted
    accepted: bool = True
    position_residual_mm: Annotated[float, Field(ge=0.0)] | None = None  # tool to the nearest grasp
    angle_residual_deg: Annotated[float, Field(ge=0.0)] | None = None
    message: Text | None = None
    user: User | None = None  # who asked for it (AcceptGrasp.user)


JointIndex = Annotated[int, Field(ge=1, le=6)]  # PSM joint number, 1-based as in the DH tables
NonNegative6 = tuple[
    Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)],
    Annotated[float, Field(ge=0)],
]


class StitchTrace(Payload):
    """The joints during an executed stitch, resampled to at most :data:`MAX_TRACE_SAMPLES` samples.

    ``q[k]`` is the joint vector at ``t_s[k]`` [rad, rad, m, rad, rad, rad]; ``speed[k]`` the largest |qdot|
    of each joint since the previous sample [rad/s, m/s for joint 3], so a peak between samples still shows;
    ``lower``/``upper`` the joint limits in force."""

    t_s: list[Annotated[float, Field(ge=0.0)]] = Field(min_length=2, max_length=MAX_TRACE_SAMPLES)
    q: list[Vector6] = Field(max_length=MAX_TRACE_SAMPLES)
    speed: list[NonNegative6] = Field(max_length=MAX_TRACE_SAMPLES)
    lower: Vector6
    upper: Vector6

    @model_validator(mode="after")
    def _shape(self) -> Self:
        if not len(self.q) == len(self.speed) == len(self.t_s):
            raise ValueError(f"t_s, q and speed must have one entry per sample ({len(self.t_s)})")
        if any(hi <= lo for lo, hi in zip(self.lower, self.upper, strict=True)):
            raise ValueError("every upper limit must exceed its lower limit")
        if any(b < a for a, b in zip(self.t_s, self.t_s[1:], strict=False)):
            raise ValueError("t_s must not decrease")
        return self


class StitchOutcome(Payload):
    """``needleguide/stitch/outcome``: what executing the stitch from the taken grasp did.

    The figures after ``joint_limit_hit`` are optional (added in v1; older senders and recordings leave them
    out): ``min_limit_margin`` is the smallest distance of any joint to a limit along the stitch as a fraction
    of that joint's range (0 at a limit, 0.5 mid-range), ``peak_joint_speed_rad_s`` the largest |qdot| of the
    revolute joints (joint 3 is prismatic and left out), each with the joint it happened on."""

    stamp: Stamp
    success: bool
    reason: Text | None = None  # why it failed
    z: GraspZ
    max_tracking_error_m: Annotated[float, Field(ge=0.0)]
    max_orientation_error_rad: Annotated[float, Field(ge=0.0)]
    joint_limit_hit: bool
    min_limit_margin: Annotated[float, Field(ge=0.0, le=0.5)] | None = None
    min_limit_margin_joint: JointIndex | None = None
    peak_joint_speed_rad_s: Annotated[float, Field(ge=0.0)] | None = None
    peak_joint_speed_joint: JointIndex | None = None
    trace: StitchTrace | None = None
    # Added in v1 with ``run_stitch`` (older senders leave them out: an accepted grasp, no speed flag).
    # ``kind``: "accepted" (the stitch of an accepted grasp, which the records keep) or "preview" (the answer to
    # the ``run_stitch`` with ``request_id``; never an attempt's outcome). ``near_singular``: some revolute joint
    # went faster than its dVRK maximum (app.sim.stitch_execution.DVRK_PSM_MAX_JOINT_SPEED); the joint whose
    # peak is the largest fraction of its maximum, that peak [rad/s] and that maximum [rad/s].
    kind: Literal["accepted", "preview"] = "accepted"
    request_id: Name | None = None
    near_singular: bool | None = None
    near_singular_joint: JointIndex | None = None
    near_singular_speed_rad_s: Annotated[float, Field(ge=0.0)] | None = None
    near_singular_limit_rad_s: Annotated[float, Field(gt=0.0)] | None = None

    @model_validator(mode="after")
    def _preview_answers_a_request(self) -> Self:
        if (self.kind == "preview") != (self.request_id is not None):
            raise ValueError("a preview carries the request_id of its run_stitch, an accepted stitch none")
        if self.near_singular and self.near_singular_joint is None:
            raise ValueError("a near-singular stitch names its joint (near_singular_joint)")
        return self


class StitchRefused(Payload):
    """``needleguide/stitch/refused``: the grasp service will not run the ``run_stitch`` ``request_id``, and why.

    ``code``: "invalid_z" (z outside the grasp box of eq. 12), "no_optimum" (no z given and no feasible z* yet),
    "busy" (the preview queue is full) or "error" (the stitch failed to run; the service logged it)."""

    stamp: Stamp
    request_id: Name
    code: Literal["invalid_z", "no_optimum", "busy", "error"]
    reason: Text


class AcceptGrasp(Payload):
    """``needleguide/command/accept_grasp``: close the jaws and take the current grasp. ``user``: who asked
    (the front door's user of the token; null when unknown), carried into the grasp taken for the records."""

    stamp: Stamp
    user: User | None = None


class RunStitch(Payload):
    """``needleguide/command/run_stitch``: play the post-grasp stitch from grasp ``z`` without grasping.

    ``z`` [n, alpha] defaults to the optimiser's current z*. The grasp service answers with a
    :class:`StitchOutcome` of ``kind`` "preview" carrying ``request_id``, or a :class:`StitchRefused`."""

    stamp: Stamp
    request_id: Name
    z: GraspZ | None = None


class Gains(Payload):
    """``needleguide/command/gains``: diagonal impedance gains, axes [x, y, z, rx, ry, rz] (Table I units)."""

    stamp: Stamp
    mass: Positive6  # [kg, kg·m²]
    stiffness: Positive6  # [N/m, N·m/rad]
    damping: Positive6  # [N·s/m, N·m·s/rad]


class GuidanceEnable(Payload):
    """``needleguide/command/guidance_enable``: switch the cue on (the explicit re-enable after a fault) or off."""

    stamp: Stamp
    enabled: bool


class Scenario(Payload):
    """``needleguide/command/scenario``: load a scenario by name."""

    stamp: Stamp
    name: Name


class NeedleNudge(Payload):
    """``needleguide/command/needle_nudge``: move the simulated needle, world axes."""

    stamp: Stamp
    translation_m: tuple[
        Annotated[float, Field(ge=-MAX_NUDGE_TRANSLATION_M, le=MAX_NUDGE_TRANSLATION_M)],
        Annotated[float, Field(ge=-MAX_NUDGE_TRANSLATION_M, le=MAX_NUDGE_TRANSLATION_M)],
        Annotated[float, Field(ge=-MAX_NUDGE_TRANSLATION_M, le=MAX_NUDGE_TRANSLATION_M)],
    ]
    rotation_rad: Vector3  # rotation vector

    @model_validator(mode="after")
    def _bounded(self) -> Self:
        if sum(c * c for c in self.rotation_rad) > MAX_NUDGE_ROTATION_RAD**2:
            raise ValueError(f"rotation_rad must have norm <= {MAX_NUDGE_ROTATION_RAD:g} rad")
        return self


class Reset(Payload):
    """``needleguide/command/reset``: back to the scenario's start."""

    stamp: Stamp


class SimHand(Payload):
    """``needleguide/sim/hand``: where the simulated operator's hand reaches (simulator only).

    ``z`` (an intended grasp [n, alpha], reached through the teleoperation mapping of eq. 18) or
    ``mtm_pose`` (an MTM tip pose in the MTM base frame), not both; neither: the hand lets go of the master.
    ``gripper_rad``: the gripper angle to hold; null lets the hand open and pinch on arrival.
    """

    stamp: Stamp
    z: GraspZ | None = None
    mtm_pose: Pose | None = None
    gripper_rad: Annotated[float, Field(ge=0.0, le=MAX_GRIPPER_RAD)] | None = None
    reach_duration_s: Annotated[float, Field(gt=0.0, le=MAX_HAND_REACH_S)] = 2.0

    @model_validator(mode="after")
    def _one_target(self) -> Self:
        if self.z is not None and self.mtm_pose is not None:
            raise ValueError("give z or mtm_pose, not both")
        return self


class Config(Payload):
    """Reply of ``needleguide/config/<service>/get`` and ``.../set``: the service's settings now."""

    service: ServiceName
    values: dict[Name, ConfigValue] = Field(max_length=256)


class ConfigSet(Payload):
    """Payload of a query on ``needleguide/config/<service>/set``: the settings to change."""

    values: dict[Name, ConfigValue] = Field(min_length=1, max_length=256)


class ConfigError(Payload):
    """Error reply of a config query: why the service refused."""

    reason: Text


COMMAND_SCHEMAS: dict[CommandName, type[Payload]] = {
    "accept_grasp": AcceptGrasp,
    "gains": Gains,
    "guidance_enable": GuidanceEnable,
    "needle_nudge": NeedleNudge,
    "reset": Reset,
    "run_stitch": RunStitch,
    "scenario": Scenario,
}

P = TypeVar("P", bound=Payload)


def _summary(error: ValidationError) -> str:
    parts = [f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in error.errors()[:3]]
    more = error.error_count() - len(parts)
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")


@dataclass(frozen=True)
class JsonCodec(Generic[P]):
    """Encode/decode one schema; ``decode`` raises only :class:`MessageRejected`."""

    model: type[P]
    max_bytes: int = DEFAULT_JSON_MAX_BYTES
    encoding: ClassVar[str] = "application/json"

    @property
    def type_name(self) -> str:
        return f"needleguide/{self.model.__name__}/v1"

    def with_max_bytes(self, max_bytes: int) -> JsonCodec[P]:
        return JsonCodec(self.model, max_bytes)

    def encode(self, message: P) -> bytes:
        return encode(message)

    def decode(self, payload: bytes, *, key: str) -> P:
        check_size(key, payload, self.max_bytes)
        try:
            return self.model.model_validate_json(payload)
        except ValidationError as exc:
            raise MessageRejected(key, f"invalid {self.type_name}: {_summary(exc)}") from exc

    def json_schema(self) -> dict[str, Any]:
        """The JSON Schema (e.g. for MCAP channels, so Foxglove can show the fields)."""
        return self.model.model_json_schema()


def encode(message: Payload) -> bytes:
    """UTF-8 JSON bytes of a payload (compact, no NaN: the model refused it on construction)."""
    return message.model_dump_json().encode()


def decode(model: type[P], payload: bytes, *, key: str, max_bytes: int = DEFAULT_JSON_MAX_BYTES) -> P:
    """Shortcut for ``JsonCodec(model, max_bytes).decode(payload, key=key)``."""
    return JsonCodec(model, max_bytes).decode(payload, key=key)


@dataclass(frozen=True)
class CommandCodec:
    """Every operator command on one subscription (``AppKeys.commands_all``): the key's last part picks the schema."""

    app: AppKeys = field(default_factory=AppKeys)
    max_bytes: int = COMMAND_MAX_BYTES
    encoding: ClassVar[str] = "application/json"
    type_name: ClassVar[str] = "needleguide/Command/v1"

    def encode(self, message: Payload) -> bytes:
        return encode(message)

    def decode(self, payload: bytes, *, key: str) -> Payload:
        try:
            name = self.app.command_name(key)
        except InvalidKeyError as exc:
            raise MessageRejected(key, str(exc)) from exc
        return JsonCodec(COMMAND_SCHEMAS[name], self.max_bytes).decode(payload, key=key)
