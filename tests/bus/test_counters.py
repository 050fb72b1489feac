"""Counters: exact under concurrent use, and a rejection is logged without flooding the log."""

from __future__ import annotations

import logging
import threading

import pytest

from app.bus.counters import KeyCounts, MessageCounters


def test_counts_are_exact_across_threads() -> None:
    counters = MessageCounters(logger=logging.getLogger("test.silent"))
    logging.getLogger("test.silent").disabled = True

    def work() -> None:
        for _ in range(2000):
            counters.accept("a")
            counters.reject("b", "bad")

    threads = [threading.Thread(target=work) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert counters.get("a") == KeyCounts(accepted=16000)
    assert counters.get("b").rejected == 16000
    assert counters.total_rejected() == 16000
    assert set(counters.snapshot()) == {"a", "b"}


def test_rejections_are_logged_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    counters = MessageCounters(log_interval_s=1.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="app.bus"):
        counters.reject("MTMR/measured_js", "truncated")
        now[0] = 0.5
        counters.reject("MTMR/measured_js", "NaN in position")
        counters.reject("PSM1/measured_js", "oversized")  # another key logs at once
        now[0] = 1.6
        counters.reject("MTMR/measured_js", "wrong type")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3
    assert "truncated" in lines[0]
    assert "oversized" in lines[1]
    assert "wrong type" in lines[2] and "(1 more since the last report)" in lines[2]
    counts = counters.get("MTMR/measured_js")
    assert counts.rejected == 3
    assert counts.last_reason == "wrong type"


def test_handler_errors_are_counted_and_logged_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    counters = MessageCounters(clock=lambda: 0.0)
    with caplog.at_level(logging.ERROR, logger="app.bus"):
        for _ in range(1000):  # a service bug at 1 kHz must not write 1000 tracebacks a second
            counters.handler_error("k", RuntimeError("boom"))
    assert counters.get("k").handler_errors == 1000
    assert len(caplog.records) == 1
    assert "boom" in (counters.get("k").last_reason or "")
    assert caplog.records[0].exc_info is not None


def test_unknown_key_reads_zero() -> None:
    assert MessageCounters().get("nothing") == KeyCounts()
