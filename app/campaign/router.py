"""A Zenoh router as its own OS process (``python -m app.campaign.router --listen tcp/127.0.0.1:PORT``).

For the router-restart fault: the launcher's embedded router lives inside the launcher, so restarting
it would restart the launcher. This is the same router (:func:`app.bus.session.start_router`: explicit
listen endpoint, multicast scouting off) in a process that SIGKILL can take away. SIGTERM closes it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    from app.bus.session import start_router

    parser = argparse.ArgumentParser(prog="python -m app.campaign.router", description=__doc__.splitlines()[0])
    parser.add_argument("--listen", required=True, metavar="ENDPOINT")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    router = start_router(args.listen)
    print(f"router listening on {args.listen}", file=sys.stderr, flush=True)
    while not stop.wait(0.2):
        pass
    router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
