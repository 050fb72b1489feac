"""Run the study's stitches serially, on local worker processes or on a Dask distributed cluster, with a
progress bar on stderr.

On Dask (``--dask tcp://HOST:PORT``, a running scheduler) each stitch is one task of :func:`stitch_row`;
the workers must have this package installed (the same version: rows are compared across runs).

The rows do not depend on how they were computed: each stitch is a pure function of its scenario, and the
outcomes come back in stitch order (only the wall and planning times differ between runs).
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from tqdm import tqdm

from app.models.descriptions import ScenarioDescription
from app.study.generator import StudyError
from app.study.outcomes import run_stitch

__all__ = ["map_rows", "run_outcomes", "stitch_row"]


def stitch_row(item: tuple[int, dict[str, Any]]) -> dict[str, Any]:
    """One stitch's outcome as a dict, from (index, scenario as a dict): picklable for worker processes."""
    index, data = item
    return run_stitch(index, ScenarioDescription.model_validate(data)).as_dict()


def _one_thread_per_worker() -> None:
    """Each worker process runs the kernels on one thread: the workers share the cores already."""
    import numba

    numba.set_num_threads(1)


Row = Callable[[Any], dict[str, Any]]


def _mapped(row: Row, items: list[Any], workers: int) -> Iterator[dict[str, Any]]:
    if workers == 1:
        yield from map(row, items)
        return
    # spawn, not fork: a process that has run the parallel kernels holds an OpenMP runtime, unsafe to fork
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread_per_worker) as pool:
        yield from pool.map(row, items, chunksize=max(1, len(items) // (8 * workers)))


DASK_CONNECT_TIMEOUT_S = 30.0  # how long to wait for the scheduler before refusing the address


def _on_dask(row: Row, items: list[Any], address: str, bar: tqdm) -> list[dict[str, Any]]:
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from exc
    with client:
        futures = client.map(row, items)
        for _ in as_completed(futures):
            bar.update(1)
        return list(client.gather(futures))


def map_rows(
    row: Row,
    items: list[Any],
    *,
    workers: int = 1,
    dask: str | None = None,
    progress: bool = True,
    what: tuple[str, str] = ("stitches", "stitch"),
) -> list[dict[str, Any]]:
    """``row`` of every item, in order: in this process (``workers`` 1), on ``workers`` spawned processes, or
    as tasks on the Dask scheduler at ``dask``; a progress bar on stderr labelled ``what`` (plural, unit)."""
    if workers <= 0:
        raise StudyError(f"--workers must be a positive integer, got {workers}")
    kwargs: dict[str, Any] = {"total": len(items), "desc": what[0], "unit": what[1], "file": sys.stderr}
    kwargs["disable"] = not progress
    if dask is not None:
        with tqdm(**kwargs) as bar:
            return _on_dask(row, items, dask, bar)
    return list(tqdm(_mapped(row, items, workers), **kwargs))


def run_outcomes(
    stitches: Sequence[ScenarioDescription], *, workers: int = 1, dask: str | None = None, progress: bool = True
) -> list[dict[str, Any]]:
    """Every stitch's outcome, in stitch order (see :func:`map_rows`)."""
    items = [(i, s.model_dump()) for i, s in enumerate(stitches)]
    return map_rows(stitch_row, items, workers=workers, dask=dask, progress=progress)
