"""NeedleGuide's Zenoh router as a process of its own, placed for the 1 kHz streams it forwards.

``python -m app.services.router --listen tcp/127.0.0.1:PORT`` runs :func:`app.bus.session.start_router`
(explicit endpoint, multicast scouting off) with its threads placed by
:func:`app.services.runtime.start_placed_router` (SCHED_FIFO on the guidance's CPU where permitted,
from ``Settings.realtime`` and ``Settings.cpu_layout``), prints ``router listening on ENDPOINT (PLACEMENT)``
on stderr once it listens, and runs until SIGTERM/SIGINT, or until the process that started it dies.

Why a process: an embedded router shares its process's zenoh network threads with that process's own
sessions. In a process that also decodes the 1 kHz streams in Python (a benchmark, a test), those
threads wait on its interpreter, and every stream the router forwards waits with them (measured with
``needleguide bench bus``: 10-30 ms bursts of latency, see docs/bus.md). ``zenohd`` is the same choice.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from typing import IO

from app.services.runtime import configure_logging, start_placed_router, stop_with_parent
from app.services.settings import Settings

__all__ = ["READY_LINE", "RouterProcess", "main", "router_process"]

READY_LINE = "router listening on"
STOP_TIMEOUT_S = 5.0


class RouterProcess:
    """A running ``python -m app.services.router``: its process and how it placed itself."""

    def __init__(self, process: subprocess.Popen[str], placement: str) -> None:
        self.process = process
        self.placement = placement

    @property
    def pid(self) -> int:
        return self.process.pid


@contextlib.contextmanager
def router_process(listen: str, *, log: IO[str] | None = None) -> Iterator[RouterProcess]:
    """Start the router process on ``listen``, wait until it listens, stop it at the end (SIGTERM, then SIGKILL).

    Its log lines go to ``log`` (default: this process's stderr). Raises RuntimeError if it exits first
    (the port was taken, say)."""
    out = sys.stderr if log is None else log
    process = subprocess.Popen(
        [sys.executable, "-m", "app.services.router", "--listen", listen], stderr=subprocess.PIPE, text=True
    )
    try:
        assert process.stderr is not None
        placement = None
        for line in process.stderr:
            if line.startswith(READY_LINE):
                placement = line.strip().split("(", 1)[-1].rstrip(")")
                break
            out.write(line)
        if placement is None:
            raise RuntimeError(f"the router process exited with code {process.wait()} before listening on {listen}")
        threading.Thread(target=_forward, args=(process.stderr, out), daemon=True).start()
        yield RouterProcess(process, placement)
    finally:
        process.terminate()
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _forward(stream: IO[str], out: IO[str]) -> None:
    for line in stream:
        out.write(line)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.services.router", description=__doc__.splitlines()[0])
    parser.add_argument("--listen", required=True, metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    args = parser.parse_args(argv)
    log = configure_logging("router")
    stop_with_parent(log)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    router, placement = start_placed_router(args.listen, Settings())
    print(f"{READY_LINE} {args.listen} ({placement})", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.2):  # a timed wait keeps the main thread responsive to signals
            pass
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
