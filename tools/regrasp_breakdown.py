"""Where the re-grasp study's stitches are solvable: the oracle's verdict binned by the angle between the
needle's turning axis and the instrument's shaft at the entry point, and by the port tilt, from a
``needleguide study grasp --out FILE`` payload and its study file. Printed as one JSON object.

The stitch turns the needle about its axis x_n (normal to the needle's plane, in the tissue plane); the
instrument turns its jaws about the shaft with the roll joint (any angle) and otherwise only through the
wrist (+-80 deg per joint on the dVRK). A stitch whose axis lies across the shaft asks the wrist for the
whole turn.

Usage: python tools/regrasp_breakdown.py OUT.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import itertools

from app.grasp.problem import pose_matrix
from app.models.descriptions import ScenarioDescription

AXIS_BINS_DEG = (0, 15, 30, 45, 60, 75, 90)
TILT_BINS_DEG = (0, 15, 30, 45, 60)


def _geometry(scenario: ScenarioDescription) -> tuple[float, float]:
    """(angle between the needle axis and the shaft [deg, 0-90], port tilt [deg])."""
    T = pose_matrix(scenario.rcm_pose_world)
    p_i, p_e = np.array(scenario.stitch.insertion_point_m), np.array(scenario.stitch.exit_point_m)
    up = np.array(scenario.stitch.tissue_normal)
    axis = np.cross(p_e - p_i, up)
    axis /= np.linalg.norm(axis)
    shaft = (p_i - T[:3, 3]) / np.linalg.norm(p_i - T[:3, 3])
    tilt = math.degrees(math.acos(float(np.clip(T[:3, 2] @ up, -1.0, 1.0))))
    return math.degrees(math.acos(min(1.0, abs(float(axis @ shaft))))), tilt


def _bins(values: list[float], solvable: list[bool | None], edges: tuple[int, ...]) -> list[dict[str, Any]]:
    out = []
    for lo, hi in itertools.pairwise(edges):
        inside = [s for v, s in zip(values, solvable, strict=True) if lo <= v < hi or (hi == edges[-1] and v == hi)]
        out.append({"deg": [lo, hi], "stitches": len(inside), "solvable": sum(s is True for s in inside)})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    payload = json.loads(args.out.read_text())
    stitches = json.loads(Path(payload["stitches_file"]).read_text())["stitches"]
    geometry = [_geometry(ScenarioDescription.model_validate(s)) for s in stitches]
    solvable = [o["oracle"]["solvable"] for o in payload["outcomes"]]
    print(json.dumps({
        "by_axis_to_shaft": _bins([g[0] for g in geometry], solvable, AXIS_BINS_DEG),
        "by_port_tilt": _bins([g[1] for g in geometry], solvable, TILT_BINS_DEG),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
