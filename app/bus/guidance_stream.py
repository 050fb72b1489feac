"""The guidance state's bytes, written at the loop rate without building the pydantic models."""

from __future__ import annotations

import math
from typing import Any

import pydantic_core

from app.bus.schemas import GuidanceState

__all__ = ["guidance_state_json"]


def guidance_state_json(fields: dict[str, Any]) -> bytes:
    """The JSON of a :class:`GuidanceState` with ``fields`` (its fields, in order, ``stats`` a dict of
    :class:`~app.bus.schemas.LoopStats`'s), serialised by pydantic's core without building the models (two
    validated models a period cost several times this, and every field comes from the loop, typed and in
    range by construction).
    What a decoder would refuse is never sent: numbers that are not finite, or negative where the schema
    says non-negative, make the full model validate them, which raises the schema's error."""
    stats = fields["stats"]
    numbers = (*fields["wrench"], fields["stamp"], fields["force_cap_N"], fields["torque_cap_Nm"])
    optional: tuple[float | None, ...] = (fields["distance_m"], fields["orientation_error_rad"], fields["energy_J"])
    optional += (stats["latency_s"], stats["input_stamp"])
    if not (
        all(math.isfinite(v) for v in numbers)
        and all(v is None or (math.isfinite(v) and v >= 0.0) for v in optional)
        and stats["compute_s"] >= 0.0
        and min(fields["force_cap_N"], fields["torque_cap_Nm"]) > 0.0
        and len(fields["wrench"]) == 6
    ):
        return GuidanceState.model_validate(fields).model_dump_json().encode()  # raises for what is wrong
    return pydantic_core.to_json(fields)
