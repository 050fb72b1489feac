"""Cost maps H(n, alpha) per scenario and grid, computed by :func:`app.optimiser.compute_cost_map`, cached (LRU)."""

from __future__ import annotations

import tempfile
import threading
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.api.errors import NotFound

__all__ = ["CostmapCache"]


class CostmapCache:
    """The newest ``size`` cost maps (and their PNGs), keyed by (scenario, grid)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._lock = threading.Lock()  # one computation at a time: two cores, and matplotlib is not thread-safe
        self._maps: OrderedDict[tuple[str, int], Any] = OrderedDict()
        self._pngs: dict[tuple[str, int], bytes] = {}
        self._problems: dict[str, Any] = {}

    def _map(self, scenario: str, grid: int) -> Any:
        from app.errors import UnknownNameError
        from app.grasp import GraspProblem
        from app.optimiser import compute_cost_map

        key = (scenario, grid)
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        if scenario not in self._problems:
            try:
                self._problems[scenario] = GraspProblem.from_name(scenario)
            except UnknownNameError as exc:
                raise NotFound(str(exc)) from exc
        self._maps[key] = compute_cost_map(self._problems[scenario].cost, grid)
        while len(self._maps) > self.size:
            old, _ = self._maps.popitem(last=False)
            self._pngs.pop(old, None)
        return self._maps[key]

    @staticmethod
    def _best(cmap: Any) -> tuple[float, float] | None:
        """[n, alpha] of the cheapest feasible cell."""
        cell = cmap.best_cell()
        return None if cell is None else (float(cmap.n[cell[0]]), float(cmap.alpha[cell[1]]))

    def json(self, scenario: str, grid: int) -> dict[str, Any]:
        with self._lock:
            cmap = self._map(scenario, grid)
            manifold = self._problems[scenario].manifold
        H = [[float(h) if np.isfinite(h) else None for h in row] for row in cmap.H]
        best = self._best(cmap)
        return {
            "scenario": scenario,
            "n": [float(v) for v in cmap.n],
            "alpha_rad": [float(v) for v in cmap.alpha],
            "H": H,
            "layout": (
                "H[i][j] is the cost (eq. 8) at n[i], alpha_rad[j]; null where infeasible or n[i] is outside usable_n"
            ),
            "usable_n": [float(manifold.n_min), float(manifold.n_max)],
            "feasible_fraction": float(np.mean(cmap.feasible)),
            "best_cell": None if best is None else {"n": best[0], "alpha_rad": best[1]},
            "compute_time_s": cmap.wall_time_s,
        }

    def png(self, scenario: str, grid: int) -> bytes:
        from app.reports.plots import plot_cost_map

        with self._lock:
            cmap = self._map(scenario, grid)
            key = (scenario, grid)
            if key not in self._pngs:
                best = self._best(cmap)
                marks: dict[str, Sequence[float]] | None = {"best cell": best} if best else None
                title = f"H(z): {scenario}"
                with tempfile.TemporaryDirectory() as tmp:
                    path = plot_cost_map(cmap.n, cmap.alpha, cmap.H, Path(tmp) / "map.png", title, marks)
                    self._pngs[key] = path.read_bytes()
            return self._pngs[key]
