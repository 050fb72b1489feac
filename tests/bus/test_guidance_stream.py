"""The guidance state's per-period JSON (built without the models) decodes with the full schema, and
what the schema refuses is never serialised."""

from __future__ import annotations

import time
from typing import Any

import pydantic
import pytest

from app.bus.guidance_stream import guidance_state_json as state_json
from app.bus.schemas import GuidanceState, JsonCodec


def _fields(**changes: Any) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "stamp": time.time(),
        "seq": 7,
        "enabled": True,
        "fault": None,
        "fault_kind": None,
        "dropouts": 2,
        "latched_faults": 1,
        "wrench": (0.1234567890123, -2.5e-7, 3.0, 0.0, 1e-3, -0.02),
        "distance_m": 0.012,
        "orientation_error_rad": 0.3,
        "energy_J": None,
        "status": "capped",
        "force_cap_N": 3.0,
        "torque_cap_Nm": 0.1,
        "mode": "servo_jf",
        "stats": {
            "latency_s": 1.5e-4, "compute_s": 2.5e-4, "loops": 12, "deadline_misses": 1, "rejected": 0,
            "input_stamp": time.time(),
        },
    }  # fmt: skip
    fields.update(changes)
    return fields


def test_the_json_decodes_to_the_same_state() -> None:
    fields = _fields()
    state = JsonCodec(GuidanceState).decode(state_json(fields), key="needleguide/guidance/state")
    assert state.wrench == fields["wrench"]  # floats round-trip exactly
    assert state.status == "capped" and state.seq == 7 and state.distance_m == 0.012
    assert state.stats is not None and state.stats.compute_s == 2.5e-4 and state.stats.deadline_misses == 1


@pytest.mark.parametrize(
    "changes",
    [
        {"wrench": (float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0)},
        {"wrench": (0.0, float("inf"), 0.0, 0.0, 0.0, 0.0)},
        {"distance_m": -1e-3},
        {"energy_J": float("nan")},
        {"force_cap_N": 0.0},
        {"wrench": (0.0,) * 5},
    ],
)
def test_what_the_schema_refuses_raises_its_error(changes: dict[str, Any]) -> None:
    with pytest.raises(pydantic.ValidationError):
        state_json(_fields(**changes))
