"""``python -m app.precompile``: compile every numba kernel once, or load it from numba's disk cache.

numba compiles a kernel at its first call and caches the machine code next to the source (or under
``NUMBA_CACHE_DIR``). On a fresh checkout that first call would otherwise happen in every test worker
and service process at once, and in the guidance service it takes seconds before the 1 kHz loop can
start. Kernels: the grasp cost (:mod:`app.grasp.kernel`: cost, gradient, maps, the stitch trace) and the
guidance law (:mod:`app.kinematics.mtm`, :mod:`app.control.impedance`, :mod:`app.control.safety`).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

# The modules holding ``cache=True`` kernels, relative to the ``app`` package.
KERNEL_SOURCES: tuple[str, ...] = ("grasp/kernel.py", "kinematics/mtm.py", "control/impedance.py", "control/safety.py")


def _index_files(source: Path) -> list[Path]:
    """numba's cache index files of this Python for the kernels of ``source`` (``<stem>.<kernel>-<line>.pyXY.nbi``)."""
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    pattern = f"{source.stem}.*.{tag}.nbi"
    if cache_dir := os.environ.get("NUMBA_CACHE_DIR"):
        return list(Path(cache_dir).rglob(pattern))
    return list((source.parent / "__pycache__").glob(pattern))


def kernels_cached() -> bool:
    """Whether numba's disk cache holds this Python's build of every kernel module, newer than its source.

    A cheap look at the files, importing nothing: numba itself decides at load time, and recompiles a kernel
    whose source changed since its cache was written.
    """
    package = Path(__file__).resolve().parent
    for relative in KERNEL_SOURCES:
        source = package / relative
        indices = _index_files(source)
        if not indices or max(p.stat().st_mtime for p in indices) < source.stat().st_mtime:
            return False
    return True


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
