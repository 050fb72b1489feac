"""Shared fixtures: real descriptions, real Pinocchio models, seeded random numbers."""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.grasp import GraspProblem
from app.kinematics import PsmKinematics
from app.models import build_psm_model, load_psm

# The service processes the tests start (and the campaign rigs) run the robot streams and the guidance
# loop at 250 Hz unless the environment says otherwise: the CI machines are two slow shared cores (a
# simulated period 0.2-0.4 ms, `python -m app.sim.step_bench`) that also run the other test worker, and at
# 1 kHz the real-time services alone fill them and starve the grasp service, the front door and the
# browser. What these tests check (messages, faults, records, pages) does not depend on the rate; the
# 1 kHz loop is measured by `needleguide bench bus` and tested where it is named (tests/services).
# `NEEDLEGUIDE_STATE_RATE_HZ=1000 NEEDLEGUIDE_GUIDANCE_RATE_HZ=1000 python -m pytest` runs them at 1 kHz.
TEST_ROBOT_RATE_HZ = "250"
for _rate in ("NEEDLEGUIDE_STATE_RATE_HZ", "NEEDLEGUIDE_GUIDANCE_RATE_HZ"):
    os.environ.setdefault(_rate, TEST_ROBOT_RATE_HZ)
# And without SCHED_FIFO: the simulator's MTM plant steps at 1 kHz whatever the stream's rate (~60 % of a CPU
# here, with ~20 % of the CPUs stolen by the host), and a real-time process that runs late back to back never
# yields, so the default-priority processes beside it (the grasp service, the front door, Chromium) got no
# CPU for seconds. The placement itself is tested in tests/services/test_service_process.py; the bench
# (`needleguide bench bus`) runs real-time. `NEEDLEGUIDE_REALTIME=true` runs the tests real-time.
os.environ.setdefault("NEEDLEGUIDE_REALTIME", "false")


@pytest.fixture(scope="session")
def psm_desc():  # type: ignore[no-untyped-def]
    return load_psm()


@pytest.fixture(scope="session")
def kin(psm_desc):  # type: ignore[no-untyped-def]
    return PsmKinematics.from_description(psm_desc)


@pytest.fixture(scope="session")
def psm_model(psm_desc):  # type: ignore[no-untyped-def]
    return build_psm_model(psm_desc)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def exp1() -> GraspProblem:
    return GraspProblem.from_name("paper-exp1")


@pytest.fixture(scope="session")
def port() -> GraspProblem:
    return GraspProblem.from_name("sh26-port")


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    """Configurations inside the dVRK limits, away from the RCM."""
    lo = np.array([-1.5, -0.9, 0.03, -4.4, -1.35, -1.35])
    hi = np.array([1.5, 0.9, 0.24, 4.4, 1.35, 1.35])
    return rng.uniform(lo, hi, size=(n, 6))


_SYSTEM_DIRS = ("services", "api", "dashboard", "browser", "campaign")
# Timed streams outside those rooms: beside a whole system's real-time processes they would be starved.
_SYSTEM_TESTS = ("tests/bus/test_pubsub.py::test_one_kilohertz_stream_loses_nothing",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests that run real service processes share one xdist worker (``--dist loadgroup``): two whole
    systems at once on a 2-core machine starve each other's 1 kHz loops; the pure tests fill the other."""
    for item in items:
        parts = item.path.parts
        in_room = "tests" in parts and parts[parts.index("tests") + 1] in _SYSTEM_DIRS
        if in_room or any(item.nodeid.endswith(name) for name in _SYSTEM_TESTS):
            item.add_marker(pytest.mark.xdist_group("system"))
