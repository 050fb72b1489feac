"""Replay of a recording: every message of an MCAP file republished on its key with its original timing.

The file is checked before anything is sent: it must be a complete MCAP file (a summary and a chunk index,
which the recorder writes on a clean stop) whose every channel is a documented key with the encoding and
schema the recorder gives it. Payloads go out byte for byte as recorded, in log-time order; message ``i``
leaves ``(log_time[i] - log_time[0]) / speed`` after the first. All keys share one quality of service
(reliable, one priority): zenoh orders samples per priority, so the live presets would let a 1 kHz state
overtake a recorded event, and a replay has no loop to protect from blocking.
"""

from __future__ import annotations

import math
import struct
import threading
import time
import zlib
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, ClassVar

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Schema
from mcap.summary import Summary

from app.bus.keys import BusKeys
from app.services.recorder import (
    METADATA_NAME,
    ChannelSpec,
    InvalidRecording,
    RecordingError,
    UnknownChannel,
    keys_from_metadata,
    recorded_channels,
)

__all__ = ["Recording", "ReplayStats", "open_recording", "replay"]

_CORRUPT = (
    McapError,
    zlib.error,
    struct.error,
    EOFError,
    ValueError,
    KeyError,
    RuntimeError,
    OSError,
)  # what a bad file raises


@dataclass(frozen=True, slots=True)
class ReplayStats:
    messages: int  # published, over all loops
    loops: int  # complete passes through the file
    duration_s: float  # wall time of the replay
    per_key: Mapping[str, int]


class _Raw:
    """A pass-through codec so replayed bytes go out with their channel's zenoh encoding."""

    type_name: ClassVar[str] = "needleguide/replayed"

    def __init__(self, spec: ChannelSpec) -> None:
        self.encoding = spec.zenoh_encoding
        self.max_bytes = spec.max_bytes

    def encode(self, message: bytes) -> bytes:
        return message

    def decode(self, payload: bytes, *, key: str) -> bytes:
        return payload


class Recording:
    """An MCAP recording opened for replay: its channels checked against the key table it was made with."""

    def __init__(self, path: Path, stream: IO[bytes], reader: SeekingReader, summary: Summary, keys: BusKeys) -> None:
        self.path = path
        self.keys = keys
        self._stream = stream
        self._reader = reader
        self.summary = summary
        self.specs = _check_channels(path, summary, recorded_channels(keys))

    @property
    def topics(self) -> list[str]:
        return sorted(self.specs)

    @property
    def message_count(self) -> int:
        return self.summary.statistics.message_count if self.summary.statistics else 0

    def messages(self) -> Iterator[tuple[str, int, bytes]]:
        """``(key, log_time_ns, payload)`` in log-time order; a corrupt chunk raises :class:`InvalidRecording`."""
        try:
            for _schema, channel, message in self._reader.iter_messages(log_time_order=True):
                yield channel.topic, message.log_time, message.data
        except _CORRUPT as exc:
            raise InvalidRecording(self.path, f"corrupt data inside the file: {exc}") from exc

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def open_recording(path: Path | str, *, keys: BusKeys | None = None) -> Recording:
    """Open and check ``path``. ``keys``: the key table to check against (default: the file's own metadata).

    Raises :class:`InvalidRecording` for a missing, non-MCAP, truncated or unindexed file and
    :class:`UnknownChannel` for a channel that is not a documented key with the recorder's encoding.
    """
    path = Path(path)
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise InvalidRecording(path, f"cannot open: {exc.strerror or exc}") from exc
    try:
        reader, summary, file_keys = _read_summary(path, stream)
        return Recording(path, stream, reader, summary, keys or file_keys)
    except BaseException:
        stream.close()
        raise


def _read_summary(path: Path, stream: IO[bytes]) -> tuple[SeekingReader, Summary, BusKeys]:
    try:
        reader = SeekingReader(stream, validate_crcs=True)
    except _CORRUPT as exc:
        raise InvalidRecording(path, f"not an MCAP file ({exc})") from exc
    try:
        summary = reader.get_summary()
    except _CORRUPT as exc:
        raise InvalidRecording(
            path, f"truncated or not an MCAP recording: no valid footer and summary at its end ({exc})"
        ) from exc
    if summary is None or (
        summary.statistics is not None and summary.statistics.message_count and not summary.chunk_indexes
    ):
        raise InvalidRecording(path, "no summary or chunk index: it was not written by a recorder that stopped cleanly")
    try:
        metadata = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA_NAME), {})
    except _CORRUPT as exc:
        raise InvalidRecording(path, f"unreadable metadata: {exc}") from exc
    try:
        keys = keys_from_metadata(metadata)
    except ValueError as exc:  # a metadata record naming an impossible prefix or arm
        raise InvalidRecording(path, f"metadata '{METADATA_NAME}' is not a valid key table: {exc}") from exc
    return reader, summary, keys


def _check_channels(path: Path, summary: Summary, known: Mapping[str, ChannelSpec]) -> dict[str, ChannelSpec]:
    specs: dict[str, ChannelSpec] = {}
    for channel in summary.channels.values():
        spec = known.get(channel.topic)
        if spec is None:
            raise UnknownChannel(
                path, f"channel '{channel.topic}' is not a documented key (docs/bus.md); known keys: {', '.join(known)}"
            )
        schema = summary.schemas.get(channel.schema_id)
        _check_encoding(path, channel, schema, spec)
        specs[channel.topic] = spec
    return specs


def _check_encoding(path: Path, channel: Channel, schema: Schema | None, spec: ChannelSpec) -> None:
    found = (channel.message_encoding, schema.encoding if schema else None, schema.name if schema else None)
    wanted = (spec.message_encoding, spec.schema_encoding, spec.schema_name)
    if found != wanted:
        raise UnknownChannel(
            path,
            f"channel '{channel.topic}' has message encoding, schema encoding and schema {found}; "
            f"this key is recorded as {wanted}",
        )


# ------------------------------------------------------------------------------------------- replay


def replay(
    path: Path | str,
    *,
    connect: str,
    speed: float = 1.0,
    loop: bool = False,
    keys: BusKeys | None = None,
    stop: threading.Event | None = None,
    wait_for_subscribers_s: float = 0.0,
) -> ReplayStats:
    """Republish ``path`` on the bus at ``connect`` with its original timing divided by ``speed``.

    ``loop`` starts again from the first message after the last (until ``stop`` is set); ``keys`` is the key
    table to check the file against (default: the one the file records). ``wait_for_subscribers_s``: wait up to
    this long for each key to have a subscriber before the first message (0: send at once, as to a live UI).
    Raises :class:`InvalidRecording` / :class:`UnknownChannel` before sending anything if the file is refused.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise RecordingError(f"speed must be a positive finite factor (1 = real time), got {speed}")
    stop = stop or threading.Event()
    with open_recording(path, keys=keys) as recording:
        from app.bus.session import EVENT, declare_publisher, open_session

        with open_session(connect=connect) as session:
            publishers = {
                key: declare_publisher(session, key, _Raw(spec), qos=EVENT) for key, spec in recording.specs.items()
            }
            also: dict[str, str] = {}
            state, view = recording.keys.app.guidance_state, recording.keys.app.guidance_view
            if state in recording.specs and view not in recording.specs:
                # A file from before guidance/view: the displays read that key, so its states go there as well.
                publishers[view] = declare_publisher(session, view, _Raw(recording.specs[state]), qos=EVENT)
                also[state] = view
            try:
                for publisher in publishers.values():
                    publisher.wait_for_subscribers(wait_for_subscribers_s)
                return _play(recording, publishers, also, speed=speed, loop=loop, stop=stop)
            finally:
                for publisher in publishers.values():
                    publisher.close()


def _play(
    recording: Recording,
    publishers: Mapping[str, Any],
    also: Mapping[str, str],
    *,
    speed: float,
    loop: bool,
    stop: threading.Event,
) -> ReplayStats:
    """Each message at its time; one on a key of ``also`` goes to the key it names too (not counted)."""
    per_key: Counter[str] = Counter()
    loops = 0
    started = time.monotonic()
    while not stop.is_set():
        first_ns: int | None = None
        pass_start = time.monotonic()
        for key, log_ns, payload in recording.messages():
            first_ns = log_ns if first_ns is None else first_ns
            # Sleep to each message's deadline (an Event wait, so stop interrupts it); never busy-wait.
            delay = pass_start + (log_ns - first_ns) / 1e9 / speed - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
            publishers[key].put_bytes(payload)
            per_key[key] += 1
            if key in also:
                publishers[also[key]].put_bytes(payload)
        else:
            loops += 1
            if loop and first_ns is not None:
                continue
        break
    return ReplayStats(sum(per_key.values()), loops, time.monotonic() - started, dict(per_key))
