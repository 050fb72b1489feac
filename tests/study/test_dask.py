"""The study on Dask distributed: a LocalCluster of worker processes over loopback gives the same rows as
local worker processes (``--workers``), and the command runs against its scheduler."""

from __future__ import annotations

import pytest
from distributed import LocalCluster

from app.study.generator import StudyError, generate_stitches, load_study
from app.study.runner import run_outcomes
from tests.study.test_study_cli import cli, untimed

STITCHES = 3


@pytest.fixture(scope="module")
def scheduler():  # type: ignore[no-untyped-def]
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


def test_a_local_cluster_gives_the_rows_of_local_workers(scheduler: str) -> None:
    assert scheduler.startswith("tcp://127.0.0.1:")
    stitches = generate_stitches(load_study(), 1, STITCHES)
    on_dask = run_outcomes(stitches, dask=scheduler, progress=False)
    local = run_outcomes(stitches, workers=2, progress=False)
    assert [o["index"] for o in on_dask] == list(range(STITCHES))
    assert untimed(on_dask) == untimed(local)


def test_the_command_runs_on_the_scheduler(scheduler: str) -> None:
    payload, stderr = cli("study", "grasp", "--stitches", "2", "--seed", "5", "--dask", scheduler, "--json")
    assert payload is not None and payload["dask"] == scheduler and len(payload["outcomes"]) == 2
    assert "2/2" in stderr
    serial = run_outcomes(generate_stitches(load_study(), 5, 2), progress=False)
    assert untimed(payload["outcomes"]) == untimed(serial)


def test_a_bad_address_or_both_modes_are_refused(scheduler: str) -> None:
    with pytest.raises(StudyError, match="Dask scheduler"):
        run_outcomes(generate_stitches(load_study(), 1, 1), dask="nope://127.0.0.1", progress=False)
    _, stderr = cli("study", "grasp", "--stitches", "2", "--workers", "2", "--dask", scheduler, "--json", expect=2)
    assert "not both" in stderr
