"""At start-up the guidance waits for its inputs and latches nothing: a real guidance process on its own bus,
first with no robot at all, then with the MTM state alone, then with both arms' state (no operating state:
it is then not ready, and still nothing latched)."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from app.bus.cdr import EMPTY, JOINT_STATE, POSE_STAMPED
from app.bus.counters import MessageCounters
from app.bus.keys import AppKeys, RobotKeys
from app.bus.messages import EmptyMsg, JointStateMsg, PoseMsg, Stamp
from app.bus.schemas import GuidanceState, JsonCodec
from app.bus.session import STATE, declare_publisher, declare_subscriber
from app.control.guidance_machine import FaultKind
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.kinematics.se3 import make_transform
from app.models import load_mtm
from app.services.runtime import pace
from tests.services.support import START_TIMEOUT_S, Inbox, ServiceProcess

ROBOT, APP = RobotKeys(), AppKeys()
STATE_RATE_HZ = 200.0
WAIT_PERIODS = 300  # loop periods watched in each phase: ten times the 30 ms a gap may last before it latches


def _play(session: zenoh.Session, stop: threading.Event, with_psm: threading.Event) -> None:
    names = tuple(j.name for j in load_mtm().joints)
    q = np.radians(np.array(NOMINAL_Q_MTM_DEG))
    mtm = declare_publisher(session, ROBOT.mtm_measured_js, JOINT_STATE, qos=STATE)
    psm = declare_publisher(session, ROBOT.psm_measured_cp, POSE_STAMPED, qos=STATE)
    pose = PoseMsg.from_transform(
        make_transform(np.eye(3), [0.01, -0.02, -0.12]), stamp=Stamp.now(), frame_id=ROBOT.frame_of("psm_measured_cp")
    )
    deadline = 0.0
    while not stop.is_set():
        mtm.put(JointStateMsg(stamp=Stamp.now(), name=names, position=q, velocity=np.zeros(7)))
        if with_psm.is_set():
            psm.put(pose)
        deadline = pace(1.0 / STATE_RATE_HZ, deadline)
    mtm.close()
    psm.close()


@pytest.fixture(scope="module")
def service(endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    rates = {"NEEDLEGUIDE_STATE_RATE_HZ": str(STATE_RATE_HZ), "NEEDLEGUIDE_PSM_STATE_RATE_HZ": str(STATE_RATE_HZ)}
    process = ServiceProcess("guidance", endpoint, tmp_path_factory.mktemp("guidance-start"), env=rates)
    yield process
    assert process.stop() == 0, process.log()


def _window(states: Inbox[GuidanceState], after: int) -> list[GuidanceState]:
    _, first = states.wait_for(lambda s: True, START_TIMEOUT_S, after=after)
    states.wait_for(lambda s: s.seq >= first.seq + WAIT_PERIODS, after=after)
    return [s for _, s in states.items[after:]]


def test_until_the_first_samples_it_waits_and_latches_nothing(client: zenoh.Session, service: ServiceProcess) -> None:
    counters = MessageCounters()
    states: Inbox[GuidanceState] = Inbox()
    holds: Inbox[EmptyMsg] = Inbox()
    subs = [
        declare_subscriber(client, APP.guidance_state, JsonCodec(GuidanceState), states, counters=counters),
        declare_subscriber(client, ROBOT.mtm_hold, EMPTY, holds, counters=counters),
    ]
    stop = threading.Event()
    try:
        nothing = _window(states, 0)
        assert {s.fault for s in nothing} == {"waiting for MTM state and PSM state"}
        assert {s.fault_kind for s in nothing} == {FaultKind.WAITING}
        with_psm = threading.Event()
        player = threading.Thread(target=_play, args=(client, stop, with_psm), daemon=True)
        player.start()
        index, _ = len(states), states.wait_for(lambda s: s.fault == "waiting for PSM state", after=len(states))
        assert {s.fault_kind for s in _window(states, index)} == {FaultKind.WAITING}
        assert len(holds) == 0, service.log()  # the master was never told to hold while waiting
        with_psm.set()
        _, first = states.wait_for(lambda s: s.fault_kind != FaultKind.WAITING, after=len(states))
        assert first.latched_faults == 0 and first.fault_kind in (FaultKind.NOT_READY, FaultKind.DROPOUT)
    finally:
        stop.set()
        for sub in subs:
            sub.close()
