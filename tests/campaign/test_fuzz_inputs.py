"""Every decoder and loader under hypothesis mutations: a valid value or the typed error, nothing else."""

from __future__ import annotations

from app.campaign.fuzz import decoder_targets, fuzz_inputs, loader_targets


def test_every_codec_schema_and_loader_is_a_target() -> None:
    names = set(decoder_targets()) | set(loader_targets())
    expected = {
        "cdr/JointState", "cdr/PoseStamped", "cdr/Empty", "cdr/StateCommand", "json/GuidanceState", "json/Optimum",
        "json/Gains", "json/Command (any key)", "loader/psm", "loader/mtm", "loader/needles",
        "loader/scenario/sh26-port", "loader/Settings", "loader/OptimiserConfig",
    }  # fmt: skip
    assert expected <= names, sorted(expected - names)


def test_mutated_inputs_get_typed_errors_only_and_leave_no_partial_state() -> None:
    result = fuzz_inputs(examples=40)
    crashed = {k: v for k, v in result.figures["targets"].items() if v["crashes"]}  # type: ignore[union-attr]
    assert not crashed, crashed
    assert result.passed, result.failed_checks
