"""A needle of one's own and a stitch from a trajectory file: the scenario as a YAML file beside its trajectory.

``python examples/02_custom_needle_and_stitch.py [--out DIR]`` writes a sampled needle trajectory (a
JSON file of needle poses in the world frame, as a stitch learned from demonstration would be) and a
scenario file that points to it, then loads that scenario with a 3/8-circle needle of 22 mm arc that no
preset has, and finds its best grasp. The trajectory here is a plain turn of the needle about its own
normal; any sampled poses of the same form work (``robots/trajectories/sh26-demo.json`` is one).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import app.research as ng
from app.kinematics.se3 import quaternion_xyzw_from_matrix, rot_y

ARC_DEG = 135.0  # a 3/8-circle needle
ARC_LENGTH_M = 0.022
TURN_DEG = 150.0  # the stitch turns the needle by this much about its normal
POSES = 41


def write_trajectory(path: Path) -> Path:
    """Needle poses T_world_needle(s), s evenly in [0, 1], centred at the origin: the needle frame's x is the
    needle's normal (eq. 5), here the world's -y, and the stitch turns it by TURN_DEG about that normal, the
    tip going down into the tissue (z < 0) and coming up again, as the sh26-port stitch does."""
    R_world_needle0 = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    poses = []
    for s in np.linspace(0.0, 1.0, POSES):
        R_world_needle = rot_y(-math.radians(TURN_DEG) * s) @ R_world_needle0
        quaternion = quaternion_xyzw_from_matrix(R_world_needle).tolist()
        poses.append({"position_m": [0.0, 0.0, 0.0], "quaternion_xyzw": quaternion})
    path.write_text(json.dumps({"frame": "world", "poses": poses}, indent=1), encoding="utf-8")
    return path


def write_scenario(directory: Path) -> Path:
    trajectory = write_trajectory(directory / "my-stitch.json")
    scenario = directory / "my-scenario.yaml"
    scenario.write_text(
        "name: my-scenario\n"
        "needle: custom  # replaced by the needle given to ng.load\n"
        "limit_profile: dvrk\n"
        "samples: 41\n"
        f"stitch: {{trajectory_file: {trajectory.name}, duration_s: 2.0}}\n"
        "rcm_pose_world: {position_m: [0.0, 0.08, 0.10], rpy_deg: [-38.66, 0.0, 0.0]}\n"
        "z0: [0.5, 0.0]\n",
        encoding="utf-8",
    )
    return scenario


def main(out: Path | None = None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(out or tmp)
        directory.mkdir(parents=True, exist_ok=True)
        needle = ng.needle(arc_deg=ARC_DEG, arc_length_m=ARC_LENGTH_M)
        problem = ng.load(write_scenario(directory), needle=needle)
        best = ng.optimise_global(problem, grid=16).best
    if best is None:
        print("no feasible grasp on this stitch")
        return {"z_star": None, "H_star": None, "radius_m": problem.manifold.radius_m}
    print(f"needle radius {problem.manifold.radius_m * 1e3:.2f} mm, {problem.stitch.n_samples} stitch samples")
    print(f"best grasp z* = {np.round(best.z, 3).tolist()}, H = {best.H:.3f}")
    return {"z_star": list(map(float, best.z)), "H_star": float(best.H), "radius_m": problem.manifold.radius_m}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the trajectory and scenario files here")
    main(parser.parse_args().out)
