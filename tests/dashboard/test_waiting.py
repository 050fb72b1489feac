"""Plain words on the panel: what it waits for before the first optimum, and the gains named for what they do
with the paper's symbol in the tooltip."""

from __future__ import annotations

import time

from app.bus.schemas import Branch, Iterate, JsonCodec, Optimum
from app.bus.session import EVENT, declare_publisher
from app.dashboard.roles import Role
from app.dashboard.service import WAITING_FOR_COSTMAP, WAITING_FOR_OPTIMUM, Dashboard
from app.services.harness import HeadlessSystem
from tests.dashboard.support import as_front_door, new_panel, wait_until
from tests.dashboard.wsclient import RawClient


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


def test_the_gains_are_named_in_plain_words_with_the_symbol_in_the_tooltip(
    live: tuple[HeadlessSystem, Dashboard],
) -> None:
    _system, dash = live
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("trainee")):
        panel = new_panel(dash, Role.TRAINEE, before)
        stiffness = panel.inputs["Kp_trans"]
        assert stiffness.label == "Pull strength, moving [N/m]"
        assert stiffness.hint.startswith("K_p trans")
        assert panel.inputs["M_rot"].label == "Hand inertia, turning [kg·m²]"
        assert "omega_n" in panel.derived.content and panel.derived.content.startswith("The pull settles at")
