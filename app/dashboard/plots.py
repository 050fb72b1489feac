"""Live plots in the panel (viser uPlot, one set shared by every client): the guidance force against time,
the cost against the iteration of the latest optimisation, and, for the latest stitch, the joints against
their limits and the joint speeds.

The series are made by pure functions (tested without viser). :class:`LivePlots` owns the charts and is
called from the dashboard's tick thread only, which rate-limits every redraw: the force at most every
:data:`FORCE_PLOT_PERIOD_S`, the cost at most every :data:`COST_PLOT_PERIOD_S`, the stitch charts once
per outcome. The force series keeps, at each tick, the newest guidance state that arrived since the last
(the bus carries 1 kHz; the tick samples it at its own rate) over the last :data:`FORCE_WINDOW_S`; a
redraw sends at most :data:`FORCE_PLOT_POINTS` points, each the largest value of its bucket, so a short
peak survives the thinning.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.bus.schemas import Iterate, StitchTrace
from app.kinematics.se3 import Array

__all__ = [
    "COST_PLOT_PERIOD_S",
    "FORCE_PLOT_PERIOD_S",
    "FORCE_PLOT_POINTS",
    "FORCE_WINDOW_S",
    "LivePlots",
    "RollingSeries",
    "cost_series",
    "joint_series",
    "speed_series",
]

FORCE_WINDOW_S = 10.0  # [s] of guidance force shown
FORCE_PLOT_PERIOD_S = 0.2  # [s] between two redraws of the force chart (5 Hz)
FORCE_PLOT_POINTS = 200  # points per force redraw, at most
COST_PLOT_PERIOD_S = 0.2  # [s] between two redraws of the cost chart (optima come at up to 30 Hz)
_JOINT_RGB = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")
_JOINTS = tuple(f"q{j}" for j in range(1, 7))
_SPEED_UNIT = ("rad/s", "rad/s", "m/s", "rad/s", "rad/s", "rad/s")  # joint 3 is the prismatic insertion


class RollingSeries:
    """(t, value) samples over the last ``window_s``; :meth:`arrays` thins them to ``max_points`` bucket maxima."""

    def __init__(self, window_s: float = FORCE_WINDOW_S, max_points: int = FORCE_PLOT_POINTS) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0) or max_points < 2:
            raise ValueError(f"window_s must be positive and max_points >= 2, got {window_s!r}, {max_points!r}")
        self.window_s = window_s
        self.max_points = max_points
        self._samples: deque[tuple[float, float]] = deque()
        self.pushed = 0

    def push(self, t_s: float, value: float) -> None:
        """Add a sample; a non-finite value is dropped (the chart shows a gap rather than a spike)."""
        if math.isfinite(t_s) and math.isfinite(value):
            self._samples.append((t_s, value))
            self.pushed += 1

    def arrays(self, now_s: float) -> tuple[Array, Array]:
        """(t - now [s], value) of the samples within the window, oldest first, thinned to ``max_points``."""
        while self._samples and self._samples[0][0] < now_s - self.window_s:
            self._samples.popleft()
        if not self._samples:
            return np.zeros(0), np.zeros(0)
        data = np.array(self._samples, dtype=float)
        t, v = data[:, 0] - now_s, data[:, 1]
        if len(t) <= self.max_points:
            return t, v
        buckets = np.array_split(np.arange(len(t)), self.max_points)
        picks = np.array([b[int(np.argmax(v[b]))] for b in buckets])
        return t[picks], v[picks]


def cost_series(history: Sequence[Iterate]) -> tuple[Array, Array]:
    """(iteration, H) of an optimum's descent: 0 is its start."""
    H = np.array([it.H for it in history], dtype=float)
    return np.arange(len(H), dtype=float), H


def joint_series(trace: StitchTrace) -> tuple[Array, Array]:
    """(t [s], q normalised to its range (K, 6)): 0 at the lower limit, 1 at the upper one."""
    q = np.asarray(trace.q, dtype=float)
    lo, hi = np.asarray(trace.lower, dtype=float), np.asarray(trace.upper, dtype=float)
    return np.asarray(trace.t_s, dtype=float), (q - lo) / (hi - lo)


def speed_series(trace: StitchTrace) -> tuple[Array, Array]:
    """(t [s], |qdot| (K, 6)) [rad/s; m/s for joint 3]."""
    return np.asarray(trace.t_s, dtype=float), np.asarray(trace.speed, dtype=float)


def _line(label: str, stroke: str, *, dash: tuple[float, ...] | None = None, width: float = 1.5) -> dict[str, Any]:
    series: dict[str, Any] = {"label": label, "stroke": stroke, "width": width}
    if dash is not None:
        series["dash"] = dash
    return series


class LivePlots:
    """The four charts on a viser GUI (``server.gui``: shared). Call every method from one thread."""

    def __init__(self, gui: Any) -> None:
        self.redraws = {"force": 0, "cost": 0, "joints": 0, "speeds": 0}
        self.force = RollingSeries()
        self.force_cap_N = 3.0
        self._force_due_s = -math.inf
        self._force_drawn = 0
        self._cost_due_s = -math.inf
        self._cost_pending: Sequence[Iterate] | None = None
        empty = np.zeros(1)
        x_plain = {"x": {"time": False}}
        with gui.add_folder("Live plots"):
            self.force_plot = gui.add_uplot(
                (empty, empty, empty),
                (_line("t [s]", "#888"), _line("|f| [N]", "#d62728"), _line("cap [N]", "#555", dash=(4.0, 4.0))),
                title=f"Guidance force, last {FORCE_WINDOW_S:g} s",
                scales={**x_plain, "y": {"range": (0.0, None)}},
                aspect=2.0,
            )
            self.cost_plot = gui.add_uplot(
                (empty, empty),
                (_line("iteration", "#888"), _line("H (eq. 8)", "#1f77b4")),
                title="Cost against iteration, latest optimisation",
                scales=x_plain,
                aspect=2.0,
            )
            self.joint_plot = gui.add_uplot(
                (empty,) * 9,
                (
                    _line("t [s]", "#888"),
                    *(_line(n, c) for n, c in zip(_JOINTS, _JOINT_RGB, strict=True)),
                    _line("lower limit", "#000", dash=(4.0, 4.0)),
                    _line("upper limit", "#000", dash=(4.0, 4.0)),
                ),
                title="Stitch: joints in their range (0 lower limit, 1 upper)",
                scales={**x_plain, "y": {"range": (-0.05, 1.05)}},
                aspect=2.0,
            )
            self.speed_plot = gui.add_uplot(
                (empty,) * 7,
                (
                    _line("t [s]", "#888"),
                    *(_line(f"|{n}'| [{u}]", c) for n, u, c in zip(_JOINTS, _SPEED_UNIT, _JOINT_RGB, strict=True)),
                ),
                title="Stitch: joint speeds",
                scales=x_plain,
                aspect=2.0,
            )

    # ------------------------------------------------------------------ inputs (tick thread)
    def push_force(self, t_s: float, wrench: Sequence[float], force_cap_N: float) -> None:
        self.force.push(t_s, float(np.linalg.norm(np.asarray(wrench[:3], dtype=float))))
        self.force_cap_N = force_cap_N

    def show_optimum(self, history: Sequence[Iterate]) -> None:
        """Draw this descent at the next due tick (a newer one before then replaces it)."""
        self._cost_pending = history

    def show_stitch(self, trace: StitchTrace | None) -> None:
        if trace is None:
            return
        t, q = joint_series(trace)
        ones = np.ones_like(t)
        self.joint_plot.data = (t, *q.T, 0.0 * ones, ones)
        self.redraws["joints"] += 1
        t, speed = speed_series(trace)
        self.speed_plot.data = (t, *speed.T)
        self.redraws["speeds"] += 1

    # ------------------------------------------------------------------ redraws (tick thread)
    def tick(self, now_s: float) -> None:
        if now_s >= self._force_due_s and self.force.pushed != self._force_drawn:
            self._force_due_s, self._force_drawn = now_s + FORCE_PLOT_PERIOD_S, self.force.pushed
            t, f = self.force.arrays(now_s)
            if len(t):
                self.force_plot.data = (t, f, np.full_like(t, self.force_cap_N))
                self.redraws["force"] += 1
        if self._cost_pending is not None and now_s >= self._cost_due_s:
            history, self._cost_pending = self._cost_pending, None
            self._cost_due_s = now_s + COST_PLOT_PERIOD_S
            k, H = cost_series(history)
            if len(k):
                self.cost_plot.data = (k, H)
                self.redraws["cost"] += 1
