"""The cost map as an image: H(n, alpha) over the whole grasp manifold of a scenario, as a PNG.

``python examples/03_costmap_image.py [--scenario sh26-port] [--grid 48] [--out costmap.png]`` evaluates
the cost on a grid of grasps (n from the needle's tail to its tip, alpha the approach angle about the
needle), marks the best cell, and writes the image. Grey cells are grasps from which the stitch cannot
be followed within the joint limits.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import app.research as ng


def main(scenario: str = "sh26-port", grid: int = 48, out: Path = Path("costmap.png")) -> dict[str, Any]:
    problem = ng.load(scenario)
    cmap = ng.costmap(problem, grid)
    path = ng.costmap_png(cmap, out, title=f"H(n, alpha): {scenario}")
    feasible = float(np.mean(np.isfinite(cmap.H)))
    print(f"{grid} x {grid} cost map of {scenario}: {feasible:.0%} feasible, written to {path}")
    return {"png": path, "feasible_fraction": feasible, "H": cmap.H}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sh26-port")
    parser.add_argument("--grid", type=int, default=48)
    parser.add_argument("--out", type=Path, default=Path("costmap.png"))
    args = parser.parse_args()
    main(args.scenario, args.grid, args.out)
