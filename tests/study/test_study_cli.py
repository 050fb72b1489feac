"""``needleguide study grasp``: one JSON object on stdout (progress on stderr), the same rows from worker
processes as serially, every stitch re-runnable alone through ``--study FILE --index I``, and bad input
refused with status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from app.study.generator import generate_stitches, load_study
from app.study.runner import run_outcomes

TIMED = ("planning_time_s", "wall_time_s")


def cli(*args: str, expect: int = 0) -> tuple[dict[str, Any] | None, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=900, check=False
    )
    assert proc.returncode == expect, proc.stderr
    if expect != 0:
        return None, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, "stdout must hold exactly one JSON object"
    return json.loads(lines[0]), proc.stderr


def untimed(outcomes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {
            **{k: v for k, v in o.items() if k not in TIMED},
            "rows": [{k: v for k, v in r.items() if k not in TIMED} for r in o["rows"]],
        }
        for o in outcomes
    ]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], str, Path]:
    out = tmp_path_factory.mktemp("study") / "run.json"
    payload, stderr = cli("study", "grasp", "--stitches", "3", "--seed", "1", "--out", str(out), "--json")
    assert payload is not None
    return payload, stderr, out


def test_study_grasp_prints_the_summary_and_shows_progress_on_stderr(run) -> None:  # type: ignore[no-untyped-def]
    payload, stderr, out = run
    assert payload["stitches"] == 3 and len(payload["outcomes"]) == 3
    names = [s["strategy"] for s in payload["summary"]["strategies"]]
    assert names == ["surgeon_rule", "hand", "grid32", "grid64", "local", "global"]
    assert "3/3" in stderr  # the bar
    assert json.loads(out.read_text())["summary"] == payload["summary"]
    assert Path(payload["stitches_file"]).is_file()


def test_the_same_seed_gives_the_same_rows_and_workers_give_the_serial_rows(run) -> None:  # type: ignore[no-untyped-def]
    payload, _, _ = run
    stitches = generate_stitches(load_study(), 1, 3)
    serial = run_outcomes(stitches, workers=1, progress=False)
    parallel = run_outcomes(stitches, workers=2, progress=False)
    assert untimed(serial) == untimed(parallel) == untimed(payload["outcomes"])


def test_a_row_reruns_alone_from_the_study_file(run) -> None:  # type: ignore[no-untyped-def]
    payload, _, _ = run
    study_file = payload["stitches_file"]
    index = 1
    row = {r["strategy"]: r for r in payload["outcomes"][index]["rows"]}
    z = row["grid64"]["z"]
    cost, _ = cli("cost", "--study", study_file, "--index", str(index), "--z", f"{z[0]!r},{z[1]!r}", "--json")
    assert cost is not None and cost["scenario"] == payload["outcomes"][index]["scenario"]
    assert cost["results"][0]["H"] == pytest.approx(row["grid64"]["H"], rel=1e-12)
    opt, _ = cli("optimise", "--study", study_file, "--index", str(index), "--global", "--json")
    assert opt is not None
    assert opt["z_opt"] == pytest.approx(row["global"]["z"], abs=1e-12)


@pytest.mark.parametrize(
    "args, words",
    [
        (("study", "grasp", "--stitches", "0"), "positive"),
        (("study", "grasp", "--stitches", "-3"), "positive"),
        (("study", "grasp", "--stitches", "2", "--needle", "no-such-needle"), "unknown needle"),
        (("study", "grasp", "--stitches", "2", "--workers", "0"), "--workers"),
        (("study", "grasp", "--stitches", "2", "--config", "/nonexistent/study.yaml"), "cannot be read"),
    ],
)
def test_bad_study_input_exits_2(args: tuple[str, ...], words: str) -> None:
    _, stderr = cli(*args, "--json", expect=2)
    assert words in stderr


@pytest.mark.parametrize("command", [("cost", "--z", "0.4,0"), ("optimise",)])
def test_a_study_file_that_does_not_parse_exits_2(tmp_path: Path, command: tuple[str, ...]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    _, stderr = cli(command[0], "--study", str(bad), "--index", "0", *command[1:], "--json", expect=2)
    assert "not valid JSON" in stderr
    _, stderr = cli(command[0], "--study", str(bad), *command[1:], "--json", expect=2)
    assert "--index" in stderr
