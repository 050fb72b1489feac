"""The study's summary per strategy, from the stitches' outcomes (:meth:`StitchOutcome.as_dict`).

Re-grasp rates carry a 95 % Wilson score interval (E. B. Wilson, "Probable inference, the law of
succession, and statistical inference", J. Am. Stat. Assoc. 22, 1927): unlike the normal approximation it
stays inside [0, 1] and keeps its coverage at rates near 0 or 1 and at small counts, which a per-needle
breakdown has. H relative to the grid's best is H / H(grid64) on the stitches where both are feasible
(H > 0: both terms of eqs. 8-10 are positive).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["WILSON_Z_95", "rate_block", "summarise", "summarise_trainee", "wilson_interval"]

WILSON_Z_95 = 1.959963984540054  # the standard normal's 97.5 % quantile: a two-sided 95 % interval
REFERENCE_STRATEGY = "grid64"


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z_95) -> tuple[float, float] | None:
    """Wilson's score interval of a binomial proportion; None for no trials."""
    if trials <= 0:
        return None
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1.0 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_block(flags: Sequence[bool]) -> dict[str, Any]:
    k, n = int(sum(flags)), len(flags)
    interval = wilson_interval(k, n)
    return {
        "regrasps": k,
        "stitches": n,
        "rate": k / n if n else None,
        "ci95": list(interval) if interval else None,
    }


def _quantiles(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p95": None}
    arr = np.asarray(values, dtype=float)
    return {"median": float(np.median(arr)), "p95": float(np.percentile(arr, 95))}


def _strategy_summary(name: str, outcomes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    rows = [(o, next(r for r in o["rows"] if r["strategy"] == name)) for o in outcomes]
    ref = {o["index"]: next(r for r in o["rows"] if r["strategy"] == REFERENCE_STRATEGY) for o in outcomes}
    solvable = [r["regrasp_needed"] for o, r in rows if o["oracle"]["solvable"] is True]
    ratios = [
        r["H"] / ref[o["index"]]["H"]
        for o, r in rows
        if r["H"] is not None and ref[o["index"]]["H"] is not None and ref[o["index"]]["H"] > 0.0
    ]
    speeds = [r["peak_joint_speed_rad_s"] for _, r in rows if r["peak_joint_speed_rad_s"] is not None]
    times = [r["planning_time_s"] for _, r in rows if r["planning_time_s"] is not None]
    needles = sorted({o["needle"] for o in outcomes})
    return {
        "strategy": name,
        **rate_block([r["regrasp_needed"] for _, r in rows]),
        "on_solvable": rate_block(solvable),
        "H_over_grid64": {**_quantiles(ratios), "stitches": len(ratios)},
        "peak_joint_speed_p95_rad_s": _quantiles(speeds)["p95"],
        "planning_time_s": _quantiles(times),
        "per_needle": {
            needle: rate_block([r["regrasp_needed"] for o, r in rows if o["needle"] == needle]) for needle in needles
        },
    }


def summarise(outcomes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per strategy (in the rows' order) and the oracle's counts."""
    if not outcomes:
        return {"strategies": [], "oracle": rate_block([])}
    names = [r["strategy"] for r in outcomes[0]["rows"]]
    solvable = [o["oracle"]["solvable"] for o in outcomes]
    return {
        "strategies": [_strategy_summary(name, outcomes) for name in names],
        "oracle": {
            "stitches": len(outcomes),
            "solvable": sum(s is True for s in solvable),
            "unsolvable": sum(s is False for s in solvable),
            "undecided": sum(s is None for s in solvable),
            "executions": sum(int(o["oracle"]["executions"]) for o in outcomes),
            "plan_rejected": sum(int(o["oracle"]["plan_rejected"]) for o in outcomes),
        },
    }


def _paired_difference(unguided: Sequence[bool | None], guided: Sequence[bool | None]) -> dict[str, Any]:
    """Re-grasp rate without guidance minus with, from the discordant pairs: b episodes need a re-grasp only
    without guidance, c only with it; d = (b - c) / n with the Wald interval of a paired difference,
    se = sqrt(b + c - (b - c)^2 / n) / n."""
    pairs = [(bool(u), bool(g)) for u, g in zip(unguided, guided, strict=True) if u is not None and g is not None]
    n = len(pairs)
    b = sum(u and not g for u, g in pairs)
    c = sum(g and not u for u, g in pairs)
    if n == 0:
        return {"difference": None, "ci95": None, "pairs": 0, "only_unguided": 0, "only_guided": 0}
    d = (b - c) / n
    se = math.sqrt(max(b + c - (b - c) ** 2 / n, 0.0)) / n
    ci = [d - WILSON_Z_95 * se, d + WILSON_Z_95 * se]
    return {"difference": d, "ci95": ci, "pairs": n, "only_unguided": b, "only_guided": c}


def _run_summary(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    def values(key: str) -> list[float]:
        return [r[key] for r in runs if r[key] is not None]

    return {
        **rate_block([r["regrasp_needed"] for r in runs if r["regrasp_needed"] is not None]),
        "accepted": sum(bool(r.get("accepted")) for r in runs),
        "errors": sum(r["error"] is not None for r in runs),
        "time_to_grasp_s": _quantiles(values("time_to_grasp_s")),
        "peak_force_N": _quantiles(values("peak_force_N")),
        "z_error": _quantiles(values("z_error")),
    }


def summarise_trainee(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """With and without guidance, and the paired difference of their re-grasp rates."""
    guided = [e["guided"] for e in episodes]
    unguided = [e["unguided"] for e in episodes]
    return {
        "guided": _run_summary(guided),
        "unguided": _run_summary(unguided),
        "paired": _paired_difference([u["regrasp_needed"] for u in unguided], [g["regrasp_needed"] for g in guided]),
    }
