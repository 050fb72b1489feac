"""Load and soak: the bus at 1 kHz, many dashboard viewers, sustained API requests, a long run.

Performance figures are reported, never judged by speed: the checks are counts that must come back (client
connections to the dashboard, memory after repeated viewer rounds, error counts, restarts, tracebacks).
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.bus.schemas import NeedleNudge
from app.campaign.analysis import is_latched, percentiles
from app.campaign.procs import established_peers, sample
from app.campaign.results import ItemResult
from app.campaign.rig import Rig, RigOptions, open_rig
from app.campaign.viewers import Viewer

__all__ = ["api_fuzz", "api_load", "bus_load", "soak", "viewers_load"]

MB = 1024 * 1024
LEAK_TOLERANCE_BYTES = 16 * MB  # a repeat of the same viewer round may not grow the dashboard by more
PEERS_TIMEOUT_S = 60.0  # websockets' own ping timeout is 20 s: a vanished client is noticed within that
API_GETS = (
    "/api/v1/health", "/api/v1/state", "/api/v1/scenarios", "/api/v1/gains", "/api/v1/sessions/attempts",
    "/api/v1/sessions/trainees", "/api/v1/recordings",
)  # fmt: skip


def bus_load(*, seconds: float = 10.0) -> ItemResult:
    """``needleguide bench bus`` (app.services.bench) for ``seconds``: 1 kHz MTM state and commands; its
    latency percentiles, missed deadlines and messages lost, as it measures them."""
    from app.services.bench import run_bus_benchmark

    result = ItemResult("load_bus_1khz")
    figures = run_bus_benchmark(duration_s=seconds)
    result.figures.update(figures)
    result.check("measured", bool(figures.get("states_received")))
    return result


def _wait_peers(pid: int, port: int, expected: int, timeout_s: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if established_peers(pid, port) == expected:
            return time.monotonic() - t0
        time.sleep(0.1)
    return None


def _guidance_window(rig: Rig, index: int) -> dict[str, Any]:
    got = [s for s in rig.guidance_states().messages(index) if s.stats is not None]
    if len(got) < 2:
        return {"states": len(got)}
    first, last = got[0].stats, got[-1].stats
    assert first is not None and last is not None
    loops = last.loops - first.loops
    return {
        "states": len(got),
        "missed_deadline_fraction": (last.deadline_misses - first.deadline_misses) / loops if loops else None,
        "watchdog_trips": sum(1 for a, b in itertools.pairwise(got) if not is_latched(a) and is_latched(b)),
        "dropouts": got[-1].dropouts - got[0].dropouts,
    }


def viewers_load(
    options: RigOptions | None = None,
    *,
    counts: Sequence[int] = (1, 5, 20, 20),
    hold_s: float = 5.0,
    log_dir: Path | None = None,
) -> ItemResult:
    """Rounds of scripted viewers (the last round repeats the one before, to see a leak); in each, half leave
    politely and half vanish (TCP reset). Per round: scene messages per viewer per second, dashboard RSS,
    connections it holds, time for them to return to the baseline, and the guidance's missed deadlines."""
    base = options or RigOptions(stale_periods=20)
    opts = RigOptions(**{**base.__dict__, "dashboard": True})
    result = ItemResult("load_ui_viewers")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.dashboard_port is not None
        pid = rig.pid("dashboard")
        assert pid is not None
        rig.guided_reach()
        time.sleep(2.0)
        port = rig.dashboard_port
        baseline_peers = established_peers(pid, port)
        rss0 = sample(pid)
        result.figures["baseline_rss_MB"] = None if rss0 is None else round(rss0.rss_bytes / MB, 2)
        result.figures["baseline_connections"] = baseline_peers
        rounds = []
        for n in counts:
            index = len(rig.guidance_states())
            viewers = [Viewer(port, secret=rig.dashboard_secret) for _ in range(n)]
            connected = _wait_peers(pid, port, baseline_peers + n, 30.0)
            time.sleep(hold_s)
            peak = sample(pid)
            rates = [v.rate_hz() for v in viewers]
            for i, viewer in enumerate(viewers):
                (viewer.drop if i % 2 else viewer.close)()
            back = _wait_peers(pid, port, baseline_peers, PEERS_TIMEOUT_S)
            time.sleep(1.0)
            after = sample(pid)
            rounds.append(
                {
                    "viewers": n,
                    "dropped_abruptly": n // 2,
                    "all_connected_after_s": None if connected is None else round(connected, 2),
                    "scene_messages_per_viewer_hz": percentiles(rates),
                    "rss_peak_MB": None if peak is None else round(peak.rss_bytes / MB, 2),
                    "rss_after_MB": None if after is None else round(after.rss_bytes / MB, 2),
                    "connections_back_to_baseline_after_s": None if back is None else round(back, 2),
                    "guidance": _guidance_window(rig, index),
                }
            )
            result.check(f"round_{len(rounds)}_{n}_viewers_connections_back_to_baseline", back is not None)
        result.figures["rounds"] = rounds
        last, previous = (rounds[-1]["rss_after_MB"], rounds[-2]["rss_after_MB"]) if len(rounds) >= 2 else (None, None)
        if isinstance(last, float) and isinstance(previous, float):
            growth = (last - previous) * MB
            result.figures["repeat_round_rss_growth_MB"] = round(growth / MB, 2)
            result.check("memory_back_to_baseline_on_repeat", growth <= LEAK_TOLERANCE_BYTES)
        result.check("dashboard_not_restarted", rig.restarts("dashboard") == 0)
    return result


def _api_worker(
    base_url: str, token: str, end: float, latencies: list[float], codes: Counter[int], errors: list[str]
) -> None:
    import httpx

    with httpx.Client(base_url=base_url, timeout=30.0, headers={"Authorization": f"Bearer {token}"}) as client:
        k = 0
        while time.monotonic() < end:
            path = API_GETS[k % len(API_GETS)]
            k += 1
            t0 = time.perf_counter()
            try:
                response = client.get(path)
            except httpx.HTTPError as exc:
                errors.append(f"{path}: {type(exc).__name__}")
                continue
            latencies.append(time.perf_counter() - t0)
            codes[response.status_code] += 1


def api_load(
    options: RigOptions | None = None, *, seconds: float = 10.0, clients: int = 4, log_dir: Path | None = None
) -> ItemResult:
    """``clients`` threads sending GETs round-robin over the read endpoints for ``seconds``: latency
    percentiles, requests per second, status codes and errors."""
    base = options or RigOptions(stale_periods=20)
    opts = RigOptions(**{**base.__dict__, "api": True})
    result = ItemResult("load_api_sustained")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.api_url is not None
        rig.guided_reach()
        latencies: list[float] = []
        codes: Counter[int] = Counter()
        errors: list[str] = []
        end = time.monotonic() + seconds
        threads = [
            threading.Thread(
                target=_api_worker, args=(rig.api_url, rig.api_tokens["observer"], end, latencies, codes, errors)
            )
            for _ in range(clients)
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(seconds + 60.0)
        result.figures.update(
            seconds=seconds,
            clients=clients,
            requests=sum(codes.values()),
            requests_per_s=round(sum(codes.values()) / seconds, 1),
            latency_s=percentiles(latencies),
            status_codes={str(k): v for k, v in sorted(codes.items())},
            transport_errors=len(errors),
            endpoints=list(API_GETS),
        )
        server_errors = sum(v for k, v in codes.items() if k >= 500)
        result.figures["server_errors"] = server_errors
        result.check("no_server_errors", server_errors == 0)
        result.check("no_transport_errors", not errors)
        result.check("all_answered_ok", sum(codes.values()) > 0 and set(codes) <= {200})
    return result


def api_fuzz(options: RigOptions | None = None, *, max_examples: int = 20, log_dir: Path | None = None) -> ItemResult:
    """Schemathesis against the running front door's OpenAPI document (:func:`app.campaign.apifuzz.fuzz_api`)."""
    from app.campaign.apifuzz import fuzz_api

    base = options or RigOptions(stale_periods=20)
    opts = RigOptions(**{**base.__dict__, "api": True})
    result = ItemResult("bad_input_api_schemathesis")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.api_url is not None
        figures = fuzz_api(rig.api_url, rig.api_tokens["supervisor"], max_examples=max_examples)
        result.figures.update(figures)
        result.check("no_5xx", figures["server_errors"] == 0)
        result.check("no_dropped_connections", figures["transport_errors"] == 0)
        result.check("every_operation_fuzzed", not figures["generation_errors"])
        result.check("api_not_restarted", rig.restarts("api") == 0)
        tracebacks = rig.log_text("api").count("Traceback")
        result.figures["api_tracebacks_logged"] = tracebacks
        result.check("no_traceback_logged", tracebacks == 0)
    return result


def _slope_per_hour(times: Sequence[float], values: Sequence[float]) -> float | None:
    if len(times) < 3 or max(times) - min(times) <= 0:
        return None
    return float(np.polyfit(np.asarray(times), np.asarray(values, dtype=float), 1)[0] * 3600.0)


def soak(
    options: RigOptions | None = None,
    *,
    seconds: float = 60.0,
    sample_every_s: float = 5.0,
    log_dir: Path | None = None,
) -> ItemResult:
    """Everything running (simulator, optimiser, guidance, grasp, front door, dashboard with a viewer) with the
    hand reaching back and forth, needle nudges and API reads, for ``seconds``. Per service: RSS growth per
    hour (least squares over the samples), open fds at the start, end and peak, threads, CPU, restarts and
    tracebacks or errors logged."""
    import httpx

    base = options or RigOptions(stale_periods=20)
    opts = RigOptions(**{**base.__dict__, "api": True, "dashboard": True})
    result = ItemResult("soak")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.dashboard_port is not None and rig.api_url is not None
        optimum = rig.guided_reach()
        assert optimum.z_star is not None
        viewer = Viewer(rig.dashboard_port, secret=rig.dashboard_secret)
        n, alpha = optimum.z_star
        targets = [(max(0.0, n - 0.05), alpha + 0.3), (max(0.0, n - 0.05), alpha - 0.3)]
        series: dict[str, list[tuple[float, Any]]] = {name: [] for name in rig.pids()}
        t0 = time.monotonic()
        next_sample = t0
        k = 0
        with httpx.Client(
            base_url=rig.api_url, timeout=30.0, headers={"Authorization": f"Bearer {rig.api_tokens['observer']}"}
        ) as client:
            from app.bus.schemas import JsonCodec

            while time.monotonic() - t0 < seconds:
                now = time.monotonic()
                if now >= next_sample:
                    for name, pid in rig.pids().items():
                        got = sample(pid)
                        if got is not None:
                            series.setdefault(name, []).append((now - t0, got))
                    next_sample += sample_every_s
                if k % 4 == 0:
                    with contextlib.suppress(Exception):
                        rig.hand_to(targets[(k // 4) % 2], reach_duration_s=1.5)
                    with contextlib.suppress(Exception):
                        rig.system.publish(
                            rig.keys.app.command("needle_nudge"),
                            JsonCodec(NeedleNudge),
                            NeedleNudge(
                                stamp=time.time(),
                                translation_m=((-1) ** k * 5e-4, 0.0, 0.0),
                                rotation_rad=(0.0, 0.0, 0.0),
                            ),
                        )
                with contextlib.suppress(httpx.HTTPError):
                    client.get("/api/v1/state")
                k += 1
                time.sleep(0.5)
        viewer.close()
        per_service = {}
        for name, points in series.items():
            if not points:
                continue
            times = [t for t, _ in points]
            rss = [p.rss_bytes for _, p in points]
            fds = [p.open_fds for _, p in points]
            text = rig.log_text(name)
            slope = _slope_per_hour(times, rss)
            per_service[name] = {
                "samples": len(points),
                "rss_start_MB": round(rss[0] / MB, 2),
                "rss_end_MB": round(rss[-1] / MB, 2),
                "rss_growth_MB_per_hour": None if slope is None else round(slope / MB, 2),
                "fds_start_end_max": [fds[0], fds[-1], max(fds)],
                "threads_end": points[-1][1].threads,
                "cpu_s": round(points[-1][1].cpu_s - points[0][1].cpu_s, 2),
                "tracebacks_logged": text.count("Traceback"),
                "errors_logged": text.count(" ERROR "),
                "restarts": rig.restarts(name),
            }
        result.figures.update(seconds=seconds, sample_every_s=sample_every_s, services=per_service)
        result.check("no_restarts", all(v["restarts"] == 0 for v in per_service.values()))
        result.check("no_tracebacks", all(v["tracebacks_logged"] == 0 for v in per_service.values()))
        result.check(
            "fds_do_not_grow",
            all(v["fds_start_end_max"][1] <= v["fds_start_end_max"][0] + 8 for v in per_service.values()),
        )
    return result
