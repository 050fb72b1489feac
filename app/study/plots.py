"""The re-grasp study's PNGs: the re-grasp rate per strategy (all stitches and oracle-solvable ones, with
their 95 % Wilson intervals), per needle family, each strategy's H against the 64 x 64 grid's, and the
planning times on a log scale."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__ = ["study_plots"]


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bars(ax: Any, x: Any, blocks: Sequence[dict[str, Any]], width: float, label: str) -> None:
    rates = np.array([b["rate"] if b["rate"] is not None else np.nan for b in blocks]) * 100.0
    lo = np.array([b["ci95"][0] if b["ci95"] else np.nan for b in blocks]) * 100.0
    hi = np.array([b["ci95"][1] if b["ci95"] else np.nan for b in blocks]) * 100.0
    ax.bar(x, rates, width, label=label, yerr=[rates - lo, hi - rates], capsize=3)


def _rates(summary: dict[str, Any], path: Path) -> Path:
    strategies = summary["strategies"]
    x = np.arange(len(strategies))
    fig, ax = plt.subplots(figsize=(8, 4))
    _bars(ax, x - 0.2, strategies, 0.4, "all stitches")
    _bars(ax, x + 0.2, [s["on_solvable"] for s in strategies], 0.4, "oracle-solvable stitches")
    ax.set_xticks(x, [s["strategy"] for s in strategies])
    ax.set_ylabel("re-grasp needed [% of stitches]")
    ax.set_title("Re-grasp rate per strategy (95 % Wilson intervals)")
    ax.legend()
    return _save(fig, path)


def _per_needle(summary: dict[str, Any], path: Path) -> Path:
    strategies = summary["strategies"]
    needles = sorted(strategies[0]["per_needle"])
    x = np.arange(len(needles))
    width = 0.8 / len(strategies)
    fig, ax = plt.subplots(figsize=(9, 4))
    for k, s in enumerate(strategies):
        _bars(ax, x - 0.4 + (k + 0.5) * width, [s["per_needle"][n] for n in needles], width, s["strategy"])
    ax.set_xticks(x, needles)
    ax.set_ylabel("re-grasp needed [% of stitches]")
    ax.set_title("Re-grasp rate per needle family")
    ax.legend(fontsize=8, ncol=3)
    return _save(fig, path)


def _h_vs_grid(outcomes: Sequence[dict[str, Any]], names: Sequence[str], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 5.5))
    ref = [next(r for r in o["rows"] if r["strategy"] == "grid64")["H"] for o in outcomes]
    for name in names:
        if name == "grid64":
            continue
        own = [next(r for r in o["rows"] if r["strategy"] == name)["H"] for o in outcomes]
        pairs = np.array([(g, h) for g, h in zip(ref, own, strict=True) if g is not None and h is not None])
        if len(pairs):
            ax.scatter(pairs[:, 0], pairs[:, 1], s=8, alpha=0.6, label=name)
    finite = [g for g in ref if g is not None]
    if finite:
        span = [min(finite), max(finite)]
        ax.plot(span, span, "k--", lw=1, label="equal to grid64")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("H of the 64 x 64 grid's best cell")
    ax.set_ylabel("H of the strategy's grasp")
    ax.set_title("H against the grid's best (feasible grasps)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def _planning(outcomes: Sequence[dict[str, Any]], names: Sequence[str], path: Path) -> Path:
    planned = [
        n
        for n in names
        if any(r["planning_time_s"] is not None for o in outcomes for r in o["rows"] if r["strategy"] == n)
    ]
    data = [
        [r["planning_time_s"] for o in outcomes for r in o["rows"] if r["strategy"] == n and r["planning_time_s"]]
        for n in planned
    ]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(np.arange(1, len(planned) + 1), planned)
    ax.set_yscale("log")
    ax.set_ylabel("planning time [s]")
    ax.set_title("Planning time per stitch")
    return _save(fig, path)


def study_plots(summary: dict[str, Any], outcomes: Sequence[dict[str, Any]], directory: Path) -> list[Path]:
    names = [s["strategy"] for s in summary["strategies"]]
    return [
        _rates(summary, directory / "regrasp_rate.png"),
        _per_needle(summary, directory / "regrasp_per_needle.png"),
        _h_vs_grid(outcomes, names, directory / "H_vs_grid64.png"),
        _planning(outcomes, names, directory / "planning_time.png"),
    ]
