"""Every example in examples/ runs and does what its docstring says.

04, the bus client, drives a guided grasp in tests/services/test_end_to_end.py. The others are loaded from
their files and their ``main()`` called, as ``python examples/NN_name.py`` does; 05 reads a recording this
test makes with ``needleguide record`` from a running simulator and optimiser.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from app.bus.schemas import JsonCodec, Optimum
from app.services.harness import HeadlessSystem
from app.services.settings import Settings

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
RECORD_S = 4.0  # the optimiser republishes its optimum every second: several in the file


def example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_numbered_documented_and_has_a_main() -> None:
    files = sorted(EXAMPLES.glob("*.py"))
    assert [f.name[:3] for f in files] == ["01_", "02_", "03_", "04_", "05_"]
    for path in files:
        module = example(path.stem)
        assert module.__doc__ and len(module.__doc__.strip()) > 80, path.name
        assert callable(module.main), path.name


def test_01_finds_a_better_grasp_than_the_start_and_runs_its_stitch() -> None:
    result = example("01_optimise").main("sh26-port")
    assert result["H_star"] < result["H0"]
    assert result["run"].q.shape[1] == 6 and not result["run"].figures.joint_limit_hit


def test_02_a_custom_needle_and_a_stitch_from_a_trajectory_file(tmp_path: Path) -> None:
    result = example("02_custom_needle_and_stitch").main(tmp_path)
    assert (tmp_path / "my-stitch.json").is_file() and (tmp_path / "my-scenario.yaml").is_file()
    assert result["radius_m"] == pytest.approx(0.022 / np.radians(135.0))  # the needle of the example, not a preset
    assert result["z_star"] is not None and np.isfinite(result["H_star"])


def test_03_writes_the_cost_map_as_a_png(tmp_path: Path) -> None:
    result = example("03_costmap_image").main("sh26-port", 16, tmp_path / "map.png")
    assert result["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["H"].shape == (16, 16) and 0.0 < result["feasible_fraction"] < 1.0


def test_05_reads_a_recording_made_by_needleguide_record(tmp_path: Path) -> None:
    path = tmp_path / "session.mcap"
    settings = Settings(scenario="sh26-port", stale_periods=5)
    with HeadlessSystem(settings, services=("sim", "optimiser")) as system:
        system.wait_for(system.keys.app.optimiser_optimum, JsonCodec(Optimum), timeout_s=120.0)  # solved: republished
        command = [sys.executable, "-m", "app.cli", "record", "--connect", system.endpoint]
        command += ["--duration", str(RECORD_S), "--out", str(path)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    result = example("05_read_recording").main(path)
    assert result["counts"]["needleguide/optimiser/optimum"] == len(result["optima"]) >= 1
    assert any(o["feasible"] for o in result["optima"])
    joints = result["joints"]
    assert len(joints) > 10 and all(len(q) == 6 for _, q in joints)
    assert joints[-1][0] > joints[0][0]  # in the order they were logged
