"""The shared parameter check used by the safety limits and the simulated hand."""

from __future__ import annotations

import math

import pytest

from app.control import SafetyLimits
from app.control.errors import InvalidLimit
from app.errors import NeedleGuideError
from app.sim.operator import HandParameters


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, True, "3"])
def test_a_limit_must_be_a_positive_finite_number(value: object) -> None:
    with pytest.raises(InvalidLimit, match="force_cap_N"):
        SafetyLimits(force_cap_N=value)  # type: ignore[arg-type]


def test_zero_is_allowed_only_where_it_means_something() -> None:
    assert HandParameters(gripper_closed_rad=0.0).gripper_closed_rad == 0.0
    with pytest.raises(NeedleGuideError, match="hand parameter gripper_closed_rad"):
        HandParameters(gripper_closed_rad=-0.1)
    with pytest.raises(NeedleGuideError, match="hand parameter reach_duration_s"):
        HandParameters(reach_duration_s=0.0)
