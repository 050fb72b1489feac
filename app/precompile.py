"""``python -m app.precompile``: compile every numba kernel once, or load it from numba's disk cache.

numba compiles a kernel at its first call and caches the machine code next to the source (or under
``NUMBA_CACHE_DIR``). On a fresh checkout that first call would otherwise happen in every test worker
and service process at once, and in the guidance service it takes seconds before the 1 kHz loop can
start. Kernels: the grasp cost (:mod:`app.grasp.kernel`: cost, gradient, maps, the stitch trace) and the
guidance law (:mod:`app.kinematics.mtm`, :mod:`app.control.impedance`, :mod:`app.control.safety`).
"""

from __future__ import annotations

import sys
import time


def precompile() -> dict[str, float]:
    """Seconds each group of kernels took to compile or load."""
    import numpy as np

    from app.control import CartesianImpedance, GuidanceController
    from app.control.step_response import NOMINAL_Q_MTM_DEG
    from app.grasp import GraspProblem
    from app.models import build_mtm_model, load_mtm
    from app.optimiser import compute_cost_map
    from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

    took: dict[str, float] = {}
    start = time.perf_counter()
    problem = GraspProblem.from_name("sh26-port")
    problem.cost.evaluate([0.5, 0.0], grad=True)
    compute_cost_map(problem.cost, 8)
    problem.cost.trajectory([0.5, 0.0])
    took["grasp cost"] = time.perf_counter() - start
    start = time.perf_counter()
    q = np.radians(np.array(NOMINAL_Q_MTM_DEG))
    law = CartesianImpedance(build_mtm_model(load_mtm()), gains=EPISODE_GAINS, q_rest_mtm=q)
    GuidanceController(law, limits=EPISODE_SAFETY).warm_up(q)
    took["guidance law"] = time.perf_counter() - start
    return took


def main() -> int:
    for name, seconds in precompile().items():
        print(f"{name}: {seconds:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
