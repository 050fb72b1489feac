"""What one simulated dVRK period costs on this machine, at each teleoperation/PSM rate, side by side.

``python -m app.sim.step_bench [--scenario sh26-port] [--rates 1000,250,100] [--steps 1000] [--repeats 7]``
prints, per ``psm_rate_hz``, the cost of :meth:`app.sim.dvrk.SimulatedDvrk.step` with a ``servo_jf``
before each (as the service runs it under guidance): the minimum and median over ``repeats`` batches
of ``steps`` periods, the rates interleaved batch by batch so that all of them see the same load.
Figures, not asserts: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence

import numpy as np

from app.grasp.problem import GraspProblem
from app.sim.dvrk import SimulatedDvrk

__all__ = ["main", "step_costs_us"]


def _batch_us(dvrk: SimulatedDvrk, steps: int) -> float:
    tau = dvrk.gravity()
    start = time.perf_counter()
    for _ in range(steps):
        dvrk.command_efforts(tau)
        dvrk.step()
    return (time.perf_counter() - start) / steps * 1e6


def step_costs_us(scenario: str, rates_hz: Sequence[float], *, steps: int, repeats: int) -> dict[str, dict[str, float]]:
    """{rate: {"min_us", "median_us"}} per step, batches interleaved across the rates."""
    problem = GraspProblem.from_name(scenario)
    sims = {rate: SimulatedDvrk(problem, psm_rate_hz=rate) for rate in rates_hz}
    for dvrk in sims.values():
        _batch_us(dvrk, 100)  # warm caches and allocators
    samples: dict[float, list[float]] = {rate: [] for rate in rates_hz}
    for _ in range(repeats):
        for rate, dvrk in sims.items():
            samples[rate].append(_batch_us(dvrk, steps))
    return {f"{rate:g}": {"min_us": float(np.min(v)), "median_us": float(np.median(v))} for rate, v in samples.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.sim.step_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sh26-port")
    parser.add_argument("--rates", default="1000,250,100", help="psm_rate_hz values, comma-separated")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    costs = step_costs_us(args.scenario, rates, steps=args.steps, repeats=args.repeats)
    print(json.dumps({"scenario": args.scenario, "load_average": os.getloadavg(), "step_cost": costs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
