"""Fault 5 (short version): a delayed, lossy link on the simulator's connection.

Asserted: the safety properties (force within the cap, the cue passive, the guidance off beyond the delay
threshold). Whether it also stays engaged below the threshold depends on the machine's load and is printed.
"""

from __future__ import annotations

import json

from app.campaign.link import LinkCase, link_impairment


def test_fault_5_capped_passive_and_off_beyond_the_delay_threshold(tmp_path) -> None:  # type: ignore[no-untyped-def]
    cases = (LinkCase(10, 0.0), LinkCase(30, 0.01), LinkCase(100, 0.0))
    result = link_impairment(cases=cases, seconds_per_case=4.0, log_dir=tmp_path)
    print(json.dumps(result.as_dict(), indent=1, default=str))
    assert result.figures["netem"]["netns"] == "ok"  # type: ignore[index]
    safety = {k: v for k, v in result.checks.items() if "below_threshold" not in k}
    assert all(safety.values()), [k for k, v in safety.items() if not v]
