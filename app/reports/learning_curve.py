"""The learning curve of the training records: per trainee, each attempt in order against its figures.

Three panels share the attempt axis (1 = a trainee's first attempt): time to grasp [s], the cost ratio
H(z)/H(z*) (1, dashed, is the optimal grasp), and the position residual at acceptance [mm].
Attempts without a value (abandoned before grasping, interrupted) leave a gap rather than a zero. Built
with matplotlib's object API (no pyplot state), so concurrent requests of the front door do not share a
figure.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence

from matplotlib.figure import Figure

__all__ = ["PANELS", "learning_curve_png", "series_by_trainee"]

# (attribute of an attempt record, axis label)
PANELS: tuple[tuple[str, str], ...] = (
    ("time_to_grasp_s", "time to grasp [s]"),
    ("cost_ratio", "H(z) / H(z*)"),
    ("position_residual_mm", "residual at acceptance [mm]"),
)


def _value(record: object, name: str) -> float:
    value = getattr(record, name, None)
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else math.nan


def series_by_trainee(records: Iterable[object]) -> dict[str, dict[str, list[float]]]:
    """``{trainee: {panel attribute: values in attempt order}}``, attempts ordered by start time."""
    ordered = sorted(records, key=lambda r: (str(getattr(r, "trainee", "")), _value(r, "started_at")))
    series: dict[str, dict[str, list[float]]] = {}
    for record in ordered:
        columns = series.setdefault(str(getattr(record, "trainee", "")), {name: [] for name, _ in PANELS})
        for name, _ in PANELS:
            columns[name].append(_value(record, name))
    return series


def learning_curve_png(records: Sequence[object], *, title: str = "Learning curve") -> bytes:
    """The PNG of the learning curve of ``records`` (any number of trainees; none gives an empty frame)."""
    series = series_by_trainee(records)
    fig = Figure(figsize=(9.0, 7.0), dpi=100, layout="constrained")
    axes = fig.subplots(len(PANELS), 1, sharex=True)
    for ax, (name, label) in zip(axes, PANELS, strict=True):
        for trainee, columns in series.items():
            values = columns[name]
            attempts = range(1, len(values) + 1)
            ax.plot(attempts, values, marker="o", markersize=4, label=trainee)
        if name == "cost_ratio":
            ax.axhline(1.0, color="0.5", linewidth=0.8, linestyle="--")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("attempt (per trainee)")
    axes[0].set_title(title if series else f"{title}: no attempts yet")
    if series:
        axes[0].legend(loc="upper right", fontsize="small")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
