"""``needleguide bench``: performance figures of the optimiser, all measured in the same run.

Figures are medians over repetitions (the machines are shared and noisy); linearity is reported as
ratios of times measured side by side, never asserted against wall-clock limits.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from tqdm import tqdm

from app.grasp.problem import GraspProblem
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import make_transform
from app.optimiser.costmap import compute_cost_map
from app.optimiser.descent import projected_gradient_descent
from app.optimiser.warm import WarmOptimiser

__all__ = ["PAPER_STEP_TIME_S", "run_benchmarks"]

PAPER_STEP_TIME_S = 1.0395  # Selvaggio et al. 2019, Sect. VI-B: mean time per optimisation step
BENCH_SCENARIO = "paper-exp1"


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


class _Progress:
    """A progress bar on stderr over the benchmark's stages (stdout stays one JSON object)."""

    def __init__(self, stages: int) -> None:
        self.bar = tqdm(total=stages, file=sys.stderr, desc="bench", leave=False)

    def __call__(self, message: str) -> None:
        self.bar.set_postfix_str(message)
        self.bar.update(1)


def run_benchmarks(*, quick: bool = False, scenario: str = BENCH_SCENARIO) -> dict[str, Any]:
    reps = 3 if quick else 15
    _progress = _Progress(stages=6)
    problem = GraspProblem.from_name(scenario)
    cost = problem.cost
    z0 = problem.z0
    _progress("warming up the compiled kernel")
    cost.evaluate(z0, grad=True)
    compute_cost_map(cost, 4)

    _progress("cold-start optimisation")
    cold = [projected_gradient_descent(cost, z0) for _ in range(reps)]
    z_opt = cold[0].z
    step_time = float(np.median([r.time_per_step_s for r in cold]))
    cold_time = float(np.median([r.wall_time_s for r in cold]))
    eval_grad = _median_time(lambda: cost.evaluate(z_opt, grad=True), reps * 20)

    _progress("warm re-optimisation after 2 mm / 5 deg needle moves")
    rng = np.random.default_rng(7)
    warm_times, warm_iters = [], []
    for _ in range(reps):
        warm = WarmOptimiser(cost, z_opt)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift = rng.normal(size=3)
        shift *= 0.002 / np.linalg.norm(shift)
        assert problem.stitch.centre_world is not None
        c = problem.stitch.centre_world
        R = axis_angle_matrix(axis, np.radians(5.0))
        T_delta = make_transform(R, c + shift - R @ c)  # rotate 5 deg about the needle centre, shift 2 mm
        moved = problem.stitch.moved(T_delta)
        start = time.perf_counter()
        update = warm.update(moved)
        warm_times.append(time.perf_counter() - start)
        warm_iters.append(update.result.iterations)

    _progress("cost maps")
    grids = {}
    for k in (16, 32, 64, 128):
        t = _median_time(partial(compute_cost_map, cost, k), max(1, reps // (1 if k < 64 else 3)))
        grids[str(k)] = {"wall_time_s": t, "cells": k * k, "time_per_cell_us": t / (k * k) * 1e6}

    _progress("scaling in the number of samples N")
    samples = {}
    for n in (25, 51, 101, 201):
        c_n = problem.cost.with_stitch(problem.stitch.resampled(n))
        c_n.evaluate(z_opt, grad=True)
        t = _median_time(partial(c_n.evaluate, z_opt, grad=True), reps * 20)
        samples[str(n)] = {"cost_and_gradient_s": t, "time_per_sample_us": t / n * 1e6}

    per_cell = [grids[k]["time_per_cell_us"] for k in ("32", "64", "128")]
    per_sample = [samples[k]["time_per_sample_us"] for k in ("51", "101", "201")]
    result = {
        "scenario": scenario,
        "samples": problem.stitch.n_samples,
        "step_time_s": step_time,
        "cost_and_gradient_s": eval_grad,
        "speedup_vs_paper_step": PAPER_STEP_TIME_S / step_time,
        "cold_start_s": cold_time,
        "cold_start_iterations": int(np.median([r.iterations for r in cold])),
        "warm_restart_s": float(np.median(warm_times)),
        "warm_restart_max_s": float(np.max(warm_times)),
        "warm_restart_iterations": int(np.median(warm_iters)),
        "costmap_64_s": grids["64"]["wall_time_s"],
        "grids": grids,
        "samples_scaling": samples,
        "linearity": {
            "grid_time_per_cell_max_over_min": float(max(per_cell) / min(per_cell)),
            "sample_time_per_sample_max_over_min": float(max(per_sample) / min(per_sample)),
        },
        "targets": {"step_time_s": 1e-3, "cold_start_s": 0.030, "warm_restart_s": 0.005, "costmap_64_s": 0.5},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numba_threads": _numba_threads()},
        "repeats": reps,
    }
    _progress("done")
    _progress.bar.close()
    return result


def _numba_threads() -> int:
    import numba

    return int(numba.get_num_threads())
