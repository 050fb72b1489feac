"""The optimiser service with a fault-injection hook, for the campaign only (never started by ``up``).

``python -m app.campaign.faulty_optimiser --connect ENDPOINT`` runs the real optimiser service
(:mod:`app.services.optimiser`, its bus code and its NaN guards untouched) with its solvers wrapped.
Off until told; signals select the fault for every later solve:

- ``SIGUSR1``: **nan** - every solve returns z = H = NaN, as a diverged solver would; the service's own
  guard must turn that into ``feasible: false``;
- ``SIGUSR2``: **hang** - every solve blocks (up to ``HANG_LIMIT_S``), as a solver that never returns:
  the service publishes nothing, not even its periodic republication;
- ``SIGHUP``: **off** - back to normal (a hung solve returns at once).
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
from typing import Any

import numpy as np

__all__ = ["HANG_LIMIT_S", "FaultSwitch", "main"]

HANG_LIMIT_S = 120.0  # [s] a hung solve gives up after this, so a forgotten hang cannot hang CI


class FaultSwitch:
    """The selected fault ("off", "nan", "hang"), set from signal handlers, read by the solver wrappers."""

    def __init__(self) -> None:
        self.mode = "off"
        self.released = threading.Event()
        self.released.set()

    def select(self, mode: str) -> None:
        self.mode = mode
        if mode == "hang":
            self.released.clear()
        else:
            self.released.set()

    def before_solve(self) -> None:
        if self.mode == "hang":
            self.released.wait(HANG_LIMIT_S)


def _nan_descent(descent: Any) -> Any:
    return dataclasses.replace(descent, z=np.full_like(np.asarray(descent.z, dtype=float), np.nan), H=float("nan"))


def install(switch: FaultSwitch) -> None:
    """Wrap the optimiser service's solvers (module attributes it calls) with the fault switch."""
    from app.optimiser.warm import WarmOptimiser, WarmUpdate
    from app.services import optimiser as service

    real_global = service.global_optimise

    def global_optimise(*args: Any, **kwargs: Any) -> Any:
        switch.before_solve()
        result = real_global(*args, **kwargs)
        if switch.mode != "nan":
            return result
        minima = [dataclasses.replace(m, descent=_nan_descent(m.descent)) for m in result.minima]
        return dataclasses.replace(result, minima=minima)

    class FaultyWarmOptimiser(WarmOptimiser):
        def update(self, stitch: Any) -> WarmUpdate:
            switch.before_solve()
            update = super().update(stitch)
            if switch.mode != "nan":
                return update
            return WarmUpdate(_nan_descent(update.result), warm=update.warm)

    service.global_optimise = global_optimise
    service.WarmOptimiser = FaultyWarmOptimiser  # type: ignore[misc]


def main(argv: list[str] | None = None) -> int:
    from app.services.optimiser import main as optimiser_main
    from app.services.settings import Settings

    parser = argparse.ArgumentParser(
        prog="python -m app.campaign.faulty_optimiser", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--connect", default=None, metavar="ENDPOINT")
    args = parser.parse_args(argv)
    switch = FaultSwitch()
    for sig, mode in ((signal.SIGUSR1, "nan"), (signal.SIGUSR2, "hang"), (signal.SIGHUP, "off")):
        signal.signal(sig, lambda _s, _f, mode=mode: switch.select(mode))  # type: ignore[misc]
    install(switch)
    settings = Settings(**({"connect": args.connect} if args.connect else {}))
    return optimiser_main(settings)


if __name__ == "__main__":
    sys.exit(main())
