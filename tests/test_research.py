"""app.research, the researcher's surface: importable without any service, and the same numbers as the layers below."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import app.research as ng
from app.errors import UnknownNameError
from app.grasp import GraspProblem
from app.models.registry import robots_dir
from app.optimiser import projected_gradient_descent


def test_importing_it_starts_nothing_and_brings_no_bus_ui_or_web_library() -> None:
    libraries = "('zenoh', 'viser', 'fastapi', 'uvicorn')"
    code = f"import sys, app.research; print(sorted(m for m in {libraries} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert done.stdout.strip() == "[]"


def test_cost_and_optimise_agree_with_the_cost_and_the_descent_below() -> None:
    problem = ng.load("sh26-port")
    assert "sh26-port" in ng.scenarios()
    direct = GraspProblem.from_name("sh26-port")
    z = [0.3, 0.1]
    value = ng.cost(problem, z, grad=True)
    batch = direct.cost.evaluate(z, grad=True)
    assert value.feasible and value.grad is not None
    h_below = float(batch.H[0])
    assert h_below == value.H
    assert np.array_equal(value.grad, batch.grad[0]) and value.branch is not None and value.reason is None
    best = ng.optimise(problem)
    reference = projected_gradient_descent(direct.cost, direct.z0)
    assert np.array_equal(best.z, reference.z) and best.H == reference.H and best.H < ng.cost(problem, best.z0).H
    cmap = ng.costmap(problem, 8)
    in_range = (cmap.n >= problem.manifold.n_min) & (cmap.n <= problem.manifold.n_max)
    i, j = np.argwhere(np.isinf(cmap.H) & in_range[:, None])[0]  # infeasible, not merely out of range
    infeasible = ng.cost(problem, [cmap.n[i], cmap.alpha[j]])
    assert not infeasible.feasible and np.isinf(infeasible.H) and infeasible.reason and infeasible.branch is None


def test_a_scenario_file_and_a_needle_of_ones_own(tmp_path: Path) -> None:
    preset = (robots_dir() / "scenarios" / "sh26-demo.yaml").read_text(encoding="utf-8")
    trajectory = robots_dir() / "trajectories" / "sh26-demo.json"
    path = tmp_path / "mine.yaml"
    path.write_text(preset.replace("../trajectories/sh26-demo.json", str(trajectory)), encoding="utf-8")
    from_file = ng.load(path, samples=21)
    assert from_file.stitch.n_samples == 21
    assert from_file.manifold.radius_m == ng.load("sh26-demo").manifold.radius_m
    own = ng.load(path, needle=ng.needle(arc_deg=135.0, radius_m=0.01))
    assert own.manifold.radius_m == 0.01 and own.manifold.arc_rad == pytest.approx(np.radians(135.0))
    with pytest.raises(UnknownNameError):
        ng.load("no-such-scenario")


def test_costmap_image_and_a_stitch_run(tmp_path: Path) -> None:
    problem = ng.load("sh26-port")
    cmap = ng.costmap(problem, 12)
    assert cmap.H.shape == (12, 12) and np.any(np.isfinite(cmap.H)) and np.any(np.isinf(cmap.H))
    png = ng.costmap_png(cmap, tmp_path / "map.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    best = ng.optimise_global(problem, grid=12).best
    assert best is not None
    run = ng.run_stitch(problem, best.z)
    assert run.planned_feasible and run.q.shape == (len(run.t_s), 6) and run.qdot.shape == run.q.shape
    assert not run.figures.joint_limit_hit and 0.0 < run.figures.min_limit_margin <= 0.5
    assert float(np.max(run.tracking_error_m)) < 1e-3  # CLIK follows the planned stitch from a feasible grasp
