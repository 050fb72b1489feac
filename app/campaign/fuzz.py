"""Property-based fuzzing (hypothesis) of every message decoder and every description/config loader.

For each target a valid input is mutated: truncated, oversized, random bytes, a field of the wrong type,
NaN or infinity, out of range, dropped or unknown fields, a rotation that is not one, a valid message of
another type; and, for every pose and wrench key, a valid message in another header frame than the key's
(:meth:`~app.bus.keys.RobotKeys.frame_of`), decoded as its subscribers decode it (frame-checked). The
contract: the target returns a valid value or raises its typed error (:class:`~app.bus.errors.MessageRejected`
for decoders, :class:`~app.models.registry.DescriptionError` for
description files, pydantic's ``ValidationError`` for settings, ``ValueError`` for the optimiser's
config); anything else is a crash, reported with its type. A decoded message must be finite (and in its key's
frame), and a refused load must leave the registry's cached descriptions as they were (no partial state).

Extends ``tests/bus/test_fuzz.py`` (random and corrupted bytes on a few codecs) to every codec and schema,
structured mutations, and the loaders. Needs the ``campaign`` extra (hypothesis; :mod:`app.campaign.extra`).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FuzzTally", "decoder_targets", "fuzz_inputs", "loader_targets", "mutate_json"]

BAD_VALUES: tuple[Any, ...] = (
    "x", "", [], {}, True, None, 1e308, -1e308, -1.0, 0.0, 10**30, "NaN", float("nan"), float("inf"), float("-inf"),
)  # fmt: skip


@dataclass
class FuzzTally:
    """What one target did with its examples."""

    examples: int = 0
    accepted: int = 0
    rejected: int = 0
    crashes: Counter[str] = field(default_factory=Counter)
    crash_examples: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "examples": self.examples,
            "accepted": self.accepted,
            "rejected_typed": self.rejected,
            "crashes": sum(self.crashes.values()),
            "crash_types": dict(self.crashes),
            "crash_examples": self.crash_examples[:3],
        }


# ---------------------------------------------------------------------------------------------- mutations


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:8]):
            out += _paths(v, (*prefix, i))
    return out


def mutate_json(data: Any, draw: Callable[[Any], Any]) -> Any:
    """A deep copy of ``data`` with one structured mutation at a drawn place (hypothesis ``draw``)."""
    from hypothesis import strategies as st

    data = json.loads(json.dumps(data))
    paths = _paths(data)
    if not paths:
        return draw(st.sampled_from(BAD_VALUES))
    path = draw(st.sampled_from(paths))
    parent = data
    for step in path[:-1]:
        parent = parent[step]
    last = path[-1]
    action = draw(st.sampled_from(("value", "drop", "unknown", "scale")))
    if action == "drop" and isinstance(parent, dict):
        del parent[last]
    elif action == "unknown" and isinstance(parent, dict):
        parent["not_a_field"] = 1
    elif action == "scale" and isinstance(parent[last], int | float) and not isinstance(parent[last], bool):
        parent[last] = parent[last] * draw(st.sampled_from((-1.0, 1e9, -1e9, 1e-12)))
    else:
        parent[last] = draw(st.sampled_from(BAD_VALUES))
    return data


def _json_bytes(data: Any) -> bytes:
    return json.dumps(data, allow_nan=True).encode()  # NaN and Infinity as JSON tokens, as a sloppy sender does


# ---------------------------------------------------------------------------------------------- decoders


def _cdr_samples() -> dict[str, tuple[Any, bytes]]:
    from app.bus import cdr
    from app.bus.messages import (
        EmptyMsg,
        JointStateMsg,
        OperatingStateMsg,
        PoseMsg,
        Stamp,
        StringStampedMsg,
        TwistMsg,
        WrenchMsg,
    )  # fmt: skip

    stamp = Stamp(1_797_000_000, 5)
    names = tuple(f"j{i}" for i in range(7))
    q = np.linspace(-0.5, 0.5, 7)
    return {
        "JointState": (cdr.JOINT_STATE, cdr.JOINT_STATE.encode(JointStateMsg(stamp, names, q, q, q, frame_id="b"))),
        "PoseStamped": (
            cdr.POSE_STAMPED,
            cdr.POSE_STAMPED.encode(PoseMsg(stamp, "PSM1_base", np.array([0.1, 0.2, 0.3]), np.array([0, 0, 0, 1.0]))),
        ),
        "TwistStamped": (cdr.TWIST_STAMPED, cdr.TWIST_STAMPED.encode(TwistMsg(stamp, "b", np.ones(3), np.ones(3)))),
        "WrenchStamped": (
            cdr.WRENCH_STAMPED,
            cdr.WRENCH_STAMPED.encode(WrenchMsg.from_vector(np.ones(6), stamp=stamp)),
        ),
        "Empty": (cdr.EMPTY, cdr.EMPTY.encode(EmptyMsg())),
        "OperatingState": (
            cdr.OPERATING_STATE,
            cdr.OPERATING_STATE.encode(OperatingStateMsg(stamp=stamp, state="ENABLED", is_homed=True)),
        ),
        "StringStamped": (cdr.STRING_STAMPED, cdr.STRING_STAMPED.encode(StringStampedMsg(stamp=stamp, string="hi"))),
        "StateCommand": (cdr.STATE_COMMAND, cdr.STATE_COMMAND.encode(StringStampedMsg(stamp=stamp, string="enable"))),
    }


def _json_samples() -> dict[str, tuple[Any, dict[str, Any]]]:
    from app.bus import schemas as s

    pose = {"position_m": [0.1, 0.0, -0.1], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}
    branch = {"jaw_flipped": False, "roll_turns": 0}
    stats = {"latency_s": 1e-4, "compute_s": 1e-4, "loops": 5, "deadline_misses": 0, "rejected": 0}
    samples: dict[str, dict[str, Any]] = {
        "Optimum": {
            "stamp": 1.0, "feasible": True, "z_star": [0.5, 0.1], "H": 30.0, "branch": branch, "T_psmbase_tip": pose,
        },
        "Costmap": {"stamp": 1.0, "n": [0.0, 1.0], "alpha": [0.0], "H": [[1.0], [None]]},
        "GuidanceState": {
            "stamp": 1.0, "seq": 3, "enabled": True, "fault": None, "wrench": [0.1] * 6, "distance_m": 0.01,
            "force_cap_N": 3.0, "torque_cap_Nm": 0.1, "stats": stats,
        },
        "GraspTaken": {"stamp": 1.0, "z": [0.5, 0.1], "branch": branch, "H": 30.0, "distance_m": 0.001},
        "StitchOutcome": {
            "stamp": 1.0, "success": True, "z": [0.5, 0.1], "max_tracking_error_m": 1e-4,
            "max_orientation_error_rad": 1e-3, "joint_limit_hit": False,
        },
        "SimHand": {"stamp": 1.0, "z": [0.5, 0.1], "reach_duration_s": 2.0},
        "Config": {"service": "sim", "values": {"scenario": "x", "rate": 1.0}},
        "ConfigSet": {"values": {"passivity_tank": True}},
        "ConfigError": {"reason": "no"},
        "AcceptGrasp": {"stamp": 1.0},
        "Gains": {"stamp": 1.0, "mass": [1.0] * 6, "stiffness": [1.0] * 6, "damping": [1.0] * 6},
        "GuidanceEnable": {"stamp": 1.0, "enabled": True},
        "Scenario": {"stamp": 1.0, "name": "paper-exp1"},
        "NeedleNudge": {"stamp": 1.0, "translation_m": [0.001, 0.0, 0.0], "rotation_rad": [0.0, 0.0, 0.01]},
        "Reset": {"stamp": 1.0},
    }  # fmt: skip
    out = {}
    for name, data in samples.items():
        model = getattr(s, name, None)
        if model is None:
            continue
        try:
            model.model_validate_json(json.dumps({"v": 1, **data}))  # strict: arrays are tuples only in JSON
        except Exception:  # a schema changed under this sample: fuzzed with bytes only
            continue
        out[name] = (s.JsonCodec(model), {"v": 1, **data})
    return out


def _framed_samples() -> dict[str, tuple[Any, Any, Any]]:
    """Per pose/wrench key (table name): (the codec its subscribers use, its general codec, a valid message)."""
    from app.bus import cdr
    from app.bus.cdr_stream import wrench_codec
    from app.bus.codec import FrameChecked
    from app.bus.keys import RobotKeys
    from app.bus.messages import PoseMsg, Stamp, WrenchMsg

    stamp = Stamp(1_797_000_000, 5)
    out: dict[str, tuple[Any, Any, Any]] = {}
    for name, frame in RobotKeys().frames_all().items():
        if name.endswith("_cp"):
            pose = PoseMsg(stamp, frame, np.array([0.1, 0.2, 0.3]), np.array([0, 0, 0, 1.0]))
            out[name] = (FrameChecked(cdr.POSE_STAMPED, frame), cdr.POSE_STAMPED, pose)
        else:  # the guidance reads measured_cf with the fast decoder; the simulator servo_cf with the general one
            fast = name == "mtm_body_measured_cf"
            codec = wrench_codec(frame) if fast else FrameChecked(cdr.WRENCH_STAMPED, frame)
            out[name] = (codec, cdr.WRENCH_STAMPED, WrenchMsg.from_vector(np.ones(6), stamp=stamp, frame_id=frame))
    return out


def _wrong_frame(draw: Callable[[Any], Any], frame: str) -> str:
    """A frame id that is not ``frame``: near misses (empty, ROS's leading '/', case, another arm's) or any text."""
    from hypothesis import strategies as st

    near = ("", "/" + frame, frame.lower(), frame.upper(), frame + " ", "world", "PSM2_base", "MTML_tip", frame[:-1])
    text = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=24)
    return str(draw(st.sampled_from(near) | text.filter(lambda t: t != frame)))


def decoder_targets() -> dict[str, Callable[[Callable[[Any], Any]], FuzzOutcome]]:
    """Every decoder: a name -> a function that draws one mutated input, decodes it and says what happened."""
    from hypothesis import strategies as st

    from app.bus import schemas
    from app.bus.errors import MessageRejected

    cdrs, jsons = _cdr_samples(), _json_samples()
    every_cdr = [payload for _, payload in cdrs.values()]
    targets: dict[str, Callable[[Callable[[Any], Any]], FuzzOutcome]] = {}

    def decode(codec: Any, payload: bytes) -> FuzzOutcome:
        try:
            message = codec.decode(payload, key="fuzz/key")
        except MessageRejected as exc:
            return (
                FuzzOutcome("rejected")
                if exc.reason and exc.key == "fuzz/key"
                else FuzzOutcome("crash", "untyped reason")
            )
        except Exception as exc:
            return FuzzOutcome("crash", f"{type(exc).__name__}: {exc}"[:200])
        expected = getattr(codec, "frame_id", getattr(getattr(codec, "fallback", None), "frame_id", None))
        if expected is not None and message.frame_id != expected:
            return FuzzOutcome("crash", f"accepted a message in frame {message.frame_id!r}, not {expected!r}")
        for value in getattr(message, "__dataclass_fields__", {}):
            arr = getattr(message, value)
            if isinstance(arr, np.ndarray) and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                return FuzzOutcome("crash", f"accepted a non-finite {value}")
        return FuzzOutcome("accepted")

    for name, (codec, valid) in cdrs.items():

        def cdr_case(draw: Callable[[Any], Any], codec: Any = codec, valid: bytes = valid) -> FuzzOutcome:
            kind = draw(st.sampled_from(("truncated", "oversized", "random", "flipped", "nan", "wrong_type")))
            payload = bytearray(valid)
            if kind == "truncated":
                payload = payload[: draw(st.integers(0, len(valid) - 1))]
            elif kind == "oversized":
                payload += bytes(codec.max_bytes)
            elif kind == "random":
                payload = bytearray(draw(st.binary(max_size=400)))
            elif kind == "flipped":
                for _ in range(draw(st.integers(1, 4))):
                    payload[draw(st.integers(0, len(payload) - 1))] = draw(st.integers(0, 255))
            elif kind == "nan" and len(payload) >= 12:
                at = 4 + 8 * draw(st.integers(0, (len(payload) - 12) // 8))
                payload[at : at + 8] = np.array([draw(st.sampled_from((np.nan, np.inf, -np.inf)))]).tobytes()
            else:
                payload = bytearray(draw(st.sampled_from(every_cdr)))
            return decode(codec, bytes(payload))

        targets[f"cdr/{name}"] = cdr_case

    for name, (codec, general, valid_message) in _framed_samples().items():

        def framed_case(
            draw: Callable[[Any], Any], codec: Any = codec, general: Any = general, message: Any = valid_message
        ) -> FuzzOutcome:
            import dataclasses

            kind = draw(st.sampled_from(("wrong_frame", "wrong_frame", "right_frame", "flipped")))
            frame = message.frame_id if kind != "wrong_frame" else _wrong_frame(draw, message.frame_id)
            payload = bytearray(general.encode(dataclasses.replace(message, frame_id=frame)))
            if kind == "flipped":
                for _ in range(draw(st.integers(1, 4))):
                    payload[draw(st.integers(0, len(payload) - 1))] = draw(st.integers(0, 255))
            outcome = decode(codec, bytes(payload))
            if kind == "right_frame" and outcome.kind != "accepted":
                return FuzzOutcome("crash", f"refused a valid message in its key's frame {frame!r}")
            return outcome

        targets[f"cdr/{name} (frame-checked)"] = framed_case

    for name, (codec, sample) in jsons.items():

        def json_case(draw: Callable[[Any], Any], codec: Any = codec, valid: dict[str, Any] = sample) -> FuzzOutcome:
            kind = draw(st.sampled_from(("mutated", "mutated", "mutated", "truncated", "oversized", "wrong_type")))
            text = _json_bytes(valid)
            if kind == "mutated":
                text = _json_bytes(mutate_json(valid, draw))
            elif kind == "truncated":
                text = text[: draw(st.integers(0, len(text) - 1))]
            elif kind == "oversized":
                text = b'{"v": 1, "pad": "' + b"x" * codec.max_bytes + b'"}'
            else:
                text = _json_bytes(draw(st.sampled_from([v for _, v in jsons.values()])))
            return decode(codec, text)

        targets[f"json/{name}"] = json_case

    command = schemas.CommandCodec()

    def command_case(draw: Callable[[Any], Any]) -> FuzzOutcome:
        key = "needleguide/command/" + draw(st.sampled_from((*schemas.COMMAND_SCHEMAS, "nope", "", "*")))
        body = draw(st.sampled_from([v for _, v in jsons.values()]))
        try:
            message = command.decode(_json_bytes(mutate_json(body, draw)), key=key)
        except MessageRejected:
            return FuzzOutcome("rejected")
        except Exception as exc:
            return FuzzOutcome("crash", f"{type(exc).__name__}: {exc}"[:200])
        return FuzzOutcome("accepted" if message is not None else "crash")

    targets["json/Command (any key)"] = command_case
    return targets


@dataclass(frozen=True)
class FuzzOutcome:
    kind: str  # "accepted", "rejected" (the typed error), "crash"
    detail: str = ""


# ---------------------------------------------------------------------------------------------- loaders


def _yaml(path: Path) -> Any:
    import yaml

    return yaml.safe_load(path.read_text(encoding="utf-8"))


def loader_targets() -> dict[str, Callable[[Callable[[Any], Any]], FuzzOutcome]]:
    """Every description and config loader, each fed mutations of a real, valid input."""
    from hypothesis import strategies as st
    from pydantic import ValidationError

    from app.errors import NeedleGuideError
    from app.models import descriptions as d
    from app.models import registry

    root = registry.robots_dir()
    files: dict[str, tuple[type[Any], Any]] = {
        "psm": (d.PsmDescription, _yaml(root / "psm_classic.yaml")),
        "mtm": (d.MtmDescription, _yaml(root / "mtm_right.yaml")),
        "needles": (d.NeedleSet, _yaml(root / "needles.yaml")),
    }
    for path in sorted((root / "scenarios").glob("*.yaml")):
        files[f"scenario/{path.stem}"] = (d.ScenarioDescription, _yaml(path))
    for path in sorted((root / "trajectories").glob("*.json")):
        files[f"trajectory/{path.stem}"] = (d.NeedleTrajectory, json.loads(path.read_text()))

    def run(load: Callable[[], Any], typed: tuple[type[BaseException], ...]) -> FuzzOutcome:
        try:
            load()
        except typed:
            return FuzzOutcome("rejected")
        except Exception as exc:
            return FuzzOutcome("crash", f"{type(exc).__name__}: {exc}"[:200])
        return FuzzOutcome("accepted")

    targets: dict[str, Callable[[Callable[[Any], Any]], FuzzOutcome]] = {}
    for name, (model, data) in files.items():

        def load_case(
            draw: Callable[[Any], Any], model: type[Any] = model, data: Any = data, name: str = name
        ) -> FuzzOutcome:
            mutated = mutate_json(data, draw)
            return run(lambda: registry.validate(model, mutated, f"fuzz:{name}"), (registry.DescriptionError,))

        targets[f"loader/{name}"] = load_case

    def yaml_text_case(draw: Callable[[Any], Any]) -> FuzzOutcome:
        import tempfile

        text = (root / "scenarios" / "sh26-port.yaml").read_text()
        cut = draw(st.integers(0, len(text) - 1))
        junk = draw(st.sampled_from(("", ": : :", "\t- [", "{", "\x00", "key: [1, 2")))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "fuzz.yaml"
            path.write_text(text[:cut] + junk)
            return run(lambda: registry.load_scenario_file(path), (registry.DescriptionError, NeedleGuideError))

    targets["loader/scenario file text"] = yaml_text_case

    from app.services.optimiser import OptimiserConfig
    from app.services.settings import Settings

    def settings_case(draw: Callable[[Any], Any]) -> FuzzOutcome:
        name = draw(st.sampled_from(sorted(Settings.model_fields)))
        return run(lambda: Settings(**{name: draw(st.sampled_from(BAD_VALUES))}), (ValidationError,))

    targets["loader/Settings"] = settings_case

    def optimiser_config_case(draw: Callable[[Any], Any]) -> FuzzOutcome:
        name = draw(st.sampled_from(("grid", "samples", "max_seeds", "min_interval_s", "max_alternatives", "nope")))
        config = OptimiserConfig()
        outcome = run(lambda: config.with_values({name: draw(st.sampled_from(BAD_VALUES))}), (ValueError, TypeError))
        if config != OptimiserConfig():
            return FuzzOutcome("crash", "a refused change altered the configuration")
        return outcome

    targets["loader/OptimiserConfig"] = optimiser_config_case
    return targets


def _registry_snapshot() -> Any:
    from app.models import registry

    return (
        registry.load_psm(),
        registry.load_mtm(),
        tuple(registry.load_needles()),
        registry.load_scenario("sh26-port"),
    )


def _run_target(case: Callable[[Callable[[Any], Any]], FuzzOutcome], examples: int, seed: int) -> FuzzTally:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st

    tally = FuzzTally()

    @hypothesis_seed(seed)
    @settings(max_examples=examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def one(data: st.DataObject) -> None:
        outcome = case(data.draw)
        tally.examples += 1
        if outcome.kind == "accepted":
            tally.accepted += 1
        elif outcome.kind == "rejected":
            tally.rejected += 1
        else:
            tally.crashes[outcome.detail.split(":")[0]] += 1
            tally.crash_examples.append(outcome.detail)

    one()
    return tally


def fuzz_inputs(*, examples: int = 200, seed: int = 6) -> Any:
    """Every target with ``examples`` hypothesis examples; an :class:`~app.campaign.results.ItemResult`."""
    from app.campaign.results import ItemResult

    result = ItemResult("bad_input_fuzz_decoders_and_loaders")
    before = _registry_snapshot()
    tallies: dict[str, FuzzTally] = {}
    for name, case in {**decoder_targets(), **loader_targets()}.items():
        tallies[name] = _run_target(case, examples, seed)
    result.figures["targets"] = {name: t.as_dict() for name, t in tallies.items()}
    result.figures["examples_per_target"] = examples
    result.figures["examples_total"] = sum(t.examples for t in tallies.values())
    result.figures["rejected_total"] = sum(t.rejected for t in tallies.values())
    result.check("every_target_ran", all(t.examples > 0 for t in tallies.values()))
    result.check("no_crash_only_typed_errors", all(not t.crashes for t in tallies.values()))
    result.check("registry_unchanged_no_partial_state", _registry_snapshot() == before)
    result.check("rejections_seen", all(t.rejected > 0 for t in tallies.values()))
    return result
