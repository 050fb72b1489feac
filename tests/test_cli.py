"""The command-line contract: one JSON object on stdout, required fields, typed errors (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.kinematics.test_psm import reference_fk


def run_cli(*args: str, expect: int = 0) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == expect, proc.stderr
    if expect != 0:
        return {"stderr": proc.stderr}
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, f"stdout must hold exactly one JSON object, got {len(lines)} lines"
    return json.loads(lines[0])


def test_scenarios_lists_the_presets() -> None:
    out = run_cli("scenarios", "--json")
    assert {"paper-exp1", "paper-exp2", "sh26-port"} <= {s["name"] for s in out["scenarios"]}


def test_fk_prints_the_tool_tip_pose() -> None:
    q = [0.1, -0.2, 0.12, 0.3, -0.4, 0.5]
    out = run_cli("fk", "psm", "--q", *map(str, q), "--json")
    np.testing.assert_allclose(np.array(out["T_base_tip"]), reference_fk(np.array(q)), atol=1e-12)


def test_cost_reports_feasibility_gradient_and_reason() -> None:
    out = run_cli("cost", "--scenario", "paper-exp1", "--z", "0.15,0", "--z", "0,0", "--grad", "--json")
    infeasible, start = out["results"]
    assert infeasible["feasible"] is False and infeasible["H"] is None and infeasible["grad"] is None
    assert "joint 4" in infeasible["reason"]
    assert start["feasible"] is True and start["H"] > 0 and len(start["grad"]) == 2 and start["reason"] is None


def test_cost_joints_give_the_joint_path_alpha_moves_on_a_mid_jaw_grasp() -> None:
    out = run_cli("cost", "--scenario", "sh26-port", "--z", "0.4,-0.5", "--z", "0.4,0.5", "--joints", "--json")
    a, b = (np.array(r["q_path"], dtype=float) for r in out["results"])
    assert a.shape == (out["samples"], 6)
    for r in out["results"]:  # on the branch used: the cost's when feasible
        assert r["q_path_branch"] == r["branch"] or not r["feasible"]
    assert np.all(np.degrees(np.max(np.abs(b - a), axis=0)[[0, 1, 3, 4]]) > 0.5)  # q1, q2, q4, q5 all move
    hinge = run_cli("cost", "--scenario", "paper-exp1", "--z", "0,-0.4", "--z", "0,0.6", "--joints", "--json")
    a, b = (np.array(r["q_path"], dtype=float) for r in hinge["results"])
    assert np.max(np.abs(b - a)[:, :5]) < 1e-9  # the paper's hinge grasp: alpha turns q6 only


def test_task_length_option_rescales_the_manipulability_term() -> None:
    args = ("cost", "--scenario", "sh26-port", "--z", "0.4,0.2", "--json")
    paper, radius = run_cli(*args), run_cli(*args, "--task-length", "needle_radius")
    assert run_cli(*args, "--task-length", "paper")["results"][0]["H"] == paper["results"][0]["H"]
    assert radius["results"][0]["H"] < paper["results"][0]["H"]  # h_s about halved: |x|_L = sqrt(2) |w| at L = r
    assert "positive length" in run_cli(*args, "--task-length", "-1", expect=2)["stderr"]


def test_optimise_local_and_global_fields() -> None:
    local = run_cli("optimise", "--scenario", "paper-exp1", "--z0", "0,0", "--json")
    for field in (
        "z_opt",
        "H_opt",
        "z0",
        "H0",
        "iterations",
        "converged",
        "wall_time_s",
        "time_per_step_s",
        "samples",
        "local_minima",
    ):
        assert field in local
    assert local["H_opt"] <= local["H0"] and local["converged"]
    glob = run_cli("optimise", "--scenario", "sh26-port", "--global", "--json")
    assert len(glob["local_minima"]) >= 2
    assert glob["H_opt"] == pytest.approx(min(m["H"] for m in glob["local_minima"]))
    assert all(0.15 <= m["z"][0] <= 0.7 for m in glob["local_minima"])  # the 26 mm needle's usable range


def test_costmap_json_and_png(tmp_path: Path) -> None:
    png = tmp_path / "map.png"
    out = run_cli("costmap", "--scenario", "sh26-port", "--grid", "8", "--png", str(png), "--json")
    assert len(out["n"]) == 8 and len(out["alpha"]) == 8
    assert out["n"][0] == 0.0 and out["n"][-1] == 1.0 and out["usable_n"] == [0.15, 0.7]  # the whole needle
    assert all(v is None for i, row in enumerate(out["H"]) if not 0.15 <= out["n"][i] <= 0.7 for v in row)
    assert len(out["H"]) == 8 and all(len(row) == 8 for row in out["H"])
    assert any(v is None for row in out["H"] for v in row) and any(v is not None for row in out["H"] for v in row)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("cost", "--scenario", "nope", "--z", "0,0", "--json"), "unknown scenario 'nope'"),
        (("cost", "--scenario", "paper-exp1", "--z", "2,0", "--json"), "outside the grasp box"),
        (("cost", "--scenario", "sh26-port", "--z", "0.9,0", "--json"), "outside the grasp box: n in [0.15, 0.7]"),
        (("cost", "--scenario", "paper-exp1", "--z", "nan,0", "--json"), "finite"),
        (("fk", "psm", "--q", "0", "0", "nan", "0", "0", "0", "--json"), "finite"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(args: tuple[str, ...], words: str) -> None:
    assert words in run_cli(*args, expect=2)["stderr"]


def test_bench_prints_every_figure() -> None:
    out = run_cli("bench", "--quick", "--json")
    for field in ("step_time_s", "cold_start_s", "warm_restart_s", "costmap_64_s"):
        assert out[field] > 0
    assert set(out["grids"]) == {"16", "32", "64", "128"}
    assert set(out["samples_scaling"]) == {"25", "51", "101", "201"}
