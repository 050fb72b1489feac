"""Load and soak (short versions). Figures are printed; asserted are counts that must come back."""

from __future__ import annotations

import json

from app.campaign.load import api_load, bus_load, soak, viewers_load
from app.campaign.results import ItemResult


def _show(result: ItemResult) -> None:
    print(json.dumps(result.as_dict(), indent=1, default=str))


def test_bus_at_1khz_is_measured() -> None:
    result = bus_load(seconds=3.0)
    _show(result)
    assert result.passed


def test_viewers_come_and_go_and_the_dashboard_lets_them(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = viewers_load(counts=(1, 5, 20, 20), hold_s=2.0, log_dir=tmp_path)
    _show(result)
    assert result.passed, result.failed_checks


def test_sustained_api_requests_get_no_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = api_load(seconds=4.0, log_dir=tmp_path)
    _show(result)
    assert result.passed, result.failed_checks


def test_soak_no_restart_no_traceback_no_fd_growth(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = soak(seconds=20.0, sample_every_s=2.0, log_dir=tmp_path)
    _show(result)
    assert result.passed, result.failed_checks
