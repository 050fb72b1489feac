"""The simulated trainee: episodes on the study's stitches with and without guidance, in this process."""

from __future__ import annotations

import pytest

from app.study.generator import StudyError, load_study
from app.study.summary import summarise_trainee
from app.study.trainee import episode_row, trainee_stitches
from tests.study.test_study_cli import cli


@pytest.fixture(scope="module")
def first_episode():  # type: ignore[no-untyped-def]
    (index, scenario), *_ = trainee_stitches(load_study(), 1, 1)
    return index, scenario, episode_row((0, index, 1, scenario.model_dump()))


def test_episodes_take_the_stitches_that_have_a_feasible_optimum() -> None:
    chosen = trainee_stitches(load_study(), 1, 2)
    assert [i for i, _ in chosen] == [1, 5]  # seed 1's stitches 0 and 2-4 have no feasible grasp
    with pytest.raises(StudyError):
        trainee_stitches(load_study(), 1, 0)


def test_guidance_brings_the_grasp_taken_to_the_optimum(first_episode) -> None:  # type: ignore[no-untyped-def]
    index, scenario, row = first_episode
    guided, unguided = row["guided"], row["unguided"]
    assert guided["error"] is None and unguided["error"] is None
    assert guided["z_error"] < 0.5 * unguided["z_error"]
    assert guided["peak_force_N"] > 0.0 and unguided["peak_force_N"] == 0.0
    assert unguided["z_taken"] == pytest.approx(row["z_aim"], abs=1e-3)  # no cue: the hand takes its aim
    assert row["episode"] == 0 and row["index"] == index and row["scenario"] == scenario.name


def test_the_same_seed_gives_the_same_episode(first_episode) -> None:  # type: ignore[no-untyped-def]
    index, scenario, row = first_episode
    again = episode_row((0, index, 1, scenario.model_dump()))
    assert again["z_aim"] == row["z_aim"] and again["z_star"] == row["z_star"]
    assert again["guided"]["z_taken"] == row["guided"]["z_taken"]


def _run(needed: bool | None) -> dict:
    return {"regrasp_needed": needed, "error": None if needed is not None else "cannot start", "accepted": True,
            "time_to_grasp_s": 2.0, "peak_force_N": 1.0, "z_error": 0.1}  # fmt: skip


def test_paired_difference_counts_the_discordant_episodes() -> None:
    pairs = [(True, False)] * 3 + [(False, True)] + [(True, True)] * 2 + [(False, False)] * 4 + [(None, False)]
    episodes = [{"unguided": _run(u), "guided": _run(g)} for u, g in pairs]
    summary = summarise_trainee(episodes)
    paired = summary["paired"]
    assert paired["pairs"] == 10 and paired["only_unguided"] == 3 and paired["only_guided"] == 1
    assert paired["difference"] == pytest.approx(0.2)
    assert paired["ci95"][0] < 0.2 < paired["ci95"][1]
    assert summary["unguided"]["stitches"] == 10 and summary["unguided"]["errors"] == 1
    assert summary["guided"]["rate"] == pytest.approx(3 / 11)


def test_bad_episode_counts_exit_2() -> None:
    _, stderr = cli("study", "guidance", "--episodes", "0", "--json", expect=2)
    assert "--episodes" in stderr
