"""Bad input on the running system: garbage on every bus key during a grasp, schemathesis on the API."""

from __future__ import annotations

import json

from app.campaign.garbage import GARBAGE_KINDS, garbage_during_grasp
from app.campaign.load import api_fuzz


def test_garbage_on_every_documented_key_while_a_grasp_runs(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = garbage_during_grasp(log_dir=tmp_path)
    print(json.dumps(result.as_dict(), indent=1, default=str))
    assert set(result.figures["garbage_sent_by_kind"]) == set(GARBAGE_KINDS)  # type: ignore[arg-type]
    assert result.passed, result.failed_checks


def test_schemathesis_finds_no_server_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = api_fuzz(max_examples=8, log_dir=tmp_path)
    print(json.dumps(result.as_dict(), indent=1, default=str))
    assert result.figures["operations"] > 10  # type: ignore[operator]
    assert result.passed, (result.failed_checks, result.figures.get("server_error_examples"))
