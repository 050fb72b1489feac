"""Drive a whole guided grasp over the bus with nothing but zenoh and the documented JSON payloads.

Start the system first (``needleguide up --headless``), then run
``python examples/04_headless_grasp.py --connect tcp/127.0.0.1:7447``. It waits for the optimiser's z*,
switches guidance on, sends the simulated surgeon's hand towards a grasp of its own choosing, watches
the guidance pull it towards z*, closes the jaws (``accept_grasp``) once the hand has settled, and
prints the grasp taken and the stitch outcome as one JSON object. See docs/bus.md for every key.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time
from typing import Any

import zenoh

OPTIMUM = "needleguide/optimiser/optimum"
STATE = "needleguide/guidance/state"
TAKEN = "needleguide/grasp/taken"
OUTCOME = "needleguide/stitch/outcome"
ENABLE = "needleguide/command/guidance_enable"
ACCEPT = "needleguide/command/accept_grasp"
HAND = "needleguide/sim/hand"


def _open(connect: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def _json_queue(session: zenoh.Session, key: str) -> tuple[queue.Queue[dict[str, Any]], Any]:
    inbox: queue.Queue[dict[str, Any]] = queue.Queue()
    sub = session.declare_subscriber(key, lambda sample: inbox.put(json.loads(sample.payload.to_bytes())))
    return inbox, sub


def _next(
    inbox: queue.Queue[dict[str, Any]], what: str, timeout_s: float, accept: Any = lambda m: True
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            message = inbox.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            raise SystemExit(f"no {what} within {timeout_s:g} s") from None
        if accept(message):
            return message


def _put(session: zenoh.Session, key: str, payload: dict[str, Any]) -> None:
    session.put(key, json.dumps({"v": 1, "stamp": time.time(), **payload}))


def main(
    connect: str,
    hand_z: tuple[float, float] | None = None,
    *,
    hand_offset: tuple[float, float] = (-0.05, 0.5),
    settle_mm: float = 3.0,
    settle_rad: float = 0.05,
    timeout_s: float = 90.0,
) -> dict[str, Any]:
    """The hand reaches for ``hand_z`` (default: z* moved by ``hand_offset`` in [n, alpha]); the cue
    pulls it; the jaws close when the MTM is within ``settle_mm`` and ``settle_rad`` of the target or
    has stopped moving."""
    with _open(connect) as session:
        optima, s1 = _json_queue(session, OPTIMUM)
        states, s2 = _json_queue(session, STATE)
        taken, s3 = _json_queue(session, TAKEN)
        outcomes, s4 = _json_queue(session, OUTCOME)
        optimum = _next(optima, "feasible optimum", timeout_s, lambda m: m["feasible"])
        print(f"z* = {optimum['z_star']} (H = {optimum['H']:.3f})", file=sys.stderr)
        if hand_z is None:
            n, alpha = optimum["z_star"]
            hand_z = (min(max(n + hand_offset[0], 0.0), 1.0), min(max(alpha + hand_offset[1], -1.5), 1.5))

        # Switch guidance on (repeated until the guidance reports it: commands are fire-and-forget).
        engaged = None
        for _ in range(int(timeout_s / 0.5)):
            _put(session, ENABLE, {"enabled": True})
            try:
                engaged = _next(states, "engaged guidance", 0.5, lambda m: m["enabled"] and m["distance_m"] is not None)
                break
            except SystemExit:
                continue
        if engaged is None:
            raise SystemExit("guidance never engaged")
        _put(session, HAND, {"z": list(hand_z), "reach_duration_s": 2.0})
        start = time.monotonic()
        forces, distances = [], []
        while time.monotonic() - start < timeout_s:
            state = _next(states, "guidance state", 5.0)
            if not state["enabled"]:
                _put(session, ENABLE, {"enabled": True})  # an explicit re-enable after a watchdog fault
                continue
            forces.append(sum(f * f for f in state["wrench"][:3]) ** 0.5)
            distances.append(state["distance_m"])
            close = distances[-1] < settle_mm * 1e-3 and (state["orientation_error_rad"] or 0.0) < settle_rad
            stopped = len(distances) > 1000 and max(distances[-500:]) - min(distances[-500:]) < 1e-4
            if time.monotonic() - start > 3.0 and (close or stopped):
                break
        for _ in range(10):  # close the jaws
            _put(session, ACCEPT, {})
            try:
                grasp = _next(taken, "grasp taken", 2.0)
                break
            except SystemExit:
                continue
        else:
            raise SystemExit("no answer to accept_grasp")
        outcome = _next(outcomes, "stitch outcome", timeout_s) if grasp["accepted"] else None
        for sub in (s1, s2, s3, s4):
            sub.undeclare()
    quarter = max(1, len(forces) // 4)
    return {
        "z_star": optimum["z_star"],
        "hand_intended": list(hand_z),
        "force_first_quarter_N": sum(forces[:quarter]) / quarter,
        "force_last_quarter_N": sum(forces[-quarter:]) / quarter,
        "distance_start_m": distances[0] if distances else None,
        "distance_end_m": distances[-1] if distances else None,
        "grasp": grasp,
        "stitch": outcome,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--hand-z", type=float, nargs=2, default=None, metavar=("N", "ALPHA"))
    args = parser.parse_args()
    print(json.dumps(main(args.connect, tuple(args.hand_z) if args.hand_z else None)))
