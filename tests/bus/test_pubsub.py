"""Real Zenoh over TCP loopback: an embedded router, two clients, typed pub/sub that counts what it refuses."""

from __future__ import annotations

import statistics
import time

import numpy as np
import zenoh

from app.bus.cdr import JOINT_STATE, WRENCH_STAMPED
from app.bus.counters import MessageCounters
from app.bus.keys import AppKeys, RobotKeys
from app.bus.messages import JointStateMsg, Stamp, WrenchMsg
from app.bus.schemas import CommandCodec, GuidanceEnable, Payload, Reset, encode
from app.bus.session import EVENT, SERVO, Received, declare_latest, declare_publisher, declare_subscriber
from app.bus.watchdog import FreshnessMonitor
from tests.bus.conftest import EVENT_TIMEOUT_S, Collector

KEYS = RobotKeys(prefix="dvrk")
NAMES = tuple(f"joint_{i}" for i in range(7))


def joint_state(i: int) -> JointStateMsg:
    return JointStateMsg(stamp=Stamp.from_ns(i), name=NAMES, position=np.full(7, 0.001 * i))


def test_joint_state_crosses_the_router(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    received: Collector[Received[JointStateMsg]] = Collector()
    counters = MessageCounters()
    with declare_subscriber(client_b, KEYS.mtm_measured_js, JOINT_STATE, received, counters=counters):
        publisher = declare_publisher(client_a, KEYS.mtm_measured_js, JOINT_STATE)
        assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        publisher.put(joint_state(5))
        assert received.wait_for(1)
        publisher.close()
    got = received.items[0]
    assert got.key == "dvrk/MTMR/measured_js"
    assert got.message.name == NAMES
    np.testing.assert_array_equal(got.message.position, np.full(7, 0.005))
    assert counters.get(got.key).accepted == 1


def test_bad_payloads_are_counted_and_the_subscriber_keeps_running(
    client_a: zenoh.Session, client_b: zenoh.Session
) -> None:
    received: Collector[Received[WrenchMsg]] = Collector()
    counters = MessageCounters()
    key = KEYS.mtm_body_servo_cf
    declare_subscriber(client_b, key, WRENCH_STAMPED.with_max_bytes(1024), received, counters=counters)
    publisher = declare_publisher(client_a, key, WRENCH_STAMPED, qos=SERVO)
    assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
    good = WRENCH_STAMPED.encode(WrenchMsg.from_vector([1, 2, 3, 0, 0, 0], stamp=Stamp(1, 0)))
    nan = good[:-8] + np.float64(np.nan).tobytes()  # torque z = NaN
    for bad in (b"", good[:-5], nan, good + b"\x00" * 2000, b'{"v": 1}', JOINT_STATE.encode(joint_state(1))):
        publisher.put_bytes(bad)
    publisher.put_bytes(good)
    assert received.wait_for(1)  # samples on one key arrive in order: every bad one was handled before
    counts = counters.get(key)
    assert (counts.accepted, counts.rejected) == (1, 6)
    np.testing.assert_array_equal(received.items[0].message.force, [1, 2, 3])


def test_a_raising_handler_is_counted_and_later_messages_still_arrive(
    client_a: zenoh.Session, client_b: zenoh.Session
) -> None:
    received: Collector[Received[JointStateMsg]] = Collector()

    def handler(message: Received[JointStateMsg]) -> None:
        received(message)
        if len(received.items) == 1:
            raise RuntimeError("service bug")

    counters = MessageCounters()
    declare_subscriber(client_b, KEYS.psm_measured_js, JOINT_STATE, handler, counters=counters)
    publisher = declare_publisher(client_a, KEYS.psm_measured_js, JOINT_STATE)
    assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
    publisher.put(joint_state(1))
    publisher.put(joint_state(2))
    assert received.wait_for(2)
    assert counters.get(KEYS.psm_measured_js).handler_errors == 1


def test_commands_on_one_wildcard_subscription(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    app = AppKeys()
    received: Collector[Received[Payload]] = Collector()
    counters = MessageCounters()
    declare_subscriber(client_b, app.commands_all, CommandCodec(app), received, counters=counters)
    enable = declare_publisher(client_a, app.command("guidance_enable"), CommandCodec(app), qos=EVENT)
    reset = declare_publisher(client_a, app.command("reset"), CommandCodec(app), qos=EVENT)
    assert enable.wait_for_subscribers(EVENT_TIMEOUT_S) and reset.wait_for_subscribers(EVENT_TIMEOUT_S)
    enable.put(GuidanceEnable(stamp=1.0, enabled=True))
    reset.put_bytes(encode(GuidanceEnable(stamp=1.0, enabled=True)))  # wrong schema for this key
    reset.put(Reset(stamp=2.0))
    assert received.wait_for(2)
    assert [type(r.message) for r in received.items] == [GuidanceEnable, Reset]
    assert counters.get(app.command("reset")).rejected == 1


def test_latest_feeds_the_freshness_monitor(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    monitor = FreshnessMonitor(1000.0)
    latest = declare_latest(client_b, KEYS.mtm_measured_js, JOINT_STATE, counters=MessageCounters(), monitor=monitor)
    assert latest.get() is None and monitor.is_stale()
    publisher = declare_publisher(client_a, KEYS.mtm_measured_js, JOINT_STATE)
    assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
    publisher.put(joint_state(3))
    got = latest.wait(EVENT_TIMEOUT_S)
    assert got is not None and got.message.stamp == Stamp.from_ns(3)
    assert not monitor.is_stale(got.arrival_s + 0.0029)
    assert monitor.is_stale(got.arrival_s + 0.0031)
    latest.close()


def test_one_kilohertz_stream_loses_nothing(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    """1000 JointStates paced at 1 kHz: all arrive, in order; the latency is printed (-s) for the report."""
    count, period_s = 1000, 0.001
    sent_at: dict[int, float] = {}
    latencies: list[float] = []  # in arrival order, which is send order (asserted below)

    def on_message(received: Received[JointStateMsg]) -> None:
        latencies.append(received.arrival_s - sent_at[received.message.stamp.to_ns()])
        collector(received.message.stamp.to_ns())

    collector: Collector[int] = Collector()
    counters = MessageCounters()
    declare_subscriber(client_b, KEYS.mtm_measured_js, JOINT_STATE, on_message, counters=counters)
    publisher = declare_publisher(client_a, KEYS.mtm_measured_js, JOINT_STATE)
    assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
    messages = [joint_state(i) for i in range(count)]
    start = time.monotonic()
    for i, message in enumerate(messages):
        # Pace like a 1 kHz control loop: sleep to the next deadline (a busy-wait would hold the GIL and
        # starve zenoh's callback threads in this one process, which is not what separate services see).
        time.sleep(max(0.0, start + i * period_s - time.monotonic()))
        sent_at[i] = time.monotonic()
        publisher.put(message)
    arrived = collector.wait_for(count, timeout_s=10.0)
    missing = sorted(set(range(count)) - set(collector.items))
    assert arrived, f"{len(missing)} lost, first {missing[:10]}; counters {counters.snapshot()}"
    assert collector.items == list(range(count))
    ordered = sorted(latencies)
    p50, p99 = statistics.median(ordered), ordered[int(0.99 * count) - 1]
    print(
        f"\n1 kHz JointState one-way latency (same process): p50 {p50 * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us, "
        f"first sample {latencies[0] * 1e3:.1f} ms, max after it {max(latencies[1:]) * 1e6:.0f} us"
    )
