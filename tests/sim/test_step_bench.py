"""The step micro-benchmark runs the real simulator at each rate asked for and reports a cost per rate."""

from __future__ import annotations

import math

from app.sim.step_bench import step_costs_us


def test_reports_a_positive_cost_per_rate() -> None:
    costs = step_costs_us("paper-exp1", [1000.0, 250.0], steps=8, repeats=2)
    assert set(costs) == {"1000", "250"}
    for figures in costs.values():
        assert math.isfinite(figures["min_us"]) and 0.0 < figures["min_us"] <= figures["median_us"]
