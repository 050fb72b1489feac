"""Before the optimiser's first optimum the panel says what it is waiting for; the first optimum clears it."""

from __future__ import annotations

import time

from app.bus.schemas import Branch, Iterate, JsonCodec, Optimum
from app.bus.session import EVENT, declare_publisher
from app.dashboard.service import WAITING_FOR_COSTMAP, WAITING_FOR_OPTIMUM, Dashboard
from app.services.harness import HeadlessSystem
from tests.dashboard.support import wait_until


def test_the_panel_waits_for_the_first_optimum_and_then_says_nothing(live: tuple[HeadlessSystem, Dashboard]) -> None:
    system, dash = live  # a bus with no optimiser: nothing has been solved
    assert dash.grasp_status.content == WAITING_FOR_OPTIMUM
    assert dash.legend.content == WAITING_FOR_COSTMAP
    assert "optimiser" in WAITING_FOR_OPTIMUM and "best grasp" in WAITING_FOR_OPTIMUM
    with declare_publisher(system.session, system.keys.app.optimiser_optimum, JsonCodec(Optimum), qos=EVENT) as pub:
        assert pub.wait_for_subscribers(5.0)
        step = Iterate(z=(0.1, 0.2), H=1.5)
        optimum = Optimum(
            stamp=time.time(),
            feasible=True,
            z_star=step.z,
            H=step.H,
            branch=Branch(jaw_flipped=False, roll_turns=0),
            history=[step],
        )

        def cleared() -> bool:
            pub.put(optimum)
            return dash.grasp_status.content == ""

        wait_until(cleared, 10.0, "the waiting line to go once an optimum arrived")
