"""Fault 5: a delayed and lossy link between the simulated dVRK and the router, the guidance pulling.

The method of choice is a network namespace, a veth pair and netem. :func:`netem_status` tries exactly that and
reports what the kernel said; on this machine namespaces and veth work but the ``netem`` qdisc does not
exist (no ``sch_netem`` module), so the impairment is :mod:`app.campaign.relay` on the simulator's TCP
link instead (delay per chunk, loss as a retransmission stall; its docstring says why TCP).

Per case (delay, loss) the guidance runs with the passivity tank on and the hand reaching back and forth,
re-enabled whenever it trips. Figures: the link delay the guidance saw (its state's stamp minus the MTM
sample's stamp), caps, the tank's published energy, the energy the cue injected reconstructed from the
bus (initial tank energy minus the sum of wrench · twist · dt, with the twist J(q) q' of the MTM sample each
period used: passive when it never goes below zero), and the faults: beyond the delay threshold
(``SafetyLimits.max_input_age_s``) the guidance must disable itself with a ``link delay`` fault.
"""

from __future__ import annotations

import dataclasses
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.bus.schemas import GuidanceEnable, GuidanceState, JsonCodec
from app.campaign.analysis import cap_excess, force_N, percentiles, seq_gaps
from app.campaign.results import ItemResult
from app.campaign.rig import Rig, RigOptions, open_rig
from app.control.guidance_machine import FaultKind
from app.sim.episode import EPISODE_SAFETY

__all__ = ["DEFAULT_CASES", "LinkCase", "link_impairment", "netem_status", "reconstructed_tank"]

DELAY_LIMIT_S = EPISODE_SAFETY.max_input_age_s  # what the guidance uses (app.services.guidance)
ENERGY_TOLERANCE_J = 1e-4  # [J] states lost on the way to the probe leave their periods out of the sum


@dataclasses.dataclass(frozen=True)
class LinkCase:
    delay_ms: float
    loss: float

    @property
    def name(self) -> str:
        return f"d{self.delay_ms:g}ms_l{100 * self.loss:g}pct"


DEFAULT_CASES = (LinkCase(10, 0.0), LinkCase(30, 0.01), LinkCase(50, 0.05), LinkCase(100, 0.0), LinkCase(100, 0.1))


def netem_status() -> dict[str, Any]:
    """Try a namespace, a veth pair into it and a netem qdisc on it; what worked and the exact errors."""
    ns, a, b = "ngcampaign", "ngveth0", "ngveth1"
    steps = {
        "netns": ["ip", "netns", "add", ns],
        "veth": ["ip", "link", "add", a, "type", "veth", "peer", "name", b, "netns", ns],
        "netem": ["tc", "qdisc", "add", "dev", a, "root", "netem", "delay", "30ms", "loss", "1%"],
    }
    out: dict[str, Any] = {}
    for name, cmd in steps.items():
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=10, check=False)
            out[name] = "ok" if done.returncode == 0 else (done.stderr.strip() or f"exit {done.returncode}")
        except (OSError, subprocess.TimeoutExpired) as exc:
            out[name] = f"{type(exc).__name__}: {exc}"
    for cmd in (["ip", "link", "del", a], ["ip", "netns", "del", ns]):
        subprocess.run(cmd, capture_output=True, timeout=10, check=False)
    out["available"] = out.get("netem") == "ok"
    return out


def reconstructed_tank(
    states: Sequence[GuidanceState], samples: dict[float, Any], dt_s: float
) -> tuple[float | None, int, int]:
    """Tank energy rebuilt from the bus: the first state's published energy minus sum(w · J(q) q' · dt) over
    the states that carry an energy, in seq order; (minimum [J], periods summed, periods without their MTM
    sample). ``samples`` maps an MTM state's stamp [s] to the message."""
    from app.kinematics.mtm import MtmKinematics
    from app.models import build_mtm_model, load_mtm

    kin = MtmKinematics(build_mtm_model(load_mtm()))
    with_energy = sorted((s for s in states if s.energy_J is not None and s.stats is not None), key=lambda s: s.seq)
    if not with_energy:
        return None, 0, 0
    energy = float(with_energy[0].energy_J or 0.0)
    lowest, used, missing = energy, 0, 0
    for state in with_energy[1:]:
        stamp = state.stats.input_stamp if state.stats else None
        sample = samples.get(stamp) if stamp is not None else None
        if sample is None or sample.velocity.size != 7:
            missing += 1
            continue
        twist = kin.tip_state(np.asarray(sample.position), np.asarray(sample.velocity)).twist_tip
        energy = min(energy - float(np.dot(state.wrench, twist)) * dt_s, 0.02)
        lowest = min(lowest, energy)
        used += 1
    return lowest, used, missing


class _Reenabler:
    """Sends ``guidance_enable`` every ``every_s`` while the guidance is not enabled (as an operator would)."""

    def __init__(self, rig: Rig, every_s: float = 0.5) -> None:
        self.rig, self.every_s = rig, every_s
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from app.bus.session import EVENT, declare_publisher

        app = self.rig.keys.app
        states = self.rig.guidance_states()
        with declare_publisher(
            self.rig.system.session, app.command("guidance_enable"), JsonCodec(GuidanceEnable), qos=EVENT
        ) as pub:
            while not self.stop.wait(self.every_s):
                last = states.last()
                if last is None or not last[1].enabled:
                    pub.put(GuidanceEnable(stamp=time.time(), enabled=True))
                    self.sent += 1

    def __enter__(self) -> _Reenabler:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join(5.0)


def _case(
    rig: Rig, case: LinkCase, seconds: float, z_a: tuple[float, float], z_b: tuple[float, float]
) -> dict[str, Any]:
    assert rig.relay is not None
    states, mtm = rig.guidance_states(), rig.mtm_states()
    rig.relay.set(delay_ms=case.delay_ms, loss=case.loss, seed=int(case.delay_ms * 100 + case.loss * 1000))
    time.sleep(max(0.5, 3 * case.delay_ms / 1e3))  # what was in flight at the old impairment has arrived
    s0, m0 = len(states), len(mtm)
    end = time.monotonic() + seconds
    with _Reenabler(rig) as reenabler:
        k = 0
        while time.monotonic() < end:
            rig.hand_to(z_a if k % 2 == 0 else z_b, reach_duration_s=1.0)
            k += 1
            time.sleep(min(1.5, max(0.0, end - time.monotonic())))
    got = states.messages(s0)
    samples = {m.stamp.to_seconds(): m for m in mtm.messages(max(0, m0 - 2000))}
    delays = [s.stamp - s.stats.input_stamp for s in got if s.stats and s.stats.input_stamp is not None]
    faults = Counter(s.fault_kind for s in got if s.fault_kind)
    f_excess, t_excess = cap_excess(got)
    energies = [s.energy_J for s in got if s.energy_J is not None]
    lowest, used, missing = reconstructed_tank(got, samples, 1.0 / rig.system.settings.guidance_rate_hz)
    engaged = [s for s in got if s.enabled]
    link_faults = [s for s in got if s.fault_kind == FaultKind.LINK_DELAY]
    return {
        "delay_ms": case.delay_ms,
        "loss": case.loss,
        "states": len(got),
        "states_lost": seq_gaps(got),
        "seen_delay_s": percentiles(delays),
        "engaged_fraction": len(engaged) / len(got) if got else 0.0,
        "max_force_N": max((force_N(s) for s in got), default=0.0),
        "force_cap_excess_N": f_excess,
        "torque_cap_excess_Nm": t_excess,
        "published_energy_min_J": min(energies) if energies else None,
        "reconstructed_energy_min_J": lowest,
        "reconstructed_periods": used,
        "reconstructed_periods_missing_sample": missing,
        "faults": dict(faults),
        "link_delay_faults": len(link_faults),
        "link_delay_zero_cue": all(all(v == 0.0 for v in s.wrench) for s in link_faults),
        "re_enables_sent": reenabler.sent,
    }


def link_impairment(
    options: RigOptions | None = None,
    *,
    cases: Sequence[LinkCase] = DEFAULT_CASES,
    seconds_per_case: float = 8.0,
    log_dir: Path | None = None,
) -> ItemResult:
    """Each (delay, loss) case on the simulator's link; see the module docstring for what is checked.

    The watchdog limit is 20 periods (20 ms, below the dVRK's 30 ms hardware watchdog, as in the
    end-to-end test): at 3 periods a loaded 2-core machine trips on its own scheduling and every case would
    measure that instead of the link.
    """
    from app.bus.session import set_config

    base = options or RigOptions(stale_periods=20)
    opts = dataclasses.replace(base, relay_sim=True)
    result = ItemResult("fault_5_link_delay_loss")
    result.figures["netem"] = netem_status()
    result.figures["impairment"] = (
        "TCP relay on the simulator's link (app.campaign.relay): delay per chunk, loss as a retransmission stall"
    )
    result.figures["delay_limit_s"] = DELAY_LIMIT_S
    with open_rig(opts, log_dir=log_dir) as rig:
        optimum = rig.guided_reach()
        set_config(rig.system.session, rig.keys.app, "guidance", {"passivity_tank": True}, timeout_s=10.0)
        assert optimum.z_star is not None
        n, alpha = optimum.z_star
        z_a, z_b = (max(0.0, n - 0.05), alpha + 0.3), (max(0.0, n - 0.05), alpha - 0.3)
        per_case = {}
        for case in cases:
            figures = _case(rig, case, seconds_per_case, z_a, z_b)
            per_case[case.name] = figures
            over = case.delay_ms / 1e3 > DELAY_LIMIT_S
            result.check(
                f"{case.name}_force_never_above_cap",
                figures["force_cap_excess_N"] <= 1e-9 and figures["torque_cap_excess_Nm"] <= 1e-9,
            )
            lowest = figures["reconstructed_energy_min_J"]
            result.check(f"{case.name}_passive", lowest is None or lowest >= -ENERGY_TOLERANCE_J)
            if over:
                result.check(
                    f"{case.name}_disables_itself_beyond_threshold",
                    figures["link_delay_faults"] > 0
                    and figures["link_delay_zero_cue"]
                    and figures["engaged_fraction"] < 0.05,
                )
            elif case.loss == 0.0:  # a loss stall adds a round trip: beyond the limit, link faults are right
                result.check(f"{case.name}_no_link_delay_fault_below_threshold", figures["link_delay_faults"] == 0)
        result.figures["cases"] = per_case
        rig.relay.set(delay_ms=0.0, loss=0.0)  # type: ignore[union-attr]
    return result
