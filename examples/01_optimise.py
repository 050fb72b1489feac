"""The optimiser on a scenario: z* by projected gradient descent, its cost, and the stitch it leads to.

``python examples/01_optimise.py [--scenario sh26-port]`` loads a preset scenario (``needleguide
scenarios`` lists them), descends from the scenario's starting grasp z0 to the best grasp z* = [n, alpha],
prints the cost H before and after, and runs the stitch from z* on the simulated PSM to show how far
its joints stay from their limits. No service and no bus: only :mod:`app.research`.
"""

from __future__ import annotations

import argparse
from typing import Any

import app.research as ng


def main(scenario: str = "sh26-port") -> dict[str, Any]:
    problem = ng.load(scenario)
    best = ng.optimise(problem)
    start = ng.cost(problem, best.z0)
    run = ng.run_stitch(problem, best.z)
    print(f"scenario {scenario}: z0 = {best.z0.round(3).tolist()}, H = {start.H:.3f}")
    print(f"z* = {best.z.round(3).tolist()}, H = {best.H:.3f} after {best.iterations} steps ({best.stop_reason})")
    print(
        f"stitch from z*: least joint-limit margin {run.figures.min_limit_margin:.1%} of a range "
        f"(joint {run.figures.min_limit_margin_joint}), peak joint speed {run.figures.peak_joint_speed_rad_s:.2f} rad/s"
    )
    return {"z0": best.z0.tolist(), "H0": start.H, "z_star": best.z.tolist(), "H_star": best.H, "run": run}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sh26-port")
    main(parser.parse_args().scenario)
