"""Per-key counts of accepted and rejected messages, with the reason of each rejection logged.

A rejected message must never stop a service (Safety on the bus): the subscriber that met it logs why,
counts it here, and carries on. At 1 kHz a broken publisher could flood the log, so each key logs its
first rejection at once and then at most one line per ``log_interval_s``, saying how many it skipped.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["DEFAULT_LOG_INTERVAL_S", "KeyCounts", "MessageCounters"]

DEFAULT_LOG_INTERVAL_S = 1.0  # [s] at most one rejection line per key per second

_log = logging.getLogger("app.bus")


@dataclass(frozen=True, slots=True)
class KeyCounts:
    """What one key has seen so far."""

    accepted: int = 0
    rejected: int = 0
    handler_errors: int = 0  # accepted messages whose service callback raised
    last_reason: str | None = None


class _Entry:
    __slots__ = ("accepted", "handler_errors", "last_log_s", "last_reason", "rejected", "unlogged")

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected = 0
        self.handler_errors = 0
        self.last_reason: str | None = None
        self.last_log_s = -float("inf")
        self.unlogged = 0


class MessageCounters:
    """Thread-safe counters, shared by every subscriber of a service (zenoh calls back on its own threads)."""

    def __init__(
        self,
        *,
        logger: logging.Logger = _log,
        log_interval_s: float = DEFAULT_LOG_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Lock()
        self._entries: dict[str, _Entry] = {}
        self._logger = logger
        self._log_interval_s = log_interval_s
        self._clock = clock

    def _entry(self, key: str) -> _Entry:
        entry = self._entries.get(key)
        if entry is None:
            entry = self._entries[key] = _Entry()
        return entry

    def accept(self, key: str) -> None:
        with self._lock:
            self._entry(key).accepted += 1

    def _log_due(self, entry: _Entry, now: float) -> int | None:
        """Under the lock: None if this event stays unlogged, else how many were skipped since the last line."""
        if now - entry.last_log_s < self._log_interval_s:
            entry.unlogged += 1
            return None
        skipped, entry.unlogged, entry.last_log_s = entry.unlogged, 0, now
        return skipped

    @staticmethod
    def _suffix(skipped: int) -> str:
        return f" ({skipped} more since the last report)" if skipped else ""

    def reject(self, key: str, reason: str) -> None:
        """Count a rejected message on ``key`` and log ``reason`` (rate-limited per key)."""
        now = self._clock()
        with self._lock:
            entry = self._entry(key)
            entry.rejected += 1
            entry.last_reason = reason
            skipped = self._log_due(entry, now)
            total = entry.rejected
        if skipped is not None:
            self._logger.warning("rejected message on '%s' (#%d): %s%s", key, total, reason, self._suffix(skipped))

    def handler_error(self, key: str, error: BaseException) -> None:
        """Count a service callback that raised on an accepted message; log it with its traceback (rate-limited)."""
        now = self._clock()
        with self._lock:
            entry = self._entry(key)
            entry.handler_errors += 1
            entry.last_reason = f"handler raised {type(error).__name__}: {error}"
            skipped = self._log_due(entry, now)
        if skipped is not None:
            self._logger.error("handler for '%s' raised%s", key, self._suffix(skipped), exc_info=error)

    def get(self, key: str) -> KeyCounts:
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                return KeyCounts()
            return KeyCounts(entry.accepted, entry.rejected, entry.handler_errors, entry.last_reason)

    def snapshot(self) -> dict[str, KeyCounts]:
        """A consistent copy of every key's counts, e.g. for a service's status page."""
        with self._lock:
            keys = list(self._entries)
        return {key: self.get(key) for key in keys}

    def total_rejected(self) -> int:
        with self._lock:
            return sum(entry.rejected for entry in self._entries.values())
