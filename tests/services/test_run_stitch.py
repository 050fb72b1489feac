"""``run_stitch`` over a real Zenoh session: the grasp service answers with a matching preview outcome; a bad z
is refused (typed, counted, answered) and the service answers the next; a full preview queue refuses."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from app.bus.counters import MessageCounters
from app.bus.schemas import JsonCodec, RunStitch, StitchOutcome, StitchRefused, encode
from app.bus.session import EVENT, declare_publisher, declare_subscriber
from app.grasp import GraspProblem
from app.services.grasp import GraspReferee, stitch_outcome
from app.sim.stitch_execution import execute_grasp
from tests.services.referee import SCENARIO, publish_optimum, running_referee, z_star
from tests.services.support import Inbox

ANSWER_TIMEOUT_S = 30.0  # a preview is 0.3-3 s of CLIK on the shared machine; a few may queue


@pytest.fixture(scope="module")
def problem() -> GraspProblem:
    return GraspProblem.from_name(SCENARIO)


@pytest.fixture(scope="module")
def referee(endpoint: str) -> Iterator[GraspReferee]:
    with running_referee(endpoint) as running:
        yield running


class Answers:
    """The client's side of ``run_stitch``: the command publisher and inboxes of both answers."""

    def __init__(self, client: zenoh.Session, referee: GraspReferee) -> None:
        app = referee.ctx.keys.app
        self.key = app.command("run_stitch")
        self.counters = MessageCounters()
        self.outcomes: Inbox[StitchOutcome] = Inbox()
        self.refusals: Inbox[StitchRefused] = Inbox()
        c = self.counters
        self._closers = [
            declare_subscriber(client, app.stitch_outcome, JsonCodec(StitchOutcome), self.outcomes, counters=c),
            declare_subscriber(client, app.stitch_refused, JsonCodec(StitchRefused), self.refusals, counters=c),
        ]
        self.command = declare_publisher(client, self.key, JsonCodec(RunStitch), qos=EVENT)
        self._closers.append(self.command)
        assert self.command.wait_for_subscribers(10.0)

    def send(self, request_id: str, z: tuple[float, float] | None = None) -> None:
        self.command.put(RunStitch(stamp=1.0, request_id=request_id, z=z))

    def outcome(self, request_id: str) -> StitchOutcome:
        return self.outcomes.wait_for(lambda m: m.request_id == request_id, ANSWER_TIMEOUT_S)[1]

    def refusal(self, request_id: str) -> StitchRefused:
        return self.refusals.wait_for(lambda m: m.request_id == request_id, ANSWER_TIMEOUT_S)[1]

    def close(self) -> None:
        for closer in self._closers:
            closer.close()


@pytest.fixture
def answers(client: zenoh.Session, referee: GraspReferee) -> Iterator[Answers]:
    opened = Answers(client, referee)
    yield opened
    opened.close()


def test_run_stitch_answers_with_the_preview_of_z_star(
    client: zenoh.Session, referee: GraspReferee, answers: Answers, problem: GraspProblem
) -> None:
    z = z_star(problem)
    publish_optimum(client, referee, z)
    answers.send("from-z-star")
    outcome = answers.outcome("from-z-star")
    assert outcome.kind == "preview" and outcome.request_id == "from-z-star"
    np.testing.assert_allclose(outcome.z, z, atol=1e-12)
    assert outcome.trace is not None and len(outcome.trace.t_s) == len(outcome.trace.q) == 101
    # The same stitch computed here, without the bus: the service ran exactly this one.
    expected = stitch_outcome(execute_grasp(problem, z), (float(z[0]), float(z[1])), kind="preview", request_id="x")
    assert outcome.min_limit_margin == pytest.approx(expected.min_limit_margin, abs=1e-12)
    assert outcome.peak_joint_speed_rad_s == pytest.approx(expected.peak_joint_speed_rad_s, abs=1e-9)
    assert not outcome.joint_limit_hit and outcome.near_singular is False and outcome.success
    assert outcome.min_limit_margin is not None and outcome.min_limit_margin > 0.0
    assert referee.last_preview_s is not None and referee.last_preview_s > 0.0
    print(f"execute_grasp of the preview: {referee.last_preview_s:.2f} s")


def test_a_given_z_at_the_edge_of_the_box_flags_limit_contact(referee: GraspReferee, answers: Answers) -> None:
    """z = [n-, alpha_min], the swage end of the usable range: the wrist yaw passes its limit (measured: joint 6
    at 83.9 deg > 80 at s = 0.78)."""
    z = (float(referee.problem.manifold.n_min), float(referee.problem.manifold.alpha_min))
    answers.send("edge", z)
    outcome = answers.outcome("edge")
    assert outcome.z == z and outcome.joint_limit_hit and not outcome.success
    assert outcome.min_limit_margin == 0.0 and outcome.min_limit_margin_joint is not None


def test_bad_z_is_refused_counted_and_the_next_request_is_answered(referee: GraspReferee, answers: Answers) -> None:
    key = answers.key
    before = referee.ctx.counters.get(key).rejected
    refused_before = referee.previews_refused
    # NaN cannot be built into a RunStitch; a raw sender can still put it on the wire (as JSON's NaN literal).
    # Through the same publisher as the next request, so the service hears them in this order.
    answers.command.put_bytes(encode(RunStitch(stamp=1.0, request_id="nan", z=(0.5, 0.0))).replace(b"0.5", b"NaN"))
    answers.send("out-of-range", (0.9, 0.0))  # on the needle, but beyond the usable range's n+ = 0.7
    refusal = answers.refusal("out-of-range")
    assert refusal.code == "invalid_z" and "grasp box: n in [0.15, 0.7]" in refusal.reason
    # Both counted on the command's key (the NaN by the decoder, in order before the second request).
    counts = referee.ctx.counters.get(key)
    assert counts.rejected == before + 2
    assert counts.last_reason is not None and "grasp box" in counts.last_reason
    assert referee.previews_refused == refused_before + 1
    answers.send("after-the-refusals", (0.3, 0.1))
    assert answers.outcome("after-the-refusals").z == (0.3, 0.1)
    assert all(m.request_id != "after-the-refusals" for _, m in answers.refusals.items)


def test_a_full_preview_queue_refuses_as_busy(referee: GraspReferee, answers: Answers) -> None:
    ids = [f"burst-{k}" for k in range(5)]
    for request_id in ids:  # microseconds apart: one runs, two wait, the rest find the queue full
        answers.send(request_id, (0.2, 0.0))
    busy = answers.refusals.wait_for(lambda m: m.request_id in ids, ANSWER_TIMEOUT_S)[1]
    assert busy.code == "busy"
    answered = [answers.outcome(i) for i in ids if not any(m.request_id == i for _, m in answers.refusals.items)]
    assert 1 <= len(answered) <= 3
    assert all(o.kind == "preview" and o.z == (0.2, 0.0) for o in answered)
