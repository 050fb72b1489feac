"""Faults 1-4 and 6 (short versions), each against the real system with a guided grasp under way.

The rigs run the robot streams and the guidance at the tests' rate (250 Hz, tests/conftest.py: the
watchdog's 3 periods are then 12 ms, which a loaded CI machine holds where it does not hold 3 ms;
``needleguide campaign`` measures 1 kHz). The safety properties are asserted in periods counted from the
messages' stamps; everything else measured is printed.
"""

from __future__ import annotations

import json

from app.campaign import faults
from app.campaign.results import ItemResult
from app.campaign.rig import RigOptions

DRIVER = RigOptions()


def _show(result: ItemResult) -> None:
    print(json.dumps(result.as_dict(), indent=1, default=str))


def test_fault_1_a_killed_driver_zeroes_the_cue_is_restarted_and_needs_a_re_enable(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = faults.sim_kill(DRIVER, log_dir=tmp_path)
    _show(result)
    assert result.figures["periods_after_first_missing_net"] <= result.figures["allowed_periods_after_first_missing"]  # type: ignore[operator]
    assert result.passed, result.failed_checks


def test_fault_2_a_frozen_driver_trips_the_watchdog_before_the_lease_and_no_stale_command_acts(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = faults.sim_freeze(DRIVER, log_dir=tmp_path)  # 0.2 s, then the full 15 s (Zenoh's lease is 10 s)
    _show(result)
    assert result.figures["long_stopped_s"] >= faults.FREEZE_LONG_S  # type: ignore[operator]
    assert result.passed, result.failed_checks


def test_fault_3_services_reconnect_to_a_restarted_router_by_themselves(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = faults.router_restart(log_dir=tmp_path)
    _show(result)
    assert result.passed, result.failed_checks


def test_fault_4_a_nan_hung_or_killed_optimiser_gives_no_force_and_says_why(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = faults.optimiser_faults(log_dir=tmp_path)
    _show(result)
    for case in ("nan", "hang", "kill"):
        assert result.figures.get(f"{case}_servo_cf_nonzero_during_fault") == 0, case
    assert result.passed, result.failed_checks


def test_fault_6_a_killed_front_door_keeps_the_attempt_and_marks_it_interrupted(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = faults.api_kill(log_dir=tmp_path)
    _show(result)
    assert result.figures["status_before_after"] == ["open", "interrupted"]
    assert result.passed, result.failed_checks
