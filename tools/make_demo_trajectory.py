"""Write robots/trajectories/sh26-demo.json: a needle trajectory "from demonstration" for tests.

The sh26-port stitch with what a recorded demonstration has and a planned semicircle lacks: a
non-uniform pace, a 1.5 mm lateral drift and a 4-degree wobble about the bite line.
Run: python tools/make_demo_trajectory.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.grasp import GraspProblem
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import quaternion_xyzw_from_matrix


def main() -> None:
    problem = GraspProblem.from_name("sh26-port")
    st = problem.stitch
    u = np.linspace(0.0, 1.0, 121)
    s = u + 0.06 * np.sin(2 * np.pi * u)  # uneven pace, still monotone and ending at 1
    poses = []
    for si, ui in zip(s, u, strict=True):
        T = st.T_world_needle(np.array(si))
        wobble = axis_angle_matrix(np.array([1.0, 0.0, 0.0]), np.radians(4.0) * np.sin(np.pi * ui))
        R = wobble @ T[:3, :3]
        p = T[:3, 3] + np.array([0.0, 0.0015 * ui, 0.0])
        poses.append({"position_m": [round(v, 9) for v in p], "quaternion_xyzw": [round(v, 12) for v in quaternion_xyzw_from_matrix(R)]})
    out = Path(__file__).resolve().parents[1] / "robots" / "trajectories" / "sh26-demo.json"
    out.write_text(json.dumps({"frame": "world", "poses": poses}, indent=1) + "\n")
    print(out)


if __name__ == "__main__":
    main()
