"""Recording the bus to MCAP and replaying it: real Zenoh routers on loopback, real files, no mocks."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from app.bus.cdr import CDR_LE_HEADER, EMPTY, JOINT_STATE, POSE_STAMPED, typestore
from app.bus.counters import MessageCounters
from app.bus.keys import ROBOT_KEY_TABLE, BusKeys
from app.bus.messages import EmptyMsg, JointStateMsg, PoseMsg, Stamp
from app.bus.schemas import GuidanceState, JsonCodec, encode
from app.bus.session import EVENT, declare_publisher, declare_subscriber, open_session, start_router, watch_alive
from app.services.recorder import InvalidRecording, Recorder, RecordingError, UnknownChannel, recorded_channels
from app.services.replay import open_recording, replay

KEYS = BusKeys()
JS_KEY = KEYS.robot.psm_measured_js
POSE_KEY = KEYS.robot.needle_measured_cp
HOLD_KEY = KEYS.robot.mtm_hold
STATE_KEY = KEYS.app.guidance_state
PERIODS = 30
PERIOD_S = 0.04  # [s] the recorded session spans about 1.2 s
TIMING_TOLERANCE_S = 0.2  # [s] replayed offsets against recorded ones, on a loaded 2-core machine
WAIT_S = 10.0


def _endpoint() -> str:
    from app.bus.session import free_tcp_port, tcp_endpoint

    return tcp_endpoint("127.0.0.1", free_tcp_port())


class _Raw:
    """Pass-through codec: the tests compare bytes, not decoded messages."""

    type_name: ClassVar[str] = "test/raw"
    max_bytes: ClassVar[int] = 1 << 20

    def __init__(self, encoding: str = "application/octet-stream") -> None:
        self.encoding = encoding

    def encode(self, message: bytes) -> bytes:
        return message

    def decode(self, payload: bytes, *, key: str) -> bytes:
        return payload


@dataclass(frozen=True)
class Sent:
    key: str
    payload: bytes
    stamp_ns: int
    sent_s: float = 0.0  # monotonic time of the put


def _session_messages(period: int, t0_ns: int) -> list[Sent]:
    """Period ``period`` of a made-up session: PSM joints and guidance state every period, the needle every other."""
    stamp = Stamp.from_ns(t0_ns + period * round(PERIOD_S * 1e9))
    q = np.array([0.1, -0.2, 0.12, 0.3, -0.4, 0.5]) + 0.01 * period
    out = [
        Sent(
            JS_KEY, JOINT_STATE.encode(JointStateMsg(stamp=stamp, name=tuple(f"j{i}" for i in range(6)), position=q)), 0
        ),
        Sent(
            STATE_KEY,
            encode(
                GuidanceState(
                    stamp=stamp.to_seconds(),
                    seq=period,
                    enabled=True,
                    fault=None,
                    wrench=(0.1 * period, 0.0, -0.5, 0.0, 0.01, 0.0),
                    distance_m=0.05 - 0.001 * period,
                    force_cap_N=3.0,
                    torque_cap_Nm=0.1,
                )
            ),
            0,
        ),
    ]
    if period % 2 == 0:
        pose = PoseMsg(
            stamp=stamp,
            frame_id="world",
            position=np.array([0.01 * period, 0.02, 0.1]),
            quaternion_xyzw=np.array([0.0, 0, 0, 1]),
        )
        out.append(Sent(POSE_KEY, POSE_STAMPED.encode(pose), 0))
    return [Sent(m.key, m.payload, stamp.to_ns()) for m in out]


@dataclass
class Recorded:
    path: Path
    sent: list[Sent]
    counters: MessageCounters


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Recorded]:
    endpoint = _endpoint()
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    counters = MessageCounters()
    sent: list[Sent] = []
    with (
        start_router(endpoint),
        open_session(connect=endpoint) as recorder_session,
        open_session(connect=endpoint) as publisher_session,
    ):
        recorder = Recorder(recorder_session, KEYS, path, counters=counters, flush_interval_s=0.3)
        with recorder:
            encodings = {JS_KEY: "application/cdr", POSE_KEY: "application/cdr", HOLD_KEY: "application/cdr"}
            publishers = {
                key: declare_publisher(publisher_session, key, _Raw(encodings.get(key, "application/json")), qos=EVENT)
                for key in (JS_KEY, POSE_KEY, HOLD_KEY, STATE_KEY, KEYS.robot.mtm_measured_js)
            }
            for publisher in publishers.values():
                assert publisher.wait_for_subscribers(WAIT_S), publisher.key
            # Refused, not recorded: a CDR payload without an encapsulation header.
            publishers[KEYS.robot.mtm_measured_js].put_bytes(b"\x07\x07garbage")
            t0_ns = time.time_ns()
            deadline = time.monotonic()
            for period in range(PERIODS):
                for message in _session_messages(period, t0_ns):
                    publishers[message.key].put_bytes(message.payload)
                    sent.append(dataclasses.replace(message, sent_s=time.monotonic()))
                    if period == 0:  # the first sample of a new route can arrive late: one at a time
                        assert recorder.wait_recorded(len(sent), WAIT_S)
                deadline += PERIOD_S
                time.sleep(max(0.0, deadline - time.monotonic()))
            hold = Sent(HOLD_KEY, EMPTY.encode(EmptyMsg()), 0)
            publishers[HOLD_KEY].put_bytes(hold.payload)
            sent.append(dataclasses.replace(hold, sent_s=time.monotonic()))
            assert recorder.wait_recorded(len(sent), WAIT_S), recorder.stats()
            for publisher in publishers.values():
                publisher.close()
        stats = recorder.stats()
    assert stats.recorded == len(sent) and stats.dropped == 0
    yield Recorded(path, sent, counters)


def _assert_same_stream(got: list[tuple[str, bytes]], want: list[tuple[str, bytes]], want_s: list[float]) -> None:
    """Same messages, each key's in the same order, and the global order kept up to reordering between keys.

    Zenoh keeps the order of one key's samples; samples of different keys sent close together may swap
    (seen here through a router, more so on a loaded machine), so across keys a message may only come before
    one that was sent (``want_s``) at most TIMING_TOLERANCE_S earlier."""
    assert len(got) == len(want)
    for key in {k for k, _p in want}:
        assert [p for k, p in got if k == key] == [p for k, p in want if k == key], key
    time_of = {message: t for message, t in zip(want, want_s, strict=True)}  # payloads are unique (stamps)
    times = [time_of[message] for message in got]
    swaps = [(i, b - a) for i, (a, b) in enumerate(itertools.pairwise(times)) if b < a - TIMING_TOLERANCE_S]
    assert not swaps, swaps


def _read(path: Path) -> tuple[Any, list[tuple[Any, Any, Any]]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        return summary, list(reader.iter_messages(log_time_order=True))


def test_the_file_holds_every_message_byte_for_byte_with_ros2_and_json_schemas(recorded: Recorded) -> None:
    summary, messages = _read(recorded.path)
    assert summary is not None and summary.chunk_indexes  # indexed: readers can seek
    assert summary.statistics.message_count == len(recorded.sent)
    topics = {channel.topic: channel for channel in summary.channels.values()}
    assert set(topics) == {JS_KEY, POSE_KEY, HOLD_KEY, STATE_KEY}

    def schema_of(key: str) -> Any:
        return summary.schemas[topics[key].schema_id]

    for key, ros_type in ((JS_KEY, "sensor_msgs/msg/JointState"), (POSE_KEY, "geometry_msgs/msg/PoseStamped")):
        assert topics[key].message_encoding == "cdr"
        assert (schema_of(key).name, schema_of(key).encoding) == (ros_type, "ros2msg")
        assert schema_of(key).data.decode() == typestore().generate_msgdef(ros_type, ros_version=2)[0]
        assert schema_of(key).data.decode().splitlines()[0] == "std_msgs/Header header"
    assert topics[STATE_KEY].message_encoding == "json"
    assert (schema_of(STATE_KEY).name, schema_of(STATE_KEY).encoding) == ("needleguide/GuidanceState/v1", "jsonschema")

    _assert_same_stream(
        [(c.topic, m.data) for _s, c, m in messages],
        [(s.key, s.payload) for s in recorded.sent],
        [s.sent_s for s in recorded.sent],
    )
    assert all(m.data[:4] == CDR_LE_HEADER for _s, c, m in messages if c.message_encoding == "cdr")
    log_times = [m.log_time for _s, _c, m in messages]
    assert log_times == sorted(log_times)
    assert abs(log_times[0] - recorded.sent[0].stamp_ns) < 1e9  # arrival time in UNIX ns, not monotonic
    sent_by_payload = {sent.payload: sent for sent in recorded.sent}
    for _s, channel, message in messages:
        stamp_ns = sent_by_payload[message.data].stamp_ns or message.log_time  # Empty has no stamp: arrival
        exact = channel.message_encoding == "cdr"  # a JSON stamp is a float of seconds: about 0.2 µs
        assert message.publish_time == pytest.approx(stamp_ns, abs=0 if exact else 1_000)
    per_channel: dict[str, list[int]] = {}
    for _s, channel, message in messages:
        per_channel.setdefault(channel.topic, []).append(message.sequence)
    assert all(seq == list(range(len(seq))) for seq in per_channel.values())


def test_refused_payloads_are_counted_and_not_recorded(recorded: Recorded) -> None:
    counts = recorded.counters.snapshot()
    assert counts[KEYS.robot.mtm_measured_js].rejected == 1
    assert "not a CDR sample" in (counts[KEYS.robot.mtm_measured_js].last_reason or "")
    assert counts[JS_KEY].accepted == PERIODS


def test_recorded_payloads_decode_with_our_codecs_and_with_the_stored_schemas(recorded: Recorded) -> None:
    _summary, messages = _read(recorded.path)
    for schema, channel, message in messages:
        if channel.topic == JS_KEY:
            js = JOINT_STATE.decode(message.data, key=channel.topic)
            assert js.stamp.to_ns() == message.publish_time and len(js.position) == 6
        elif channel.topic == POSE_KEY:
            assert POSE_STAMPED.decode(message.data, key=channel.topic).frame_id == "world"
        elif channel.topic == STATE_KEY:
            state = JsonCodec(GuidanceState).decode(message.data, key=channel.topic)
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            assert round(state.stamp * 1e9) == pytest.approx(message.publish_time, abs=1e3)
    # What Foxglove does: decode CDR with nothing but the ros2msg text stored in the file.
    with recorded.path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(topics=[JS_KEY, POSE_KEY, HOLD_KEY]))
    first_js = next(d.decoded_message for d in decoded if d.channel.topic == JS_KEY)
    np.testing.assert_allclose(first_js.position, [0.1, -0.2, 0.12, 0.3, -0.4, 0.5], atol=1e-12)
    assert first_js.name == [f"j{i}" for i in range(6)]
    last_pose = [d.decoded_message for d in decoded if d.channel.topic == POSE_KEY][-1]
    assert last_pose.pose.position.x == pytest.approx(0.01 * (PERIODS - 2)) and last_pose.header.frame_id == "world"
    assert sum(d.channel.topic == HOLD_KEY for d in decoded) == 1


def test_every_documented_key_has_a_channel_whose_schema_parses() -> None:
    channels = recorded_channels(KEYS)
    assert set(channels) == {KEYS.robot.key_of(e) for e in ROBOT_KEY_TABLE} | set(KEYS.app.all().values())
    for entry in ROBOT_KEY_TABLE:
        spec = channels[KEYS.robot.key_of(entry)]
        assert (spec.message_encoding, spec.schema_encoding, spec.schema_name) == ("cdr", "ros2msg", entry.ros_type)
        assert spec.stamped == (entry.ros_type != "std_msgs/msg/Empty")
    for key in KEYS.app.all().values():
        spec = channels[key]
        assert (spec.message_encoding, spec.schema_encoding) == ("json", "jsonschema")
        jsonschema.Draft202012Validator.check_schema(json.loads(spec.schema_data()))


class _Collector:
    def __init__(self, endpoint: str, keys: list[str], stop_after: int | None = None) -> None:
        self.received: list[tuple[str, bytes, float]] = []
        self.stop = threading.Event()
        self._stop_after = stop_after
        self._lock = threading.Condition()
        self.session = open_session(connect=endpoint)
        counters = MessageCounters()
        self.subscribers = [declare_subscriber(self.session, k, _Raw(), self._on, counters=counters) for k in keys]

    def _on(self, received: Any) -> None:
        with self._lock:
            self.received.append((received.key, received.message, received.arrival_s))
            if self._stop_after is not None and len(self.received) >= self._stop_after:
                self.stop.set()
            self._lock.notify_all()

    def wait_count(self, count: int) -> bool:
        with self._lock:
            return self._lock.wait_for(lambda: len(self.received) >= count, WAIT_S)

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.close()
        self.session.close()


def test_replay_republishes_every_message_in_order_with_the_recorded_timing(recorded: Recorded) -> None:
    endpoint, speed = _endpoint(), 2.0
    _summary, messages = _read(recorded.path)
    with start_router(endpoint):
        collector = _Collector(endpoint, [JS_KEY, POSE_KEY, HOLD_KEY, STATE_KEY])
        try:
            stats = replay(recorded.path, connect=endpoint, speed=speed, wait_for_subscribers_s=WAIT_S)
            assert collector.wait_count(len(messages))
        finally:
            collector.close()
    assert stats.messages == len(messages) and stats.loops == 1
    _assert_same_stream(
        [(k, p) for k, p, _t in collector.received],
        [(c.topic, m.data) for _s, c, m in messages],
        [m.log_time / 1e9 / speed for _s, _c, m in messages],
    )
    expected_s = np.array([(m.log_time - messages[0][2].log_time) / 1e9 / speed for _s, _c, m in messages])
    arrived_s = np.array([t for _k, _p, t in collector.received])
    lateness_s = (arrived_s - arrived_s[0]) - expected_s
    assert expected_s[-1] > 0.5  # the test is meaningful: a replay that ignored timing would be 0.5 s early
    assert np.max(np.abs(lateness_s)) < TIMING_TOLERANCE_S, lateness_s


def test_replay_of_a_file_without_the_view_shows_its_states_on_the_displays_key(recorded: Recorded) -> None:
    """This file (as every one made before ``guidance/view`` existed) has guidance states and no view channel:
    the dashboard and the front door read the view, so replay puts each state there as well."""
    endpoint = _endpoint()
    _summary, messages = _read(recorded.path)
    states = [m.data for _s, c, m in messages if c.topic == STATE_KEY]
    assert states and all(c.topic != KEYS.app.guidance_view for _s, c, _m in messages)
    with start_router(endpoint):
        collector = _Collector(endpoint, [KEYS.app.guidance_view])
        try:
            stats = replay(recorded.path, connect=endpoint, speed=4.0, wait_for_subscribers_s=WAIT_S)
            assert collector.wait_count(len(states))
        finally:
            collector.close()
    assert stats.messages == len(messages)  # the file's own messages; the copies are not counted
    assert [p for _k, p, _t in collector.received] == states


def test_replay_loops_until_stopped(recorded: Recorded) -> None:
    endpoint = _endpoint()
    _summary, messages = _read(recorded.path)
    n = len(messages)
    with start_router(endpoint):
        collector = _Collector(endpoint, [JS_KEY, POSE_KEY, HOLD_KEY, STATE_KEY], stop_after=2 * n + 5)
        try:
            stats = replay(
                recorded.path,
                connect=endpoint,
                speed=20.0,
                loop=True,
                stop=collector.stop,
                wait_for_subscribers_s=WAIT_S,
            )
        finally:
            collector.close()
    assert stats.loops >= 2
    for key in {c.topic for _s, c, _m in messages}:  # per key: samples of different keys may swap at the seam
        one_pass = [m.data for _s, c, m in messages if c.topic == key]
        got = [p for k, p, _t in collector.received if k == key]
        assert got[: 2 * len(one_pass)] == one_pass + one_pass, key


def test_garbage_truncated_and_foreign_files_are_refused(recorded: Recorded, tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an MCAP file at all" * 10)
    truncated = tmp_path / "truncated.mcap"
    data = recorded.path.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    for path, words in (
        (garbage, "not an MCAP file"),
        (truncated, "truncated"),
        (tmp_path / "missing.mcap", "cannot open"),
    ):
        with pytest.raises(InvalidRecording, match=words):
            replay(path, connect="tcp/127.0.0.1:1")  # refused before connecting anywhere

    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        for topic, encoding in ((JS_KEY, "cdr"), ("some/other/topic", "cdr")):
            writer.add_message(writer.register_channel(topic, encoding, schema), 1, CDR_LE_HEADER, 1)
        writer.finish()
    with pytest.raises(UnknownChannel, match="'some/other/topic' is not a documented key"):
        open_recording(foreign)

    wrong = tmp_path / "wrong-encoding.mcap"
    with wrong.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("sensor_msgs/msg/JointState", "jsonschema", b"{}")
        writer.add_message(writer.register_channel(JS_KEY, "json", schema), 1, b"{}", 1)
        writer.finish()
    with pytest.raises(UnknownChannel, match="recorded as"):
        open_recording(wrong)
    with pytest.raises(RecordingError, match="speed"):
        replay(recorded.path, connect="tcp/127.0.0.1:1", speed=0.0)


def test_the_record_command_closes_the_file_cleanly_on_sigterm(tmp_path: Path) -> None:
    endpoint, out = _endpoint(), tmp_path / "cli.mcap"
    alive = threading.Event()
    with start_router(endpoint), open_session(connect=endpoint) as session:
        watcher = watch_alive(
            session, KEYS.app, lambda service, up: alive.set() if service == "recorder" and up else None
        )
        command = [sys.executable, "-m", "app.cli", "record", "--connect", endpoint, "--out", str(out)]
        process = subprocess.Popen(
            command, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
        )
        try:
            assert alive.wait(30.0), "the recorder never declared its liveliness token"
            with declare_publisher(session, JS_KEY, _Raw("application/cdr"), qos=EVENT) as publisher:
                assert publisher.wait_for_subscribers(WAIT_S)
                payloads = [
                    JOINT_STATE.encode(JointStateMsg(stamp=Stamp.now(), name=("a",), position=np.array([float(i)])))
                    for i in range(5)
                ]
                for payload in payloads:
                    publisher.put_bytes(payload)
                # The recorder flushes a chunk within a second of writing: wait for it to reach the disk.
                deadline = time.monotonic() + WAIT_S
                size_before = out.stat().st_size if out.exists() else 0
                while (not out.exists() or out.stat().st_size <= size_before) and time.monotonic() < deadline:
                    time.sleep(0.05)
            process.send_signal(signal.SIGTERM)
            _out, err = process.communicate(timeout=20)
        finally:
            if process.poll() is None:
                process.kill()
            watcher.undeclare()
    assert process.returncode == 0, err
    _summary, messages = _read(out)
    assert [m.data for _s, _c, m in messages] == payloads
    assert "wrote" in err
