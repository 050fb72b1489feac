"""The recorder service: every documented key of the bus, written as it arrives to an MCAP file.

Robot keys become channels with message encoding ``cdr`` and a ``ros2msg`` schema (the ROS 2 message
definition of their type, from rosbags' type store, dependencies concatenated as rosbag2 writes them);
``needleguide/…`` keys become ``json`` channels with a ``jsonschema`` schema (the pydantic model's JSON
Schema). Foxglove and Lichtblick decode both. Payloads are stored byte for byte as received: CDR keeps its
4-byte encapsulation header, which is what the MCAP registry's ``cdr`` encoding means (an RTPS
SerializedPayload) and what rosbag2 stores. Log time is the arrival time, publish time the message's own
stamp (its header stamp, or the JSON ``stamp``), both UNIX nanoseconds. The header profile is left empty:
the ``ros2`` profile would require every channel to be CDR.

Zenoh's callback threads only check a payload and queue it; one writer thread owns the file. Memory stays
bounded (a full queue drops and counts, the current chunk is at most ``chunk_size``), the file is flushed
to a complete chunk every ``flush_interval_s``, and ``stop()`` drains the queue and writes the summary and
the chunk and message indexes so that readers can seek.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import queue
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, ClassVar, Final

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from app.bus.cdr import CDR_LE_HEADER, typestore
from app.bus.codec import DEFAULT_CDR_MAX_BYTES, DEFAULT_JSON_MAX_BYTES, check_size
from app.bus.counters import MessageCounters
from app.bus.errors import MessageRejected
from app.bus.keys import ROBOT_KEY_TABLE, AppKeys, BusKeys, RobotKeys
from app.bus.schemas import (
    COMMAND_MAX_BYTES,
    COMMAND_SCHEMAS,
    Costmap,
    GraspTaken,
    GuidanceState,
    JsonCodec,
    Optimum,
    Payload,
    SimHand,
    StitchOutcome,
    StitchRefused,
)
from app.errors import NeedleGuideError
from app.services.runtime import ServiceContext, run_service
from app.services.settings import Settings

__all__ = [
    "DEFAULT_RECORDINGS_DIR",
    "METADATA_NAME",
    "ChannelSpec",
    "InvalidRecording",
    "Recorder",
    "RecorderStats",
    "RecordingError",
    "UnknownChannel",
    "default_recording_path",
    "keys_from_metadata",
    "keys_metadata",
    "main",
    "record",
    "recorded_channels",
]

DEFAULT_RECORDINGS_DIR = Path("recordings")
METADATA_NAME = "needleguide"  # the MCAP metadata record that says which key table the file was made with
CHUNK_SIZE_B: Final = 1024 * 1024  # MCAP's default chunk: about 3 s of the whole 1 kHz bus
FLUSH_INTERVAL_S: Final = 1.0  # a crash loses at most this much
MAX_QUEUED: Final = 20_000  # messages between zenoh and the writer: 2 s of the 1 kHz streams, a few MB
_NS_PER_S: Final = 1_000_000_000
_STAMP = {b"\x00\x01": struct.Struct("<iI"), b"\x00\x00": struct.Struct(">iI")}  # CDR_LE, CDR_BE
_HEADER_TYPE = "std_msgs/msg/Header"


class RecordingError(NeedleGuideError):
    """Base of the errors of recording and replay."""


class InvalidRecording(RecordingError, ValueError):
    """A file is not a complete MCAP recording of this bus: says which file and what is wrong with it."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


class UnknownChannel(InvalidRecording):
    """A recording holds a channel that is not a documented key, or one whose encoding or schema differs."""


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    """How one key is stored: MCAP message and schema encodings, schema name and text, limits."""

    key: str
    message_encoding: str  # MCAP registry: "cdr" or "json"
    schema_name: str  # "sensor_msgs/msg/JointState" or "needleguide/GuidanceState/v1"
    schema_encoding: str  # "ros2msg" or "jsonschema"
    zenoh_encoding: str  # "application/cdr" or "application/json", as the live publishers declare it
    max_bytes: int
    stamped: bool  # CDR: the message starts with a std_msgs/Header (its stamp is the publish time)
    model: type[Payload] | None = None  # JSON: the payload model that validates it

    def schema_data(self) -> bytes:
        if self.model is not None:
            return json.dumps(JsonCodec(self.model).json_schema()).encode()
        text, _md5 = typestore().generate_msgdef(self.schema_name, ros_version=2)
        return text.encode()


_APP_MODELS: Mapping[str, type[Payload]] = {
    "optimiser_optimum": Optimum,
    "optimiser_costmap": Costmap,
    "guidance_state": GuidanceState,
    "guidance_view": GuidanceState,
    "grasp_taken": GraspTaken,
    "stitch_outcome": StitchOutcome,
    "stitch_refused": StitchRefused,
    "sim_hand": SimHand,
}


def _cdr_channel(key: str, ros_type: str) -> ChannelSpec:
    fields = typestore().fielddefs[ros_type][1]
    stamped = bool(fields) and fields[0][1][1] == _HEADER_TYPE
    return ChannelSpec(
        key, MessageEncoding.CDR, ros_type, SchemaEncoding.ROS2, "application/cdr", DEFAULT_CDR_MAX_BYTES, stamped
    )


def _json_channel(key: str, model: type[Payload], max_bytes: int) -> ChannelSpec:
    codec = JsonCodec(model, max_bytes)
    return ChannelSpec(
        key, MessageEncoding.JSON, codec.type_name, SchemaEncoding.JSONSchema, codec.encoding, max_bytes, False, model
    )


def recorded_channels(keys: BusKeys) -> dict[str, ChannelSpec]:
    """Every key the recorder stores, by concrete key: the robot table and the ``needleguide/`` payloads."""
    channels = {
        keys.robot.key_of(entry): _cdr_channel(keys.robot.key_of(entry), entry.ros_type) for entry in ROBOT_KEY_TABLE
    }
    for name, key in keys.app.all().items():
        if name.startswith("command_"):
            model, max_bytes = COMMAND_SCHEMAS[keys.app.command_name(key)], COMMAND_MAX_BYTES
        elif name in _APP_MODELS:
            model, max_bytes = _APP_MODELS[name], DEFAULT_JSON_MAX_BYTES
        else:
            raise RecordingError(f"application key '{key}' ({name}) has no payload model for recording")
        channels[key] = _json_channel(key, model, max_bytes)
    return channels


def keys_metadata(keys: BusKeys) -> dict[str, str]:
    """What the file's metadata record says about the key table (so replay knows the bridge prefix)."""
    r = keys.robot
    return {"robot_prefix": r.prefix, "psm": r.psm, "mtm": r.mtm, "needle": r.needle, "app_root": keys.app.root}


def keys_from_metadata(metadata: Mapping[str, str]) -> BusKeys:
    """Inverse of :func:`keys_metadata`; missing entries take the defaults."""
    d = RobotKeys()
    robot = RobotKeys(
        prefix=metadata.get("robot_prefix", d.prefix),
        psm=metadata.get("psm", d.psm),
        mtm=metadata.get("mtm", d.mtm),
        needle=metadata.get("needle", d.needle),
    )
    return BusKeys(robot, AppKeys(metadata.get("app_root", AppKeys().root)))


def default_recording_path(now: dt.datetime | None = None) -> Path:
    """``recordings/needleguide-YYYYmmdd-HHMMSS.mcap`` (local time)."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    return DEFAULT_RECORDINGS_DIR / f"needleguide-{stamp}.mcap"


# ------------------------------------------------------------------------------------------- capture


@dataclass(frozen=True, slots=True)
class _Captured:
    channel: ChannelSpec
    payload: bytes
    publish_ns: int | None  # the message's stamp, if it has a non-zero one


def _cdr_stamp_ns(channel: ChannelSpec, payload: bytes) -> int | None:
    layout = _STAMP.get(payload[:2])
    if layout is None or len(payload) < len(CDR_LE_HEADER) + (layout.size if channel.stamped else 1):
        raise MessageRejected(
            channel.key,
            f"not a CDR sample of {channel.schema_name}: header {payload[:4].hex(' ')!r}, {len(payload)} B "
            "(expected 00 01 00 00 or 00 00 00 00 and a body)",
        )
    if not channel.stamped:
        return None
    sec, nanosec = layout.unpack_from(payload, len(CDR_LE_HEADER))
    return sec * _NS_PER_S + nanosec if sec > 0 and nanosec < _NS_PER_S else None


class _CaptureCodec:
    """The decoder the recorder's subscribers use: checks a payload and keeps its bytes, never re-encodes.

    CDR gets a structural check (size, encapsulation header) and its header stamp read in place: a full
    rosbags deserialisation would cost about 50 µs a message at some 10 kHz of robot traffic. JSON is
    validated by its schema, which is cheap (pydantic-core), so the file holds only payloads replay may send.
    """

    type_name: ClassVar[str] = "needleguide/recorded"
    encoding: ClassVar[str] = "application/octet-stream"
    max_bytes: ClassVar[int] = DEFAULT_JSON_MAX_BYTES

    def __init__(self, channels: Mapping[str, ChannelSpec]) -> None:
        self._channels = channels

    def encode(self, message: _Captured) -> bytes:
        return message.payload

    def decode(self, payload: bytes, *, key: str) -> _Captured:
        channel = self._channels.get(key)
        if channel is None:
            raise MessageRejected(key, "not a documented key (docs/bus.md): no schema to record it with")
        check_size(key, payload, channel.max_bytes)
        if channel.model is None:
            return _Captured(channel, payload, _cdr_stamp_ns(channel, payload))
        message = JsonCodec(channel.model, channel.max_bytes).decode(payload, key=key)
        stamp_s = getattr(message, "stamp", 0.0)
        return _Captured(channel, payload, round(stamp_s * _NS_PER_S) if stamp_s > 0 else None)


# -------------------------------------------------------------------------------------------- writer


@dataclass(frozen=True, slots=True)
class RecorderStats:
    path: str
    recorded: int  # messages written
    dropped: int  # messages lost because the writer fell behind (queue full)
    rejected: int  # payloads refused (undocumented key, malformed, oversized)
    channels: int
    chunks_flushed: int


class Recorder:
    """Subscribes to every documented key on ``session`` and writes an MCAP file at ``path``.

    Use as a context manager, or ``start()`` and ``stop()``; ``stop()`` is idempotent and leaves a complete,
    indexed file. ``counters`` count accepted and rejected payloads per key, as every subscriber does.
    """

    def __init__(
        self,
        session: Any,
        keys: BusKeys,
        path: Path | str,
        *,
        counters: MessageCounters | None = None,
        chunk_size: int = CHUNK_SIZE_B,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        max_queued: int = MAX_QUEUED,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        if not (flush_interval_s > 0 and chunk_size > 0 and max_queued > 0):
            raise RecordingError("flush_interval_s, chunk_size and max_queued must be positive")
        self.path = Path(path)
        self.keys = keys
        self.counters = counters or MessageCounters()
        self.channels = recorded_channels(keys)
        self._session = session
        self._chunk_size = chunk_size
        self._flush_interval_s = flush_interval_s
        # Arrival times are on the monotonic clock; the file holds UNIX time, so map once with this offset.
        self._wall_minus_monotonic_ns = clock_ns() - time.monotonic_ns()
        self._queue: queue.Queue[tuple[_Captured, int] | None] = queue.Queue(maxsize=max_queued)
        self._subscribers: list[Any] = []
        self._thread: threading.Thread | None = None
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._lock = threading.Condition()
        self._recorded = 0
        self._dropped = 0
        self._chunks_flushed = 0
        self._failure: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> Recorder:
        from app.bus.session import declare_subscriber

        self.path.parent.mkdir(parents=True, exist_ok=True)
        stream = self.path.open("wb")
        # LZ4: about 4x smaller than raw CDR/JSON here at a fraction of zstd's CPU cost.
        writer = Writer(stream, chunk_size=self._chunk_size, compression=CompressionType.LZ4)
        writer.start(profile="", library="needleguide recorder")
        writer.add_metadata(METADATA_NAME, keys_metadata(self.keys))
        self._thread = threading.Thread(target=self._write_loop, args=(writer, stream), name="recorder", daemon=True)
        self._thread.start()
        codec = _CaptureCodec(self.channels)
        for key in self.channels:
            self._subscribers.append(
                declare_subscriber(self._session, key, codec, self._on_message, counters=self.counters)
            )
        return self

    def stop(self) -> RecorderStats:
        """Unsubscribe, write what is queued, the indexes and the summary, and close the file."""
        for subscriber in self._subscribers:
            subscriber.close()
        self._subscribers.clear()
        if self._thread is not None:
            self._queue.put(None)  # blocks while the queue is full: the writer is draining it
            self._thread.join()
            self._thread = None
        if self._failure is not None:
            raise RecordingError(f"writing {self.path} failed: {self._failure}") from self._failure
        return self.stats()

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ progress
    def stats(self) -> RecorderStats:
        rejected = sum(c.rejected for c in self.counters.snapshot().values())
        with self._lock:
            return RecorderStats(
                str(self.path), self._recorded, self._dropped, rejected, len(self._channel_ids), self._chunks_flushed
            )

    def wait_recorded(self, count: int, timeout_s: float) -> bool:
        """True once ``count`` messages have been written (to the current chunk); False after ``timeout_s``."""
        with self._lock:
            return self._lock.wait_for(lambda: self._recorded >= count, timeout_s)

    # ------------------------------------------------------------------ threads
    def _on_message(self, received: Any) -> None:  # zenoh's thread: never block it
        arrival_ns = round(received.arrival_s * _NS_PER_S) + self._wall_minus_monotonic_ns
        try:
            self._queue.put_nowait((received.message, arrival_ns))
        except queue.Full:
            with self._lock:
                self._dropped += 1

    def _write_loop(self, writer: Writer, stream: IO[bytes]) -> None:
        next_flush = time.monotonic() + self._flush_interval_s
        unflushed = False
        try:
            while True:
                try:
                    item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
                except queue.Empty:
                    pass  # the flush deadline came first
                else:
                    if item is None:
                        break
                    self._write(writer, *item)
                    unflushed = True
                if time.monotonic() >= next_flush:
                    if unflushed:  # a complete chunk on disk: a crash after this loses nothing before it
                        writer.flush()
                        unflushed = False
                        with self._lock:
                            self._chunks_flushed += 1
                    next_flush = time.monotonic() + self._flush_interval_s
            while True:  # stop() unsubscribed first: what is left is all there will be
                try:
                    rest = self._queue.get_nowait()
                except queue.Empty:
                    break
                if rest is not None:
                    self._write(writer, *rest)
            writer.finish()  # the last chunk, its message indexes, the chunk index and the summary
        except BaseException as exc:  # a full disk must not pass silently: stop() re-raises it
            self._failure = exc
        finally:
            stream.close()

    def _write(self, writer: Writer, captured: _Captured, log_ns: int) -> None:
        channel = captured.channel
        channel_id = self._channel_ids.get(channel.key)
        if channel_id is None:  # channels appear in the file when their first message does
            schema_id = writer.register_schema(channel.schema_name, channel.schema_encoding, channel.schema_data())
            channel_id = writer.register_channel(channel.key, channel.message_encoding, schema_id)
            self._channel_ids[channel.key] = channel_id
        sequence = self._sequence.get(channel.key, 0)
        self._sequence[channel.key] = (sequence + 1) % 2**32
        publish_ns = captured.publish_ns if captured.publish_ns is not None else log_ns
        writer.add_message(channel_id, log_ns, captured.payload, publish_ns, sequence)
        with self._lock:
            self._recorded += 1
            self._lock.notify_all()


# ------------------------------------------------------------------------------------------- service


def record(settings: Settings, *, out: Path | str | None = None, duration_s: float | None = None) -> int:
    """Run the recorder service until stopped (SIGINT/SIGTERM) or for ``duration_s``; the process exit code."""
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise RecordingError(f"duration must be a positive number of seconds, got {duration_s}")
    path = Path(out) if out is not None else (settings.recording_path or default_recording_path())

    def body(ctx: ServiceContext) -> None:
        recorder = Recorder(ctx.session, ctx.keys, path, counters=ctx.counters).start()
        ctx.log.info("recording to %s", path)
        try:
            ctx.stop.wait(duration_s)
        finally:
            stats = recorder.stop()
            ctx.log.info(
                "wrote %s: %d messages on %d channels (%d dropped, %d rejected)",
                path,
                stats.recorded,
                stats.channels,
                stats.dropped,
                stats.rejected,
            )

    return run_service("recorder", settings, body)


def main(settings: Settings) -> int:
    return record(settings)
