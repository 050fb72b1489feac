"""Run the study's stitches serially or on local worker processes, with a progress bar on stderr.

The rows do not depend on how they were computed: each stitch is a pure function of its scenario, and the
outcomes come back in stitch order (only the wall and planning times differ between runs).
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from tqdm import tqdm

from app.models.descriptions import ScenarioDescription
from app.study.generator import StudyError
from app.study.outcomes import run_stitch

__all__ = ["run_outcomes", "stitch_row"]


def stitch_row(item: tuple[int, dict[str, Any]]) -> dict[str, Any]:
    """One stitch's outcome as a dict, from (index, scenario as a dict): picklable for worker processes."""
    index, data = item
    return run_stitch(index, ScenarioDescription.model_validate(data)).as_dict()


def _one_thread_per_worker() -> None:
    """Each worker process runs the kernels on one thread: the workers share the cores already."""
    import numba

    numba.set_num_threads(1)


def _mapped(items: list[tuple[int, dict[str, Any]]], workers: int) -> Iterator[dict[str, Any]]:
    if workers == 1:
        yield from map(stitch_row, items)
        return
    # spawn, not fork: a process that has run the parallel kernels holds an OpenMP runtime, unsafe to fork
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread_per_worker) as pool:
        yield from pool.map(stitch_row, items, chunksize=max(1, len(items) // (8 * workers)))


def run_outcomes(
    stitches: Sequence[ScenarioDescription], *, workers: int = 1, progress: bool = True
) -> list[dict[str, Any]]:
    """Every stitch's outcome, in stitch order; ``workers`` processes (1: in this one)."""
    if workers <= 0:
        raise StudyError(f"--workers must be a positive integer, got {workers}")
    items = [(i, s.model_dump()) for i, s in enumerate(stitches)]
    results: Iterable[dict[str, Any]] = _mapped(items, workers)
    bar = tqdm(results, total=len(items), desc="stitches", unit="stitch", file=sys.stderr, disable=not progress)
    return list(bar)
