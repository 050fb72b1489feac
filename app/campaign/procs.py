"""Per-process figures from /proc (Linux): resident memory, open file descriptors, CPU time, TCP peers.

Read from outside the process, so a leak shows whatever the process believes about itself.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ProcessSample", "established_peers", "sample"]

_CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
# /proc/net/tcp connection states counted as a client still held by the server
_HELD = {"01": "ESTABLISHED", "08": "CLOSE_WAIT"}


@dataclass(frozen=True)
class ProcessSample:
    pid: int
    rss_bytes: int
    open_fds: int
    cpu_s: float
    threads: int


def sample(pid: int) -> ProcessSample | None:
    """RSS [B], open fds, user+system CPU [s] and threads of ``pid``; None if it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    rss_kb = int(fields.get("VmRSS", "0 kB").split()[0])
    threads = int(fields.get("Threads", "0").strip())
    return ProcessSample(pid, rss_kb * 1024, fds, (int(stat[11]) + int(stat[12])) / _CLOCK_TICKS, threads)


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    try:
        for name in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{name}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    except OSError:
        pass
    return inodes


def established_peers(pid: int, port: int) -> int:
    """TCP connections that ``pid`` holds on its local ``port`` (ESTABLISHED or CLOSE_WAIT): the clients a
    server still keeps, including ones that vanished without closing (CLOSE_WAIT until it notices)."""
    inodes = _socket_inodes(pid)
    count = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if len(parts) < 10:
                continue
            local_port = int(parts[1].rsplit(":", 1)[1], 16)
            if local_port == port and parts[3] in _HELD and parts[9] in inodes:
                count += 1
    return count
