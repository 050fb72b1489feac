"""``needleguide bench bus``: the guidance loop's timing on the running system, measured on the bus.

Starts the headless system (simulated dVRK at 1 kHz, optimiser, guidance), switches guidance on, sends
the simulated hand to a grasp, keeps the optimiser busy with needle nudges, and for ``duration_s``
records every ``needleguide/guidance/state``. Figures:

- latency from the MTM state's publication (its header stamp) to the command computed from it (the
  guidance state's stamp, taken as the command goes out), p50/p99/p99.9/max;
- the same inside the guidance process (sample arrival to command publish);
- the missed-deadline fraction of the guidance loop (its own count) and watchdog faults;
- messages lost: gaps in the guidance states' sequence numbers as received here.

All figures come from one run; the machine is shared, so read them as what this machine did then.
"""

from __future__ import annotations

import itertools
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.bus.schemas import GuidanceState, JsonCodec, NeedleNudge, Optimum, SimHand
from app.services.harness import HeadlessSystem
from app.services.settings import Settings

__all__ = ["BUS_TARGETS", "run_bus_benchmark"]

BUS_TARGETS = {"latency_p99_s": 2e-3, "latency_p999_s": 5e-3, "missed_deadline_fraction": 1e-3, "messages_lost": 0}


@dataclass
class _Collector:
    states: list[tuple[float, GuidanceState]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    recording: bool = False

    def __call__(self, received: Any) -> None:
        if self.recording:
            with self.lock:
                self.states.append((time.time(), received.message))


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "p999": None, "max": None, "count": 0}
    arr = np.asarray(values)
    return {
        "p50": float(np.quantile(arr, 0.5)),
        "p99": float(np.quantile(arr, 0.99)),
        "p999": float(np.quantile(arr, 0.999)),
        "max": float(arr.max()),
        "count": len(values),
    }


def run_bus_benchmark(
    *, duration_s: float = 10.0, scenario: str = "sh26-port", stale_periods: int = 3
) -> dict[str, Any]:
    settings = Settings(scenario=scenario, stale_periods=stale_periods)
    collector = _Collector()
    with HeadlessSystem(settings, services=("sim", "optimiser", "guidance")) as system:
        from app.bus.session import EVENT, declare_publisher, declare_subscriber

        app = system.keys.app
        optimum = system.wait_for(app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible, 60.0)
        sub = declare_subscriber(
            system.session, app.guidance_state, JsonCodec(GuidanceState), collector, counters=system.counters
        )
        system.engage_guidance(20.0)
        assert optimum.z_star is not None
        hand_z = (min(1.0, optimum.z_star[0] + 0.05), optimum.z_star[1])
        system.publish(app.sim_hand, JsonCodec(SimHand), SimHand(stamp=time.time(), z=hand_z, reach_duration_s=2.0))
        nudge = declare_publisher(system.session, app.command("needle_nudge"), JsonCodec(NeedleNudge), qos=EVENT)
        print(f"[bench bus] recording {duration_s:g} s", file=sys.stderr, flush=True)
        collector.recording = True
        end = time.monotonic() + duration_s
        k = 0
        while time.monotonic() < end:  # keep the optimiser busy: a 0.5 mm nudge every 100 ms
            sign = 1.0 if k % 2 == 0 else -1.0
            nudge.put(
                NeedleNudge(stamp=time.time(), translation_m=(sign * 5e-4, 0.0, 0.0), rotation_rad=(0.0, 0.0, 0.0))
            )
            k += 1
            time.sleep(0.1)
        collector.recording = False
        nudge.close()
        sub.close()
    with collector.lock:
        states = [s for _, s in collector.states]
    return {**_figures(states, duration_s, k), "stale_periods": stale_periods, "scenario": scenario}


def _figures(states: list[GuidanceState], duration_s: float, nudges: int) -> dict[str, Any]:
    seqs = [s.seq for s in states]
    lost = int(sum(max(0, b - a - 1) for a, b in itertools.pairwise(seqs)))
    with_stats = [s for s in states if s.stats is not None]
    full = [s.stamp - s.stats.input_stamp for s in with_stats if s.stats and s.stats.input_stamp is not None]
    inner = [s.stats.latency_s for s in with_stats if s.stats and s.stats.latency_s is not None]
    misses = loops = 0
    if len(with_stats) >= 2:
        first, last = with_stats[0].stats, with_stats[-1].stats
        assert first is not None and last is not None
        misses, loops = last.deadline_misses - first.deadline_misses, last.loops - first.loops
    faults = sum(1 for a, b in itertools.pairwise(states) if a.fault is None and b.fault is not None)
    return {
        "duration_s": duration_s,
        "states_received": len(states),
        "state_rate_hz": len(states) / duration_s,
        "latency_mtm_state_to_command_s": _percentiles([max(0.0, v) for v in full]),
        "latency_in_guidance_s": _percentiles(inner),
        "loop_periods": loops,
        "missed_deadlines": misses,
        "missed_deadline_fraction": misses / loops if loops else None,
        "messages_lost": lost,
        "faults_started": faults,
        "fault_reasons": sorted({(s.fault or "")[:60] for s in states if s.fault})[:5],
        "engaged_fraction": sum(1 for s in states if s.enabled) / len(states) if states else 0.0,
        "needle_nudges": nudges,
        "ui_running": False,  # the dashboard is not built yet
        "targets": BUS_TARGETS,
    }
