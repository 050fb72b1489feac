"""The grasp service's referee in this process, on a real Zenoh session, so a test can read its counters;
and the optimum it defaults a "Run stitch" to. Shared by tests/services and tests/api."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from app.bus.schemas import Branch, CostDefinition, JsonCodec, Optimum
from app.bus.session import EVENT, declare_alive, declare_publisher, open_session
from app.grasp import GraspProblem
from app.optimiser import projected_gradient_descent
from app.services.grasp import GraspReferee
from app.services.runtime import ServiceContext
from app.services.settings import Settings

SCENARIO = "sh26-port"  # z* of this scenario stitches without limit contact or near-singular speed
Z_START = (0.2, -0.4)  # near z* = [0.15, -0.366] inside the 26 mm needle's usable range


@contextmanager
def running_referee(endpoint: str, scenario: str = SCENARIO) -> Iterator[GraspReferee]:
    """The grasp service's subscriptions and workers on their own session, alive as ``grasp`` on the bus."""
    settings = Settings(scenario=scenario, connect=endpoint)
    with open_session(connect=endpoint) as session:
        ctx = ServiceContext(
            name="grasp", settings=settings, session=session, keys=settings.bus_keys(), log=logging.getLogger("grasp")
        )
        token = declare_alive(session, ctx.keys.app, "grasp")
        referee = GraspReferee(ctx, GraspProblem.from_name(scenario))
        workers = referee.start()
        try:
            yield referee
        finally:
            ctx.stop.set()
            for worker in workers:
                worker.join(timeout=10.0)
            for closer in reversed(ctx.closers):
                closer()
            token.undeclare()


def z_star(problem: GraspProblem) -> np.ndarray:
    return np.asarray(projected_gradient_descent(problem.cost, Z_START).z, dtype=float)


def publish_optimum(
    session: Any, referee: GraspReferee, z: np.ndarray, timeout_s: float = 10.0, cost: CostDefinition | None = None
) -> None:
    """One feasible optimum at ``z`` (of the H ``cost`` defines), as the optimiser publishes it; returns once
    ``referee`` holds it."""
    publisher = declare_publisher(session, referee.ctx.keys.app.optimiser_optimum, JsonCodec(Optimum), qos=EVENT)
    optimum = Optimum(
        stamp=time.time(),
        feasible=True,
        z_star=(float(z[0]), float(z[1])),
        H=0.1,
        branch=Branch(jaw_flipped=False, roll_turns=0),
        cost=cost,
    )
    deadline = time.monotonic() + timeout_s
    try:
        while not _holds(referee, z):
            if time.monotonic() > deadline:
                raise AssertionError(f"the referee did not receive the optimum within {timeout_s} s")
            publisher.put(optimum)
            time.sleep(0.05)  # the next try, not a wait for the result: the loop ends on the referee's state
    finally:
        publisher.close()


def _holds(referee: GraspReferee, z: np.ndarray) -> bool:
    held = referee.z_star()
    return held is not None and bool(np.allclose(held, z))
