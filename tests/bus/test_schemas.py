"""JSON schemas: every payload round-trips; unknown fields, versions, NaN and wrong types are refused."""

from __future__ import annotations

import json
from typing import Any

import pytest

from app.bus.errors import MessageRejected
from app.bus.keys import COMMAND_NAMES, AppKeys
from app.bus.schemas import (
    COMMAND_SCHEMAS,
    AcceptGrasp,
    Branch,
    CommandCodec,
    Config,
    ConfigError,
    ConfigSet,
    Costmap,
    Gains,
    GraspCandidate,
    GraspTaken,
    GuidanceEnable,
    GuidanceState,
    Iterate,
    JsonCodec,
    NeedleNudge,
    Optimum,
    Payload,
    Reset,
    RunStitch,
    Scenario,
    StitchOutcome,
    StitchRefused,
    StitchTrace,
    decode,
    encode,
)

BRANCH = Branch(jaw_flipped=False, roll_turns=0)
TRACE = StitchTrace(
    t_s=[0.0, 1.0],
    q=[(0.0, 0.1, 0.12, 0.0, 0.0, 0.0), (0.1, 0.2, 0.13, 0.5, -0.2, 0.1)],
    speed=[(0.0,) * 6, (0.1, 0.1, 0.01, 0.5, 0.2, 0.1)],
    lower=(-1.0, -1.0, 0.0, -3.0, -1.5, -1.5),
    upper=(1.0, 1.0, 0.24, 3.0, 1.5, 1.5),
)
GUIDANCE = GuidanceState(
    stamp=1_797_000_000.25,
    seq=42,
    enabled=True,
    fault=None,
    wrench=(0.5, -1.0, 2.0, 0.01, 0.0, -0.02),
    distance_m=0.012,
    energy_J=0.008,
    status="capped",
    force_cap_N=3.0,
    torque_cap_Nm=0.1,
)
SAMPLES: list[Payload] = [
    GUIDANCE,
    Optimum(
        stamp=1.0,
        feasible=True,
        z_star=(0.4, 1.2),
        H=0.31,
        branch=BRANCH,
        alternatives=[GraspCandidate(z=(0.6, -0.5), H=0.4, branch=Branch(jaw_flipped=True, roll_turns=-1))],
        needle_stamp=0.9,
        solve_time_s=0.02,
        history=[Iterate(z=(0.0, 0.0), H=0.5), Iterate(z=(0.4, 1.2), H=0.31)],
    ),
    Optimum(stamp=1.0, feasible=False, reason="no grasp reaches the exit point"),
    Costmap(stamp=1.0, n=[0.0, 0.5, 1.0], alpha=[-1.0, 1.0], H=[[0.1, None], [0.2, 0.3], [None, None]]),
    GraspTaken(stamp=2.0, z=(0.41, 1.19), branch=BRANCH, H=0.32, distance_m=0.001),
    StitchOutcome(
        stamp=3.0,
        success=True,
        z=(0.41, 1.19),
        max_tracking_error_m=1e-4,
        max_orientation_error_rad=1e-3,
        joint_limit_hit=False,
    ),
    StitchOutcome(
        stamp=3.0,
        success=True,
        z=(0.41, 1.19),
        max_tracking_error_m=1e-4,
        max_orientation_error_rad=1e-3,
        joint_limit_hit=False,
        min_limit_margin=0.045,
        min_limit_margin_joint=5,
        peak_joint_speed_rad_s=6.99,
        peak_joint_speed_joint=4,
        trace=TRACE,
    ),
    AcceptGrasp(stamp=1.0),
    Gains(stamp=1.0, mass=(1.5,) * 6, stiffness=(100.0,) * 6, damping=(20.0,) * 6),
    GuidanceEnable(stamp=1.0, enabled=False),
    Scenario(stamp=1.0, name="paper-exp1"),
    NeedleNudge(stamp=1.0, translation_m=(0.001, 0.0, -0.002), rotation_rad=(0.0, 0.1, 0.0)),
    Reset(stamp=1.0),
    Config(service="guidance", values={"force_cap_N": 3.0, "enabled": True, "profile": "paper", "k": [1.0, 2.0]}),
    ConfigSet(values={"force_cap_N": 2.5}),
    ConfigError(reason="force_cap_N must be positive"),
    RunStitch(stamp=1.0, request_id="r-1", z=(0.3, 0.1)),
    RunStitch(stamp=1.0, request_id="r-2"),  # z defaults to z*
    StitchRefused(stamp=1.0, request_id="r-1", code="invalid_z", reason="z outside the grasp box"),
]
PREVIEW = StitchOutcome(
    **{
        **SAMPLES[6].model_dump(),
        "kind": "preview",
        "request_id": "r-1",
        "near_singular": True,
        "near_singular_joint": 1,
        "near_singular_speed_rad_s": 6.3,
        "near_singular_limit_rad_s": 3.14,
    }
)
SAMPLES.append(PREVIEW)


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_and_version(message: Payload) -> None:
    payload = encode(message)
    assert json.loads(payload)["v"] == 1
    assert decode(type(message), payload, key="k") == message


def with_change(message: Payload, **change: Any) -> bytes:
    data = json.loads(encode(message))
    data.update(change)
    return json.dumps(data).encode()


@pytest.mark.parametrize(
    ("payload", "why"),
    [
        (with_change(GUIDANCE, v=2), "v"),
        (with_change(GUIDANCE, colour="red"), "Extra inputs"),
        (encode(GUIDANCE).replace(b'"distance_m":0.012', b'"distance_m":NaN'), "finite"),
        (encode(GUIDANCE).replace(b'"distance_m":0.012', b'"distance_m":Infinity'), "finite"),
        (encode(GUIDANCE).replace(b'"distance_m":0.012', b'"distance_m":1e999'), "finite"),
        (with_change(GUIDANCE, enabled="true"), "enabled"),
        (with_change(GUIDANCE, enabled=1), "enabled"),
        (with_change(GUIDANCE, seq="42"), "seq"),
        (with_change(GUIDANCE, wrench=[0, 0, 0]), "wrench"),
        (with_change(GUIDANCE, distance_m=-1.0), "distance_m"),
        (with_change(GUIDANCE, status="fine"), "status"),
        (encode(GUIDANCE)[:-5], "Invalid JSON"),
        (b"", "Invalid JSON"),
        (b"\xff\xfe\x00", "Invalid JSON"),
        (b"[1, 2, 3]", "<root>"),
    ],
)
def test_bad_guidance_state_is_rejected(payload: bytes, why: str) -> None:
    with pytest.raises(MessageRejected, match=why) as info:
        JsonCodec(GuidanceState).decode(payload, key="needleguide/guidance/state")
    assert info.value.key == "needleguide/guidance/state"


def test_oversized_is_rejected_before_parsing() -> None:
    payload = encode(GUIDANCE)
    with pytest.raises(MessageRejected, match="exceeds the limit"):
        JsonCodec(GuidanceState, max_bytes=len(payload) - 1).decode(payload, key="k")
    with pytest.raises(MessageRejected, match="exceeds the limit"):
        JsonCodec(GuidanceState).decode(b" " * (JsonCodec(GuidanceState).max_bytes + 1), key="k")


@pytest.mark.parametrize(
    "build",
    [
        lambda: Optimum(stamp=1.0, feasible=True),  # feasible without z*
        lambda: Optimum(stamp=1.0, feasible=False),  # infeasible without a reason
        lambda: Costmap(stamp=1.0, n=[0.0, 1.0], alpha=[0.0], H=[[0.1]]),  # wrong shape
        lambda: Gains(stamp=1.0, mass=(1.5,) * 6, stiffness=(100.0,) * 5 + (0.0,), damping=(20.0,) * 6),
        lambda: NeedleNudge(stamp=1.0, translation_m=(0.5, 0.0, 0.0), rotation_rad=(0.0, 0.0, 0.0)),
        lambda: NeedleNudge(stamp=1.0, translation_m=(0.0, 0.0, 0.0), rotation_rad=(4.0, 0.0, 0.0)),
        lambda: Scenario(stamp=1.0, name="../etc/passwd"),
        lambda: Config(service="nobody", values={}),  # type: ignore[arg-type]
        lambda: GuidanceState(**{**GUIDANCE.model_dump(), "wrench": (float("nan"),) * 6}),
        lambda: AcceptGrasp(stamp=-1.0),
        lambda: StitchTrace(**{**TRACE.model_dump(), "t_s": [0.0]}),  # one sample is no trace
        lambda: StitchTrace(**{**TRACE.model_dump(), "speed": TRACE.speed[:1]}),  # lengths differ
        lambda: StitchTrace(**{**TRACE.model_dump(), "t_s": [1.0, 0.0]}),  # time runs backwards
        lambda: StitchTrace(**{**TRACE.model_dump(), "upper": TRACE.lower}),  # empty ranges
        lambda: StitchTrace(**{**TRACE.model_dump(), "speed": [(0.0,) * 6, (-0.1,) + (0.0,) * 5]}),  # |qdot| < 0
        lambda: StitchOutcome(**{**SAMPLES[6].model_dump(), "min_limit_margin": 0.6}),  # beyond mid-range
        lambda: StitchOutcome(**{**SAMPLES[6].model_dump(), "peak_joint_speed_joint": 7}),  # no joint 7
        lambda: Optimum(**{**SAMPLES[1].model_dump(), "history": [{"z": (0.0, 0.0), "H": 1.0}] * 257}),
        lambda: StitchOutcome(**{**PREVIEW.model_dump(), "request_id": None}),  # a preview answers a request
        lambda: StitchOutcome(**{**SAMPLES[6].model_dump(), "request_id": "r-1"}),  # an accepted one does not
        lambda: StitchOutcome(**{**PREVIEW.model_dump(), "near_singular_joint": None}),  # flagged on no joint
        lambda: RunStitch(stamp=1.0, request_id="../x"),
        lambda: RunStitch(stamp=1.0, request_id="r", z=(float("nan"), 0.0)),
        lambda: StitchRefused(stamp=1.0, request_id="r", code="nope", reason="?"),  # type: ignore[arg-type]
    ],
)
def test_invalid_payloads_cannot_be_built(build) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError):  # pydantic.ValidationError is a ValueError
        build()


def test_an_outcome_and_an_optimum_from_an_older_sender_still_decode() -> None:
    """Recordings made before the optional figures existed read them as null / empty."""
    old_outcome = (
        b'{"v":1,"stamp":3.0,"success":true,"reason":null,"z":[0.4,1.2],"max_tracking_error_m":0.0001,'
        b'"max_orientation_error_rad":0.001,"joint_limit_hit":false}'
    )
    outcome = decode(StitchOutcome, old_outcome, key="needleguide/stitch/outcome")
    assert outcome.min_limit_margin is None and outcome.peak_joint_speed_rad_s is None and outcome.trace is None
    old_optimum = b'{"v":1,"stamp":1.0,"feasible":false,"reason":"no grasp"}'
    assert decode(Optimum, old_optimum, key="needleguide/optimiser/optimum").history == []


def test_command_table_covers_every_command_name() -> None:
    assert sorted(COMMAND_SCHEMAS) == sorted(COMMAND_NAMES)


@pytest.mark.parametrize("name", COMMAND_NAMES)
def test_command_codec_picks_the_schema_by_key(name: str) -> None:
    app = AppKeys()
    sample = next(m for m in SAMPLES if type(m) is COMMAND_SCHEMAS[name])  # type: ignore[index]
    assert CommandCodec().decode(encode(sample), key=app.command(name)) == sample  # type: ignore[arg-type]


def test_command_codec_refuses_a_payload_for_another_command_and_unknown_keys() -> None:
    app = AppKeys()
    with pytest.raises(MessageRejected, match="Gains"):
        CommandCodec().decode(encode(Reset(stamp=1.0)), key=app.command("gains"))
    with pytest.raises(MessageRejected, match="command name"):
        CommandCodec().decode(encode(Reset(stamp=1.0)), key="needleguide/command/self_destruct")


def test_json_schema_is_available_for_recording() -> None:
    schema = JsonCodec(GuidanceState).json_schema()
    assert {"stamp", "enabled", "fault", "wrench", "distance_m"} <= set(schema["properties"])
    assert JsonCodec(GuidanceState).type_name == "needleguide/GuidanceState/v1"
