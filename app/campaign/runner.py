"""``needleguide campaign``: every campaign item in one run, with every figure in one JSON object.

``short`` is what CI runs (``tests/campaign``: minutes); the long version is the default: the 15 s freeze,
every link case, and the load and soak runs filling the rest of ``minutes``. Each item runs its own system,
so a failure in one does not colour the next; an item that raises is reported with its error (one that
misses a package of the ``campaign`` extra, with the extra to install; the command line checks the extra
before any item starts, :mod:`app.campaign.extra`).
"""

from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from app.campaign.results import ItemResult
from app.campaign.rig import RigOptions

__all__ = ["ITEMS", "run_campaign"]

SHORT_RATE_HZ = 500.0  # CI: 3 periods = 6 ms, which a loaded CI machine holds more often than 3 ms


def _items(short: bool, budget_s: float, log_dir: Path) -> list[tuple[str, Callable[[], ItemResult]]]:
    from app.campaign import faults, garbage, link, load, sidedoor
    from app.campaign.fuzz import fuzz_inputs

    fault_opts = RigOptions(state_rate_hz=SHORT_RATE_HZ) if short else RigOptions()
    cases = (link.LinkCase(10, 0.0), link.LinkCase(30, 0.01), link.LinkCase(100, 0.0)) if short else link.DEFAULT_CASES
    load_s = 5.0 if short else max(10.0, 0.08 * budget_s)

    def logs(name: str) -> Path:
        return log_dir / name

    return [
        ("fault_1", lambda: faults.sim_kill(fault_opts, log_dir=logs("fault_1"))),
        ("fault_2", lambda: faults.sim_freeze(fault_opts, log_dir=logs("fault_2"))),
        ("fault_3", lambda: faults.router_restart(log_dir=logs("fault_3"))),
        ("fault_4", lambda: faults.optimiser_faults(log_dir=logs("fault_4"))),
        (
            "fault_5",
            lambda: link.link_impairment(cases=cases, seconds_per_case=4.0 if short else 10.0, log_dir=logs("fault_5")),
        ),
        ("fault_6", lambda: faults.api_kill(log_dir=logs("fault_6"))),
        ("fuzz", lambda: fuzz_inputs(examples=100 if short else 400)),
        ("api_fuzz", lambda: load.api_fuzz(max_examples=10 if short else 50, log_dir=logs("api_fuzz"))),
        ("garbage", lambda: garbage.garbage_during_grasp(log_dir=logs("garbage"))),
        ("side_door", lambda: sidedoor.side_door(log_dir=logs("side_door"))),
        ("bus", lambda: load.bus_load(seconds=load_s)),
        ("viewers", lambda: load.viewers_load(hold_s=3.0 if short else 10.0, log_dir=logs("viewers"))),
        ("api_load", lambda: load.api_load(seconds=load_s, log_dir=logs("api_load"))),
        ("soak", lambda: load.soak(seconds=-1.0, log_dir=logs("soak"))),  # seconds set from what is left
    ]


ITEMS = ("fault_1", "fault_2", "fault_3", "fault_4", "fault_5", "fault_6", "fuzz", "api_fuzz", "garbage",
         "side_door", "bus", "viewers", "api_load", "soak")  # fmt: skip


def _failed(name: str, exc: Exception) -> dict[str, Any]:
    """The entry of an item that did not finish: a package of the campaign extra missing (named, with how
    to install it), else what it raised, with the traceback."""
    from app.campaign.extra import CAMPAIGN_PACKAGES, install_hint

    missing = exc.name.partition(".")[0] if isinstance(exc, ModuleNotFoundError) and exc.name else None
    if missing in CAMPAIGN_PACKAGES:
        check, notes = "campaign_extra_installed", [install_hint([str(missing)])]
    else:
        check, notes = "raised", [f"{type(exc).__name__}: {exc}", traceback.format_exc()[-2000:]]
    entry: dict[str, Any] = {"name": name, "passed": False, "failed_checks": [check], "checks": {check: False}}
    return {**entry, "figures": {}, "notes": notes}


def run_campaign(
    *, minutes: float, short: bool = False, only: Sequence[str] | None = None, log_dir: Path | None = None
) -> dict[str, Any]:
    """Run the items (all, or ``only``); the soak gets what is left of ``minutes`` (at least 30 s)."""
    import tempfile

    from app.campaign import load

    start = time.monotonic()
    budget_s = 60.0 * minutes
    logs = log_dir or Path(tempfile.mkdtemp(prefix="needleguide-campaign-"))
    results: list[dict[str, Any]] = []
    for name, run in _items(short, budget_s, logs):
        if only and name not in only:
            continue
        print(f"[campaign] {name} ...", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        try:
            if name == "soak":
                left = budget_s - (time.monotonic() - start)
                item = load.soak(seconds=max(30.0, left), log_dir=logs / "soak")
            else:
                item = run()
            entry = item.as_dict()
        except Exception as exc:  # one broken item must not lose the others' figures
            entry = _failed(name, exc)
        entry["seconds"] = round(time.monotonic() - t0, 1)
        verdict = "passed" if entry["passed"] else f"FAILED {entry['failed_checks']}"
        print(f"[campaign] {name}: {verdict} ({entry['seconds']} s)", file=sys.stderr, flush=True)
        results.append(entry)
    return {
        "minutes": minutes,
        "short": short,
        "seconds": round(time.monotonic() - start, 1),
        "passed": all(r["passed"] for r in results),
        "failed": [r["name"] for r in results if not r["passed"]],
        "logs": str(logs),
        "items": results,
    }
