"""The grasp service: judges each ``accept_grasp`` against the live PSM and needle, runs the stitch.

On ``needleguide/command/accept_grasp`` it takes the newest PSM tool pose (``PSM1/measured_cp``, PSM
base frame), joints (``PSM1/measured_js``) and needle pose (``needle/measured_cp``, world frame),
projects the tool onto the grasp manifold and publishes ``needleguide/grasp/taken`` (accepted or not,
z, residuals, the message). An accepted grasp is then executed — the post-grasp stitch with CLIK and
saturation on the PSM's own branch — and ``needleguide/stitch/outcome`` is published, with the figures the
training records keep (minimum joint-limit margin, peak joint speed; :func:`app.sim.stitch_execution.stitch_figures`)
and a resampled joint trace for the dashboard's plots. The work runs in
this process's own thread: a stitch takes a fraction of a second of computation, which must never sit
in the guidance loop's process.

On ``needleguide/command/run_stitch`` (the operator's "Run stitch") it plays the stitch from a grasp z
(default: the optimiser's current z*) without judging any grasp: the outcome goes out on
``needleguide/stitch/outcome`` with ``kind`` "preview" and the command's ``request_id``, so the records
never take it for an attempt's. A request it will not run (z outside the grasp box, no z* yet, the
preview queue full) is counted on the command's key, logged, and answered on ``needleguide/stitch/refused``.
``execute_grasp`` (1 kHz CLIK over the stitch's duration: 2000 steps for sh26-port) takes about 0.1 s on
a quiet core and was seen at 0.2-3 s on the shared, loaded 2-core machine, so the zenoh callback only
queues the request: a worker thread of its own runs it, and an accept never waits behind a preview.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Literal, TypeVar

import numpy as np

from app.bus.cdr import JOINT_STATE, POSE_STAMPED
from app.bus.codec import FrameChecked
from app.bus.messages import JointStateMsg, PoseMsg
from app.bus.schemas import (
    AcceptGrasp,
    Branch,
    GraspTaken,
    JsonCodec,
    Optimum,
    RunStitch,
    StitchOutcome,
    StitchRefused,
    StitchTrace,
)
from app.control.grasp_acceptance import GraspAcceptance, GraspAttempt, judge_grasp
from app.errors import InvalidGraspError, NeedleGuideError
from app.grasp.cost import Branch as IkBranch
from app.grasp.cost import CostBatch
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, transform_inverse
from app.services.runtime import ServiceContext, run_service
from app.services.settings import Settings
from app.sim.stitch_execution import GraspExecution, execute_grasp, stitch_figures

__all__ = ["GraspReferee", "PreviewRefused", "main", "stitch_outcome"]

R = TypeVar("R")
MAX_STATE_AGE_S = 0.5  # PSM and needle poses older than this are not judged
PREVIEW_QUEUE = 2  # run_stitch requests waiting behind the one running; more are refused (each 0.1-3 s)


class PreviewRefused(NeedleGuideError):
    """A ``run_stitch`` the grasp service will not run: no z* to default to, or too many queued."""

    def __init__(self, code: Literal["no_optimum", "busy"], message: str) -> None:
        self.code = code
        super().__init__(message)


class GraspReferee:
    """Subscriptions, publishers and the worker thread of the grasp service."""

    def __init__(self, ctx: ServiceContext, problem: GraspProblem) -> None:
        from app.bus.session import EVENT, declare_latest, declare_publisher, declare_subscriber

        self.ctx = ctx
        self.problem = problem
        # See scoring_problem(); seeded with this service's own H, which is what the optimiser minimises unless
        # its configuration changed (building another problem takes seconds on a loaded machine).
        own = (problem.stitch.n_samples, float(1.0 / problem.cost.inv_lambda), float(problem.cost.w_manip))
        self._scored: tuple[tuple[int, float, float], GraspProblem] = (own, problem)
        robot, app = ctx.keys.robot, ctx.keys.app
        psm_cp, needle = (
            FrameChecked(POSE_STAMPED, robot.frame_of(n)) for n in ("psm_measured_cp", "needle_measured_cp")
        )
        self._psm_cp = declare_latest(ctx.session, robot.psm_measured_cp, psm_cp, counters=ctx.counters)
        self._psm_js = declare_latest(ctx.session, robot.psm_measured_js, JOINT_STATE, counters=ctx.counters)
        self._needle = declare_latest(ctx.session, robot.needle_measured_cp, needle, counters=ctx.counters)
        self._optimum = declare_latest(ctx.session, app.optimiser_optimum, JsonCodec(Optimum), counters=ctx.counters)
        self._taken = declare_publisher(ctx.session, app.grasp_taken, JsonCodec(GraspTaken), qos=EVENT)
        self._outcome = declare_publisher(ctx.session, app.stitch_outcome, JsonCodec(StitchOutcome), qos=EVENT)
        self._refused = declare_publisher(ctx.session, app.stitch_refused, JsonCodec(StitchRefused), qos=EVENT)
        self._requests: queue.Queue[AcceptGrasp] = queue.Queue(maxsize=4)
        self._previews: queue.Queue[RunStitch] = queue.Queue(maxsize=PREVIEW_QUEUE)
        self.previews_run = 0
        self.previews_refused = 0
        self.last_preview_s: float | None = None  # execute_grasp time of the latest preview [s]
        self._command = declare_subscriber(
            ctx.session, app.command("accept_grasp"), JsonCodec(AcceptGrasp), self._on_accept, counters=ctx.counters
        )
        self._run_stitch = declare_subscriber(
            ctx.session, app.command("run_stitch"), JsonCodec(RunStitch), self._on_run_stitch, counters=ctx.counters
        )
        for closer in (
            self._psm_cp,
            self._psm_js,
            self._needle,
            self._optimum,
            self._taken,
            self._outcome,
            self._refused,
            self._command,
            self._run_stitch,
        ):
            ctx.on_close(closer.close)

    def _on_accept(self, received: object) -> None:
        try:
            self._requests.put_nowait(received.message)  # type: ignore[attr-defined]
        except queue.Full:
            self.ctx.log.warning("accept_grasp dropped: %d attempts already queued", self._requests.maxsize)

    def _on_run_stitch(self, received: object) -> None:
        request: RunStitch = received.message  # type: ignore[attr-defined]
        try:
            self._previews.put_nowait(request)
        except queue.Full:
            self._refuse(request, PreviewRefused("busy", f"{PREVIEW_QUEUE} stitch previews already queued; try again"))

    def _serve(self, requests: queue.Queue[R], handle: Callable[[R], None]) -> None:
        """One worker: take each request off ``requests`` and ``handle`` it, until ``ctx.stop``."""
        while not self.ctx.stop.is_set():
            try:
                request = requests.get(timeout=0.1)
            except queue.Empty:
                continue
            handle(request)

    def run(self) -> None:
        """The accept worker: one ``accept_grasp`` at a time."""
        self._serve(self._requests, self._judge_request)

    def _judge_request(self, request: AcceptGrasp) -> None:
        try:
            self.judge(user=request.user)
        except NeedleGuideError as exc:
            self.ctx.log.warning("accept_grasp refused: %s", exc)

    def run_previews(self) -> None:
        """The preview worker: one ``run_stitch`` at a time; nothing it meets stops it."""
        self._serve(self._previews, self._preview_request)

    def _preview_request(self, request: RunStitch) -> None:
        try:
            self.preview(request)
        except NeedleGuideError as exc:
            self._refuse(request, exc)
        except Exception as exc:  # a bug in the stitch must not end the worker: count it, answer, go on
            self.ctx.counters.handler_error(self.ctx.keys.app.command("run_stitch"), exc)
            self._refuse(request, exc, counted=True)

    def start(self) -> list[threading.Thread]:
        """Start the accept and preview workers (daemon threads that end with ``ctx.stop``)."""
        threads = [
            threading.Thread(target=self.run, name="grasp-referee", daemon=True),
            threading.Thread(target=self.run_previews, name="grasp-preview", daemon=True),
        ]
        for thread in threads:
            thread.start()
        return threads

    # ------------------------------------------------------------------ one preview
    def preview_z(self, request: RunStitch) -> Array:
        """The grasp to preview: the request's z, else z*; InvalidGraspError outside the grasp box."""
        if request.z is not None:
            z = np.asarray(request.z, dtype=float)
        else:
            z_star = self.z_star()
            if z_star is None:
                raise PreviewRefused("no_optimum", "no feasible optimum z* yet: give z = [n, alpha]")
            z = z_star
        return self.problem.manifold.check(z)

    def preview(self, request: RunStitch) -> StitchOutcome:
        """Run the stitch from the requested grasp and publish it as a preview outcome."""
        z = self.preview_z(request)
        started = time.perf_counter()
        execution = execute_grasp(self.problem, z)
        self.last_preview_s = time.perf_counter() - started
        outcome = stitch_outcome(execution, (float(z[0]), float(z[1])), kind="preview", request_id=request.request_id)
        self._outcome.put(outcome)
        self.previews_run += 1
        self.ctx.log.info(
            "run_stitch %s at z = [%.4f, %.4f]: %s in %.2f s",
            request.request_id,
            z[0],
            z[1],
            "limit contact" if outcome.joint_limit_hit else "near-singular" if outcome.near_singular else "clear",
            self.last_preview_s,
        )
        return outcome

    def _refuse(self, request: RunStitch, error: Exception, *, counted: bool = False) -> None:
        reason = str(error) or type(error).__name__
        self.previews_refused += 1
        if not counted:  # the counters log it (rate-limited) with the key
            self.ctx.counters.reject(self.ctx.keys.app.command("run_stitch"), f"run_stitch refused: {reason}")
        code: Literal["invalid_z", "no_optimum", "busy", "error"] = (
            "invalid_z" if isinstance(error, InvalidGraspError) else getattr(error, "code", "error")
        )
        self._refused.put(
            StitchRefused(stamp=time.time(), request_id=request.request_id, code=code, reason=reason[:512])
        )

    # ------------------------------------------------------------------ one attempt
    def _fresh(self, latest: object, what: str) -> object:
        received = latest.get()  # type: ignore[attr-defined]
        if received is None or time.monotonic() - received.arrival_s > MAX_STATE_AGE_S:
            raise NeedleGuideError(f"no fresh {what} (newer than {MAX_STATE_AGE_S} s) to judge the grasp against")
        return received.message

    def judge(self, *, user: str | None = None) -> GraspAttempt:
        """Judge the tool against the needle now and publish the grasp taken (``user``: who asked); then, if
        accepted, run the stitch from it and publish its outcome. The verdict goes out before the stitch runs
        (0.1 s on a quiet core, seconds on a loaded one): the operator closed the jaws now."""
        tip: PoseMsg = self._fresh(self._psm_cp, "PSM1/measured_cp")  # type: ignore[assignment]
        joints: JointStateMsg = self._fresh(self._psm_js, "PSM1/measured_js")  # type: ignore[assignment]
        needle: PoseMsg = self._fresh(self._needle, "needle/measured_cp")  # type: ignore[assignment]
        T_base_needle = transform_inverse(self.problem.stitch.T_world_base) @ needle.to_transform()
        acceptance, branch = judge_grasp(self.problem, T_base_needle, tip.to_transform(), joints.position)
        self._publish_taken(acceptance, branch, user, needle.to_transform())
        if branch is None:
            return GraspAttempt(acceptance, None)
        execution = execute_grasp(self.problem, acceptance.z_taken, branch=branch)
        z = acceptance.z_taken
        self._outcome.put(stitch_outcome(execution, (float(z[0]), float(z[1]))))
        return GraspAttempt(acceptance, execution)

    def z_star(self) -> Array | None:
        """The optimiser's newest feasible z*, or None."""
        received = self._optimum.get()
        if received is None or not received.message.feasible or received.message.z_star is None:
            return None
        return np.asarray(received.message.z_star, dtype=float)

    def scoring_problem(self) -> GraspProblem:
        """The problem whose H the newest optimum minimised (``Optimum.cost``: samples and weights, which the
        optimiser's configuration may have changed), so H(z) here and z*'s H there are the same function;
        this service's own when the optimum says nothing."""
        received = self._optimum.get()
        definition = None if received is None else received.message.cost
        if definition is None:
            return self.problem
        key = (definition.samples, definition.joint_limit_lambda, definition.manipulability_weight)
        if self._scored[0] != key:
            scored = GraspProblem.from_scenario(self.problem.scenario, samples=definition.samples).with_cost(
                joint_limit_lambda=definition.joint_limit_lambda,
                manipulability_weight=definition.manipulability_weight,
            )
            self._scored = (key, scored)
        return self._scored[1]

    def H_at(self, z: Array, T_world_needle: Array | None) -> CostBatch:
        """H of grasp ``z`` with the stitch where the needle is (measured), as the optimiser computes z*'s."""
        problem = self.scoring_problem()
        cost = problem.cost
        if T_world_needle is not None:
            T_delta = T_world_needle @ transform_inverse(problem.stitch.T_world_needle(0.0))
            cost = cost.with_stitch(problem.stitch.moved(T_delta))
        return cost.evaluate(problem.manifold.clip(z))

    def _publish_taken(
        self,
        acc: GraspAcceptance,
        branch: IkBranch | None,
        user: str | None = None,
        T_world_needle: Array | None = None,
    ) -> None:
        """``grasp/taken`` for a verdict; ``branch``: the one the PSM is on when accepted (it executes on it)."""
        z = acc.z_taken
        batch = self.H_at(z, T_world_needle)
        z_star = self.z_star()
        distance = 0.0
        if z_star is not None:
            # Between the points the jaws hold (the grasp distance along the jaws from the tool tip).
            T_a, T_b = self.problem.manifold.T_needle_held(z), self.problem.manifold.T_needle_held(z_star)
            distance = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
        # The branch the PSM is on when it executes, else the cheapest one, else the jaw orientation alone.
        on = branch if branch is not None else batch.branch(0)
        taken_branch = (
            Branch(jaw_flipped=on.jaw_flipped, roll_turns=on.roll_turns)
            if on
            else Branch(jaw_flipped=acc.jaw_flipped, roll_turns=0)
        )
        self._taken.put(
            GraspTaken(
                stamp=time.time(),
                z=(float(z[0]), float(z[1])),
                branch=taken_branch,
                H=float(batch.H[0]) if batch.feasible[0] and acc.range_reason is None else None,
                distance_m=distance,
                accepted=acc.accepted,
                position_residual_mm=acc.position_residual_mm,
                angle_residual_deg=acc.angle_residual_deg,
                message=acc.message,
                user=user,
            )
        )
        self.ctx.log.info("%s", acc.message)


def _vector6(row: Array) -> tuple[float, float, float, float, float, float]:
    return tuple(float(v) for v in row)  # type: ignore[return-value]


def stitch_outcome(
    execution: GraspExecution,
    z: tuple[float, float],
    *,
    stamp: float | None = None,
    kind: Literal["accepted", "preview"] = "accepted",
    request_id: str | None = None,
) -> StitchOutcome:
    """The ``stitch/outcome`` payload of one executed stitch, its record figures, its flags and its trace."""
    summary = execution.summary()
    figures = stitch_figures(execution.run)
    hit = figures.joint_limit_hit
    return StitchOutcome(
        kind=kind,
        request_id=request_id,
        near_singular=figures.near_singular_joint is not None,
        near_singular_joint=figures.near_singular_joint,
        near_singular_speed_rad_s=figures.near_singular_speed_rad_s if figures.near_singular_joint else None,
        near_singular_limit_rad_s=figures.near_singular_limit_rad_s if figures.near_singular_joint else None,
        stamp=time.time() if stamp is None else stamp,
        success=not hit,
        reason=f"joints {summary['saturated_joints']} saturated" if hit else None,
        z=z,
        max_tracking_error_m=float(summary["max_tracking_error_m"]),  # type: ignore[arg-type]
        max_orientation_error_rad=float(summary["max_orientation_error_rad"]),  # type: ignore[arg-type]
        joint_limit_hit=hit,
        min_limit_margin=figures.min_limit_margin,
        min_limit_margin_joint=figures.min_limit_margin_joint,
        peak_joint_speed_rad_s=figures.peak_joint_speed_rad_s,
        peak_joint_speed_joint=figures.peak_joint_speed_joint,
        trace=StitchTrace(
            t_s=[float(t) for t in figures.t_s],
            q=[_vector6(row) for row in figures.q],
            speed=[_vector6(row) for row in figures.speed],
            lower=_vector6(figures.lower),
            upper=_vector6(figures.upper),
        ),
    )


def _body(ctx: ServiceContext) -> None:
    problem = GraspProblem.from_name(ctx.settings.scenario)
    referee = GraspReferee(ctx, problem)
    workers = referee.start()
    ctx.stop.wait()
    for worker in workers:
        worker.join(timeout=5.0)


def main(settings: Settings) -> int:
    return run_service("grasp", settings, _body)
