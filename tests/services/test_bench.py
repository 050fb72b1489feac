"""``needleguide bench bus``: its figures from recorded states, and one short run of the whole system with the UI.

Performance itself is not asserted (a shared, noisy 2-core machine): the run must produce every figure.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.bus.cdr import JOINT_STATE
from app.bus.errors import MessageRejected
from app.bus.messages import JointStateMsg, Stamp
from app.bus.schemas import GuidanceState, LoopStats
from app.services.bench import _figures, _HeaderStamp, _Operator, _stream_figures

ROOT = Path(__file__).resolve().parents[2]


def _state(
    seq: int, stamp: float, input_stamp: float | None, *, kind: str | None = None, dropouts: int = 0, latched: int = 0
) -> GuidanceState:
    stats = LoopStats(latency_s=1e-4, compute_s=2e-4, loops=seq, deadline_misses=seq // 4, rejected=0,
                      input_stamp=input_stamp)  # fmt: skip
    return GuidanceState(
        stamp=stamp, seq=seq, enabled=kind is None, fault=None if kind is None else f"test: {kind}", fault_kind=kind,
        dropouts=dropouts, latched_faults=latched, wrench=(0.0,) * 6, distance_m=0.01, force_cap_N=3.0,
        torque_cap_Nm=0.1, stats=stats,
    )  # fmt: skip


def test_the_header_stamp_reader_reads_what_the_codec_wrote() -> None:
    payload = JOINT_STATE.encode(JointStateMsg(Stamp(1_797_000_000, 250_000_000), ("a",), np.zeros(1)))
    assert _HeaderStamp().decode(payload, key="k") == pytest.approx(1_797_000_000.25)
    with pytest.raises(MessageRejected):
        _HeaderStamp().decode(b"{}", key="k")


def test_latency_counts_each_mtm_state_once_at_its_first_command() -> None:
    states = [
        _state(0, 100.0010, 100.0000),
        _state(1, 100.0020, 100.0000),  # a timer period reusing the same MTM state: not a second latency
        _state(2, 100.0031, 100.0025),
        _state(5, 100.0060, None, kind="watchdog", latched=1),  # seq 3 and 4 lost
    ]
    figures = _figures(states, duration_s=1.0, nudges=0)
    latency = figures["latency_mtm_state_to_command_s"]
    assert latency["count"] == 2 and figures["mtm_states_commanded"] == 2
    assert latency["max"] == pytest.approx(0.0010) and latency["p50"] == pytest.approx(0.0008)
    assert figures["messages_lost"] == 2 and figures["latched_faults"] == 1 and figures["latched_faults_seen"] == 1
    assert figures["missed_deadlines"] == 1 and figures["loop_periods"] == 5
    assert figures["engaged_fraction"] == pytest.approx(0.75)


def test_dropouts_and_latches_are_counted_apart_and_engagement_only_while_enabled() -> None:
    states = [
        _state(0, 1.000, 0.999, dropouts=4),
        _state(1, 1.001, None, kind="dropout", dropouts=5),  # a short gap: not engaged, not latched
        _state(2, 1.002, 1.001, dropouts=5),
        _state(3, 1.003, None, kind="off", dropouts=5),  # switched off: not counted against engagement
        _state(4, 1.004, None, kind="off", dropouts=5),
    ]
    figures = _figures(states, duration_s=1.0, nudges=0)
    assert figures["dropouts"] == 1 and figures["latched_faults"] == 0 and figures["latched_faults_seen"] == 0
    assert figures["engaged_fraction_while_enabled"] == pytest.approx(2 / 3)
    assert figures["fault_kinds"] == {"dropout": 1, "off": 2}


def test_the_bench_operator_presses_once_per_latched_fault() -> None:
    operator = _Operator()
    latched = _state(1, 1.0, None, kind="watchdog", latched=3)
    assert not operator.presses_enable(_state(0, 1.0, 1.0), 0.0)
    assert operator.presses_enable(latched, 0.0)
    assert not operator.presses_enable(latched, 0.1)  # the newest state held may lag behind the guidance
    assert operator.presses_enable(latched, 0.6)  # still shown half a second later: refused, press again
    assert operator.presses_enable(latched.model_copy(update={"latched_faults": 4}), 0.7)  # a new fault


def test_stream_gaps_come_from_the_stamps() -> None:
    samples = [(10.0 + 0.002 * k, 5.0 + 0.001 * k + (0.004 if k >= 3 else 0.0)) for k in range(5)]
    gaps = _stream_figures(samples)["publication_gap_s"]
    assert gaps["count"] == 4 and gaps["max"] == pytest.approx(0.005)


def test_a_short_run_with_the_ui_prints_every_figure() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "bench", "bus", "--duration", "2", "--json"],
        capture_output=True, text=True, timeout=540, cwd=ROOT, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout)
    assert out["ui_running"] and out["viewers"] == 1
    assert set(out["services"]) == {"sim", "optimiser", "guidance", "dashboard", "api"}
    for name in ("sim", "optimiser", "guidance", "dashboard", "api", "router", "bench"):
        assert out["cpu_percent"][name] >= 0.0
    assert out["states_received"] > 0 and out["mtm_state"]["received"] > 0
    for figure in ("latency_mtm_state_to_command_s", "latency_in_guidance_s", "period_compute_s"):
        assert set(out[figure]) == {"p50", "p99", "p999", "max", "count"}
    assert out["placement"]["guidance"] and out["placement"]["sim"] and out["placement"]["router"]
    assert out["targets"]["latency_p99_s"] == 2e-3
    assert out["dropouts"] >= 0 and out["latched_faults"] >= 0 and out["engaged_fraction_while_enabled"] is not None
    assert out["machine"]["cpu_model"] and out["machine"]["cpus"] >= 1
    assert len(out["load_average"]["before"]) == 3 and len(out["load_average"]["after"]) == 3
