"""The side door, probed on the live system: every direct probe of the dashboard is refused at the handshake
with nothing of the scene, the trainee's gains and the query token are refused, and the front door still works."""

from __future__ import annotations

import json

from app.campaign.sidedoor import side_door


def test_the_side_door_is_shut_and_the_front_door_open(tmp_path) -> None:  # type: ignore[no-untyped-def]
    result = side_door(log_dir=tmp_path)
    print(json.dumps(result.as_dict(), indent=1, default=str))
    assert result.passed, result.failed_checks
    assert len(result.checks) == 14  # four direct probes x (403, no scene), two API probes, four controls
    for probe in ("ws_foreign_origin", "ws_foreign_origin_role_query_and_header", "http_get"):
        assert result.figures[f"{probe}_status"] == 403
    assert result.figures["front_door_scene_messages"] > 0
