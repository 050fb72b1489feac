"""PNG figures matching the paper's Figs. 6-9 (joints with limits and saturated slots, tracking
error, joint speeds, optimisation history, planned against executed path) and the cost map."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from app.kinematics.se3 import Array
from app.sim.clik import StitchExecution

__all__ = ["plot_cost_map", "plot_execution", "plot_force_profile", "plot_optimisation", "plot_paths"]

_UNITS = ("deg", "deg", "mm", "deg", "deg", "deg")


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _display(values: Array, revolute: Array) -> Array:
    return np.where(revolute, np.degrees(values), values * 1e3)


def plot_execution(run: StitchExecution, directory: Path, prefix: str, title: str) -> list[Path]:
    """Joint values with limits and saturated slots shaded (Figs. 6a/8a), tracking error
    (Figs. 6b/8b) and joint speeds (Figs. 6c/8c)."""
    lim = run.limits
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for j, ax in enumerate(axes.flat):
        ax.plot(run.t_s, _display(run.q[:, j], lim.revolute[j]), color="C0")
        for bound in (lim.lower[j], lim.upper[j]):
            ax.axhline(_display(np.array(bound), lim.revolute[j]), color="k", ls="--", lw=0.8)
        for slot in run.slots:
            if slot["joint"] == j + 1:
                ax.axvspan(slot["t_start_s"], slot["t_end_s"], color="gold", alpha=0.45)
        ax.set_title(f"q{j + 1} {lim.names[j]} [{_UNITS[j]}]", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: joint values, limits dashed, saturated slots shaded")
    fig.tight_layout()
    paths = [_save(fig, directory / f"{prefix}_joints.png")]

    fig, ax = plt.subplots(figsize=(7, 3.8))
    err = run.p_desired - run.p_actual
    for i, name in enumerate("xyz"):
        ax.plot(run.t_s, err[:, i] * 1e3, label=f"{name}")
    ax.plot(run.t_s, run.error_m * 1e3, "k", lw=1.2, label="|p_d - p|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [mm]")
    ax.set_title(f"{title}: Cartesian tracking error p_d - p")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(_save(fig, directory / f"{prefix}_error.png"))

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for j in range(6):
        if lim.revolute[j]:
            ax.plot(run.t_s, run.qdot[:, j], label=f"q{j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint speed [rad/s]")
    peak, joint = run.peak_revolute_speed
    ax.set_title(f"{title}: revolute joint speeds (peak {peak:.2f} rad/s on q{joint})")
    ax.legend(ncol=5, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(_save(fig, directory / f"{prefix}_speeds.png"))
    return paths


def plot_paths(run: StitchExecution, T_world_base: Array, path: Path, title: str) -> Path:
    """Planned against executed tip path in the world frame (Fig. 9), projected on x-z."""
    R, p = T_world_base[:3, :3], T_world_base[:3, 3]
    planned = run.p_desired @ R.T + p
    actual = run.p_actual @ R.T + p
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(planned[:, 0], planned[:, 2], "b-", label="planned p_d")
    ax.plot(actual[:, 0], actual[:, 2], "r--", label="executed p")
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("z [m] (world)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_optimisation(history_z: Sequence[Sequence[float]], history_H: Sequence[float], path: Path, title: str) -> Path:
    """Cost and z over the iterations (Figs. 7a-7b)."""
    z = np.asarray(history_z)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
    a1.plot(np.arange(len(history_H)), history_H, "o-", ms=3)
    a1.set_xlabel("iteration")
    a1.set_ylabel("H(z)")
    a1.set_title("cost")
    a1.grid(alpha=0.3)
    a2.plot(np.arange(len(z)), z[:, 0], "o-", ms=3, label="n")
    a2.plot(np.arange(len(z)), z[:, 1], "s-", ms=3, label="alpha [rad]")
    a2.set_xlabel("iteration")
    a2.set_title("grasp parameters")
    a2.legend()
    a2.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_force_profile(
    t_s: Sequence[float],
    force_N: Sequence[float],
    path: Path,
    title: str,
    label: str = "",
    distance_m: Sequence[float] | None = None,
) -> Path:
    """Guidance force magnitude felt by the operator over time (Fig. 7c); optionally the distance of
    the master to its target on a second axis [mm]."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(t_s, force_N, label=label or None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|f| [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if distance_m is not None:
        twin = ax.twinx()
        twin.plot(t_s, np.asarray(distance_m) * 1e3, color="C1", ls="--", label="distance to target")
        twin.set_ylabel("distance to target [mm]", color="C1")
    if label:
        ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def plot_cost_map(
    n: Array, alpha: Array, H: Array, path: Path, title: str, marks: dict[str, Sequence[float]] | None = None
) -> Path:
    """Heat map of H(n, alpha) (n across, alpha up), infeasible cells hatched grey."""
    fig, ax = plt.subplots(figsize=(6.8, 5.0))
    Hm = np.ma.masked_invalid(np.where(np.isfinite(H), H, np.nan)).T  # rows: alpha
    ax.set_facecolor("0.75")
    finite = H[np.isfinite(H)]
    vmax = float(np.percentile(finite, 95)) if finite.size else 1.0
    mesh = ax.pcolormesh(n, np.degrees(alpha), Hm, shading="nearest", cmap="viridis", vmax=vmax)
    fig.colorbar(mesh, ax=ax, label="H(z) (grey: infeasible)")
    for (label, z), style in zip((marks or {}).items(), ("r*", "wo", "c^", "m+"), strict=False):
        ax.plot(z[0], np.degrees(z[1]), style, ms=11, label=label)
    if marks:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("n (tail -> tip)")
    ax.set_ylabel("alpha [deg]")
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)
