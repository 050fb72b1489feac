"""What app.services.runtime does to a service process: CPU placement and real-time scheduling, garbage
collection paced by its loop, and stopping when the process that started it dies.

Placement changes the process it runs in, so each case runs in a fresh interpreter and reports back what the
kernel says about every one of its threads (not what the placement claims).
"""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import time
from typing import Any

import pytest

from app.services.runtime import GcPacer, _layout_cpus

_PROBE = """
import json, os, sys, threading
from app.services.runtime import place_process
from app.services.settings import Settings

if {drop_root}:
    os.setgid(65534)
    os.setuid(65534)  # nobody: no SCHED_FIFO, no negative nice
started = threading.Event()
early = threading.Thread(target=started.wait, daemon=True)  # a thread that exists before the placement
early.start()
placement = place_process({name!r}, Settings(realtime={realtime}, cpu_layout={layout!r}))
late = threading.Thread(target=started.wait, daemon=True)  # one started after it: inherits it
late.start()
threads = {{}}
for tid in (threading.get_native_id(), early.native_id, late.native_id):
    threads[tid] = {{"policy": os.sched_getscheduler(tid), "nice": os.getpriority(os.PRIO_PROCESS, tid),
                     "cpus": sorted(os.sched_getaffinity(tid))}}
started.set()
print(json.dumps({{"describe": placement.describe(), "cpus": placement.cpus, "scheduling": placement.scheduling,
                   "notes": list(placement.notes), "threads": list(threads.values())}}))
"""


def _probe(name: str, *, realtime: bool, layout: str, drop_root: bool = False) -> dict[str, Any]:
    code = _PROBE.format(name=name, realtime=realtime, layout=layout, drop_root=drop_root)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def test_layouts_give_the_1khz_services_their_own_cpus() -> None:
    cpus = [0, 1, 2, 3]
    assert _layout_cpus("guidance", "split", cpus) == (3,)
    assert _layout_cpus("sim", "split", cpus) == (2,)
    assert _layout_cpus("optimiser", "split", cpus) is None  # anywhere: the FIFO services preempt it
    assert _layout_cpus("guidance", "isolated", cpus) == (3,)
    assert _layout_cpus("sim", "isolated", cpus) == (3,)
    assert _layout_cpus("dashboard", "isolated", cpus) == (0, 1, 2)
    assert _layout_cpus("guidance", "off", cpus) is None
    assert _layout_cpus("guidance", "split", [0]) is None  # one CPU: nothing to split


def test_off_changes_nothing() -> None:
    result = _probe("guidance", realtime=False, layout="off")
    assert result["cpus"] is None and result["scheduling"] == "default" and not result["notes"]
    assert all(t["policy"] == os.SCHED_OTHER for t in result["threads"])


def test_a_service_that_is_not_1khz_gets_no_priority() -> None:
    result = _probe("optimiser", realtime=True, layout="split")
    assert result["scheduling"] == "default" and result["cpus"] is None
    assert all(t["policy"] == os.SCHED_OTHER for t in result["threads"])


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the layouts need two CPUs")
def test_the_guidance_is_placed_in_every_thread_as_reported() -> None:
    result = _probe("guidance", realtime=True, layout="split")
    last = sorted(os.sched_getaffinity(0))[-1]
    assert result["cpus"] == [last]
    assert all(t["cpus"] == [last] for t in result["threads"])  # the early thread too
    if result["scheduling"].startswith("SCHED_FIFO"):
        assert all(t["policy"] == os.SCHED_FIFO for t in result["threads"])
    elif result["scheduling"].startswith("nice"):
        assert all(t["nice"] < 0 for t in result["threads"])
    else:  # neither permitted here: both refusals are reported
        assert any("SCHED_FIFO refused" in n for n in result["notes"]) and len(result["notes"]) >= 2
    assert result["describe"].startswith(f"CPU {last}, ")


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop to an unprivileged user")
def test_without_privileges_it_falls_back_and_says_why() -> None:
    result = _probe("sim", realtime=True, layout="off", drop_root=True)
    assert result["scheduling"] == "default"
    assert any("SCHED_FIFO refused" in n for n in result["notes"])
    assert any("nice -10 refused" in n for n in result["notes"])
    assert all(t["policy"] == os.SCHED_OTHER for t in result["threads"])
    assert "refused" in result["describe"]


class _Cycle:
    def __init__(self) -> None:
        self.me = self


@pytest.fixture
def paced() -> Any:
    was_enabled = gc.isenabled()
    yield
    gc.unfreeze()
    if was_enabled:
        gc.enable()


def test_the_pacer_collects_only_in_idle_time(paced: None) -> None:
    pacer = GcPacer(young_every=10, full_every_s=1e9, min_idle_s=1e-3)
    pacer.start()
    assert not gc.isenabled()
    for _ in range(50):
        pacer.after_period(0.0, 1e-4)  # the next period is 0.1 ms away: never collect
    assert pacer.collections == 0
    for _ in range(1000):
        _Cycle()  # garbage only the cyclic collector can free
    assert gc.get_count()[0] >= 1000
    pacer.after_period(0.0, 1.0)  # overdue and idle: collects the young generations
    assert pacer.collections == 1 and gc.get_count()[0] < 1000
    assert pacer.config_values()["gc_collections"] == 1
    for _ in range(9):
        pacer.after_period(0.0, 1.0)
    assert pacer.collections == 1  # the next one after young_every more periods
    pacer.after_period(0.0, 1.0)
    assert pacer.collections == 2


def test_the_pacer_runs_a_full_collection_when_due(paced: None) -> None:
    pacer = GcPacer(young_every=10**9, full_every_s=0.0, min_idle_s=0.0)
    pacer.start()
    pacer.after_period(1e12, 1e12)  # far past the full collection's due time
    assert pacer.collections == 1 and pacer.max_pause_s >= 0.0


_ORPHAN = """
import subprocess, sys, time
service = ("import sys; from app.services.runtime import run_service; from app.services.settings import Settings; "
           "sys.exit(run_service('sim', Settings(connect=sys.argv[1]), lambda ctx: ctx.stop.wait()))")
child = subprocess.Popen([sys.executable, "-c", service, sys.argv[1]], stderr=subprocess.PIPE, text=True)
for line in child.stderr:
    if "up, connected to" in line:  # past run_service's start-up: it has asked to stop with its parent
        break
print(child.pid, flush=True)
time.sleep(600)
"""


def test_a_service_stops_when_its_launcher_is_killed() -> None:
    # SIGKILL leaves the launcher no chance to stop its service; the service, connected to a live router,
    # would otherwise run on as an orphan.
    from app.bus.session import free_tcp_port, start_router, tcp_endpoint

    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    with start_router(endpoint):
        launcher = subprocess.Popen([sys.executable, "-c", _ORPHAN, endpoint], stdout=subprocess.PIPE, text=True)
        assert launcher.stdout is not None
        service_pid = int(launcher.stdout.readline())
        launcher.kill()
        launcher.wait(10)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                os.kill(service_pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.05)
        os.kill(service_pid, signal.SIGKILL)
    raise AssertionError("the service outlived its launcher")
