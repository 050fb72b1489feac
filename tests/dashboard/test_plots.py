"""Live plots: the series (pure) and the charts of the running dashboard fed from a real bus."""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser

from app.bus.schemas import Branch, GuidanceState, Iterate, JsonCodec, Optimum, StitchOutcome, StitchTrace
from app.bus.session import EVENT, STATE, declare_publisher, free_tcp_port
from app.dashboard.plots import (
    COST_PLOT_PERIOD_S,
    FORCE_PLOT_PERIOD_S,
    LivePlots,
    RollingSeries,
    cost_series,
    joint_series,
    speed_series,
)
from app.dashboard.service import Dashboard
from app.services.harness import HeadlessSystem
from tests.dashboard.support import wait_until

TRACE = StitchTrace(
    t_s=[0.0, 0.5, 1.0],
    q=[(0.0, 0.0, 0.10, 0.0, 0.0, 0.0), (0.5, -0.5, 0.15, 1.0, 0.2, -0.2), (1.0, -1.0, 0.20, 2.0, 0.4, -0.4)],
    speed=[(0.0,) * 6, (1.0, 1.0, 0.1, 2.0, 0.4, 0.4), (1.0, 1.0, 0.1, 2.0, 0.4, 0.4)],
    lower=(-1.0, -1.0, 0.0, -2.0, -1.0, -1.0),
    upper=(1.0, 1.0, 0.2, 2.0, 1.0, 1.0),
)


def test_rolling_series_keeps_the_window_and_the_peaks() -> None:
    series = RollingSeries(window_s=10.0, max_points=50)
    for k in range(1200):  # 20 s at 60 Hz
        series.push(k / 60.0, 1.0)
    series.push(19.0, float("nan"))  # dropped, not drawn as a spike
    series.push(19.5, 0.0)
    t, v = series.arrays(now_s=1199 / 60.0)
    assert len(t) == 50 and t.min() >= -10.0 and t.max() <= 0.0
    peak = RollingSeries(window_s=10.0, max_points=10)
    for k in range(600):
        peak.push(k / 60.0, 7.5 if k == 301 else 1.0)
    _, v = peak.arrays(now_s=599 / 60.0)
    assert len(v) == 10 and v.max() == 7.5  # the one-sample peak survives thinning 60:1


def test_series_of_an_optimum_and_a_stitch() -> None:
    k, H = cost_series([Iterate(z=(0.0, 0.0), H=3.0), Iterate(z=(0.0, 0.1), H=2.5)])
    assert k.tolist() == [0.0, 1.0] and H.tolist() == [3.0, 2.5]
    t, q = joint_series(TRACE)
    assert t.tolist() == [0.0, 0.5, 1.0]
    assert np.allclose(q[0], [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]) and np.allclose(q[2], [1.0, 0.0, 1.0, 1.0, 0.7, 0.3])
    _, speed = speed_series(TRACE)
    assert speed.shape == (3, 6) and speed[1, 3] == 2.0


def test_charts_receive_force_cost_and_stitch_data(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live
    app = system.keys.app
    plots = dash.plots
    with (
        declare_publisher(system.session, app.guidance_view, JsonCodec(GuidanceState), qos=STATE) as guidance,
        declare_publisher(system.session, app.optimiser_optimum, JsonCodec(Optimum), qos=EVENT) as optimum,
        declare_publisher(system.session, app.stitch_outcome, JsonCodec(StitchOutcome), qos=EVENT) as outcome,
    ):
        assert guidance.wait_for_subscribers(5.0) and optimum.wait_for_subscribers(5.0)
        redraws = dict(plots.redraws)

        def force_drawn() -> bool:
            guidance.put(
                GuidanceState(
                    stamp=time.time(),
                    seq=1,
                    enabled=True,
                    fault=None,
                    wrench=(1.2, -1.6, 0.0, 0.0, 0.0, 0.01),  # |f| = 2 N
                    distance_m=0.01,
                    force_cap_N=2.5,
                    torque_cap_Nm=0.1,
                )
            )
            data = plots.force_plot.data
            return plots.redraws["force"] > redraws["force"] and bool(np.any(np.isclose(data[1], 2.0)))

        wait_until(force_drawn, 10.0, "the force chart")
        assert np.all(plots.force_plot.data[2] == 2.5) and np.all(plots.force_plot.data[0] <= 0.0)
        history = [Iterate(z=(0.0, 0.01 * k), H=4.0 - 0.5 * k) for k in range(5)]
        optimum.put(
            Optimum(
                stamp=time.time(),
                feasible=True,
                z_star=history[-1].z,
                H=history[-1].H,
                branch=Branch(jaw_flipped=False, roll_turns=0),
                history=history,
            )
        )
        wait_until(lambda: plots.redraws["cost"] > redraws["cost"], 10.0, "the cost chart")
        assert plots.cost_plot.data[0].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert plots.cost_plot.data[1].tolist() == [4.0, 3.5, 3.0, 2.5, 2.0]
        outcome.put(
            StitchOutcome(
                stamp=time.time(),
                success=True,
                z=(0.5, 0.0),
                max_tracking_error_m=1e-4,
                max_orientation_error_rad=1e-3,
                joint_limit_hit=False,
                min_limit_margin=0.0,
                min_limit_margin_joint=2,
                peak_joint_speed_rad_s=2.0,
                peak_joint_speed_joint=4,
                trace=TRACE,
            )
        )
        # the tick thread draws the joint chart, then the speed chart: wait for the last of the two
        wait_until(lambda: plots.redraws["speeds"] > redraws["speeds"], 10.0, "the stitch charts")
        data = plots.joint_plot.data
        assert len(data) == 9 and np.allclose(data[2], [0.5, 0.25, 0.0])  # q2 from mid-range to its lower limit
        assert np.all(data[7] == 0.0) and np.all(data[8] == 1.0)  # the limits
        assert np.allclose(plots.speed_plot.data[4], [0.0, 2.0, 2.0])
        assert "min limit margin 0.0% (q2)" in dash.grasp_status.content


@pytest.mark.parametrize("kind", ["force", "cost"])
def test_redraws_are_rate_limited_on_the_tick(kind: str) -> None:
    """At most one redraw per period however often data arrives (ticks on a simulated clock, real viser)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_tcp_port(), verbose=False)
    try:
        plots = LivePlots(server.gui)
        period = FORCE_PLOT_PERIOD_S if kind == "force" else COST_PLOT_PERIOD_S
        for now in np.arange(0.0, 2.0, 1.0 / 60.0):
            if kind == "force":
                plots.push_force(float(now), (1.0, 0.0, 0.0), 3.0)
            else:
                plots.show_optimum([Iterate(z=(0.0, 0.0), H=float(now))])
            plots.tick(float(now))
        assert plots.redraws[kind] == pytest.approx(2.0 / period, abs=1)
    finally:
        server.stop()
