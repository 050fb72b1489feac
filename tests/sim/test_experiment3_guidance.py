"""``needleguide experiment 3`` carries the guidance episode blocks (JSON contract and Fig. 7c plot)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.sim.experiments import EXP3_INTENDED_GRASP, run_experiment

FIELDS = ("force_N", "distance_m", "t_s", "z_taken", "accepted", "stitch")


def test_experiment_3_reports_guidance_and_no_guidance(tmp_path: Path) -> None:
    out = run_experiment(3, tmp_path)
    for key in ("guidance", "no_guidance"):
        block = out[key]
        assert all(field in block for field in FIELDS), sorted(block)
        assert block["z_intended"] == list(EXP3_INTENDED_GRASP)
        assert len(block["t_s"]) == len(block["force_N"]) == len(block["distance_m"])
        if "error" in block:  # the scenario's geometry did not allow the episode: said, not hidden
            assert isinstance(block["error"], str) and block["error"] and block["accepted"] is False
            continue
        assert np.allclose(np.diff(block["t_s"]), 0.01)  # downsampled to 100 Hz
        if block["stitch"] is not None:
            assert set(block["stitch"]) >= {"joint_limit_hit", "max_joint_speed"}
    for name in ("exp3_cmp_2s_worst_joints.png", "exp3_cmp_2s_optimum_joints.png", "cmp_sh26-port_optimum_path.png"):
        assert (tmp_path / name).stat().st_size > 0  # Fig. 8-like figures of the comparison
    if "error" not in out["guidance"]:
        assert (tmp_path / "exp3_guidance_force.png").stat().st_size > 0
        assert max(out["guidance"]["force_N"]) > 0.0 and not any(out["no_guidance"]["force_N"])
