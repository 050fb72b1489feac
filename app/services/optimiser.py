"""The optimiser service: z*, the ranked alternatives and the cost map, kept current as the needle moves.

Start with ``python -m app.services.optimiser [--connect tcp/127.0.0.1:7447] [--scenario paper-exp1]``
(or ``needleguide service optimiser``). On start, and after ``scenario``/``reset`` commands, it runs the
global search (cost map, every basin refined; :func:`app.optimiser.global_optimise`) and publishes
``needleguide/optimiser/optimum`` and ``needleguide/optimiser/costmap``. Afterwards it follows the needle:

- ``needle/measured_cp`` (PoseStamped, needle frame in the **world** frame of the scenario) gives the
  displacement ``T_delta = T_world_needle_measured · T_world_needle_start⁻¹`` of the tracked needle from
  the scenario's start pose; the stitch becomes ``Stitch.moved(T_delta)`` and the optimum is found again
  from the previous z* (:class:`app.optimiser.WarmOptimiser`), at most ``1 / min_interval_s`` times a second.
- ``needle_nudge`` moves the needle the optimiser assumes (translation added, rotation about the needle
  origin, world axes) only while no tracker publishes ``needle/measured_cp`` (none within
  ``TRACKER_TIMEOUT_S``): with a tracker, the tracker applies the nudge and its measurement is the truth.
- If z* became infeasible on the moved stitch, an infeasible optimum ("re-optimising") goes out at once,
  so the guidance drops its cue, and then the global search runs.

Every optimum carries ``T_psmbase_tip``: the PSM tool-tip pose of z* in the PSM base (RCM) frame with the
needle where it is now, at the stitch start (s = 0), on z*'s branch — the guidance's target. A solve that
yields NaN, no feasible grasp, or an unreachable target publishes ``feasible: false`` with the reason.
The newest optimum is republished every ``REPUBLISH_INTERVAL_S`` for services that join later.

Subscriber callbacks only store what arrived and wake the service thread; every solve runs in that thread.
Config (``needleguide/config/optimiser/get|set``): ``grid``, ``samples``, ``joint_limit_lambda``,
``manipulability_weight``, ``max_seeds``, ``min_interval_s``,
``max_alternatives`` (settable), ``scenario`` and ``solves`` (read only).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from app.bus.cdr import POSE_STAMPED
from app.bus.codec import FrameChecked
from app.bus.messages import PoseMsg
from app.bus.schemas import (
    MAX_OPTIMUM_HISTORY,
    Branch,
    CommandCodec,
    ConfigValue,
    CostDefinition,
    Costmap,
    GraspCandidate,
    Iterate,
    JsonCodec,
    NeedleNudge,
    Optimum,
    Payload,
    Pose,
    Reset,
    Scenario,
)
from app.errors import NeedleGuideError
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, make_transform, quaternion_xyzw_from_matrix, transform_inverse
from app.optimiser import (
    CostMap,
    DescentResult,
    WarmOptimiser,
    compute_cost_map,
    global_optimise,
    projected_gradient_descent,
)
from app.services.runtime import ServiceContext, run_service
from app.services.settings import Settings
from app.sim.episode import psm_grasp_pose

__all__ = [
    "OptimiserConfig",
    "OptimumTracker",
    "Solution",
    "main",
]

REPUBLISH_INTERVAL_S = 1.0  # [s] the newest optimum again, for late subscribers
COSTMAP_INTERVAL_S = 1.0  # [s] at most one cost map per second (docs/bus.md)
TRACKER_TIMEOUT_S = 1.0  # [s] without a needle measurement for this long, nudges move the assumed needle
MOVE_TOLERANCE_M = 1e-4  # [m] a needle move smaller than this (and the angle below) is not re-optimised
MOVE_TOLERANCE_RAD = 1e-3  # [rad]
IDLE_WAIT_S = 0.05  # [s] the service thread wakes at least this often (periodic work, stop)
OPTIMISER_NICENESS = 5  # background work: on 2 cores the 1 kHz guidance loop must win the CPU
MAX_GRID = 128  # cells per side: a 128 x 128 map always fits the JSON size limit (app.bus.schemas)
MAX_COST_WEIGHT = 1e3  # joint_limit_lambda, manipulability_weight: at most this (CostDefinition allows no more)


@dataclass(frozen=True)
class OptimiserConfig:
    """What the search uses; validated on construction (ValueError with what is allowed)."""

    grid: int = 24  # cost-map cells per side (n and alpha)
    samples: int | None = None  # stitch samples N of eq. 11; None: the scenario's
    max_seeds: int = 8  # basins refined by the global search
    min_interval_s: float = 1.0 / 30.0  # [s] between two re-optimisations (docs/bus.md: <= 30 Hz)
    max_alternatives: int = 8  # ranked alternatives published besides z*
    joint_limit_lambda: float | None = None  # lambda of eq. 9 (h_j / lambda); None: the scenario's
    manipulability_weight: float | None = None  # w_s of eq. 8; None: the scenario's

    def __post_init__(self) -> None:
        checks = (
            ("grid", self.grid, 2, MAX_GRID),
            ("max_seeds", self.max_seeds, 1, 64),
            ("max_alternatives", self.max_alternatives, 0, 63),
        )
        for name, value, lo, hi in checks:
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
        if self.samples is not None and (
            isinstance(self.samples, bool) or not isinstance(self.samples, int) or not 5 <= self.samples <= 1001
        ):
            raise ValueError(f"samples must be an integer in [5, 1001], got {self.samples!r}")
        weights: tuple[tuple[str, float | None, bool], ...] = (
            ("joint_limit_lambda", self.joint_limit_lambda, False),
            ("manipulability_weight", self.manipulability_weight, True),
        )
        for name, weight, zero_allowed in weights:
            if weight is not None and not _weight_ok(weight, zero_allowed=zero_allowed):
                bound = "[0, 1000]" if zero_allowed else "(0, 1000]"
                raise ValueError(f"{name} must be a number in {bound}, got {weight!r}")
        interval = self.min_interval_s
        if isinstance(interval, bool) or not isinstance(interval, int | float) or not 0.0 <= interval <= 10.0:
            raise ValueError(f"min_interval_s must be a number of seconds in [0, 10], got {interval!r}")

    def with_values(self, values: Mapping[str, ConfigValue]) -> OptimiserConfig:
        settable = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(values) - settable)
        if unknown:
            raise ValueError(f"unknown or read-only optimiser settings {unknown}; settable: {sorted(settable)}")
        changes = dict(values)
        for name in ("min_interval_s", "joint_limit_lambda", "manipulability_weight"):
            if isinstance(changes.get(name), int) and not isinstance(changes[name], bool):
                changes[name] = float(changes[name])  # type: ignore[arg-type]
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def _weight_ok(value: object, *, zero_allowed: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return False
    return (value >= 0.0 if zero_allowed else value > 0.0) and value <= MAX_COST_WEIGHT


@dataclass(frozen=True)
class Solution:
    """One solve: the optimum payload, and the cost map when the solve made one."""

    optimum: Optimum
    cost_map: CostMap | None


def pose_payload(T: Array) -> Pose:
    """A 4x4 transform as the JSON :class:`Pose` (quaternion order through app.kinematics.se3)."""
    q = quaternion_xyzw_from_matrix(T[:3, :3])
    return Pose(position_m=tuple(float(v) for v in T[:3, 3]), quaternion_xyzw=tuple(float(v) for v in q))  # type: ignore[arg-type]


def costmap_payload(cmap: CostMap, stamp: float) -> Costmap:
    rows = [[float(h) if math.isfinite(h) else None for h in row] for row in cmap.H]
    return Costmap(stamp=stamp, n=[float(v) for v in cmap.n], alpha=[float(v) for v in cmap.alpha], H=rows)


def _branch(descent: DescentResult) -> Branch | None:
    return None if descent.branch is None else Branch(**descent.branch.as_dict())  # type: ignore[arg-type]


def descent_history(descent: DescentResult, limit: int = MAX_OPTIMUM_HISTORY) -> list[Iterate]:
    """The descent's start and accepted iterates (H never increases along them); evenly thinned to ``limit``
    entries, the first and the last kept, if the descent took more steps."""
    count = min(len(descent.history_z), len(descent.history_H))
    keep = [int(k) for k in np.unique(np.rint(np.linspace(0, count - 1, min(count, limit))))] if count else []
    return [
        Iterate(z=(float(descent.history_z[k][0]), float(descent.history_z[k][1])), H=float(descent.history_H[k]))
        for k in keep
        if math.isfinite(descent.history_H[k])
    ]


def _finite_result(descent: DescentResult) -> bool:
    return bool(np.all(np.isfinite(descent.z)) and math.isfinite(descent.H) and descent.branch is not None)


def _infeasible(reason: str, *, needle_stamp: float | None, solve_time_s: float | None = None) -> Optimum:
    return Optimum(
        stamp=time.time(), feasible=False, reason=reason[:500], needle_stamp=needle_stamp, solve_time_s=solve_time_s
    )


class OptimumTracker:
    """The scenario, the needle's displacement from its start pose, and the optimum for it. No bus."""

    def __init__(self, scenario: str, config: OptimiserConfig | None = None) -> None:
        self.config = config if config is not None else OptimiserConfig()
        self.solves = 0
        self.load(scenario)

    # ------------------------------------------------------------------ state
    def load(self, scenario: str) -> None:
        """Load ``scenario`` (UnknownNameError/DescriptionError if it cannot be); needle back at its start."""
        self.base = GraspProblem.from_name(scenario, samples=self.config.samples).with_cost(
            joint_limit_lambda=self.config.joint_limit_lambda, manipulability_weight=self.config.manipulability_weight
        )
        self.scenario = scenario
        self.T_world_needle_start = self.base.stitch.T_world_needle(0.0)
        self.T_delta_world = np.eye(4)
        self.problem = self.base
        self.warm: WarmOptimiser | None = None
        self.alternatives: list[Array] = []

    def reconfigure(self, config: OptimiserConfig) -> None:
        resample = self.cost_changed(config)
        self.config = config
        if resample:
            T_delta = self.T_delta_world
            self.load(self.scenario)
            self.T_delta_world = T_delta

    def cost_changed(self, config: OptimiserConfig) -> bool:
        """Whether ``config`` defines another H than the one in use (samples or weights)."""
        fields = ("samples", "joint_limit_lambda", "manipulability_weight")
        return any(getattr(config, f) != getattr(self.config, f) for f in fields)

    def cost_definition(self) -> CostDefinition:
        cost = self.problem.cost
        return CostDefinition(
            samples=self.problem.stitch.n_samples,
            joint_limit_lambda=float(1.0 / cost.inv_lambda),
            manipulability_weight=float(cost.w_manip),
        )

    @property
    def T_world_needle(self) -> Array:
        """Where the optimiser believes the needle is now (world frame)."""
        return self.T_delta_world @ self.T_world_needle_start

    def displacement_from_measurement(self, T_world_needle: Array) -> Array:
        return T_world_needle @ transform_inverse(self.T_world_needle_start)

    def nudged(self, nudge: NeedleNudge) -> Array:
        """The displacement after ``nudge``: translation added, rotation about the needle origin, world axes."""
        rotvec = np.asarray(nudge.rotation_rad, dtype=float)
        angle = float(np.linalg.norm(rotvec))
        R = np.eye(3)
        if angle > 0.0:
            k = rotvec / angle
            K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
            R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)
        T_now = self.T_world_needle
        T_new = make_transform(R @ T_now[:3, :3], T_now[:3, 3] + np.asarray(nudge.translation_m, dtype=float))
        return self.displacement_from_measurement(T_new)

    def moved_beyond_tolerance(self, T_delta_world: Array) -> bool:
        change = T_delta_world @ transform_inverse(self.T_delta_world)
        angle = math.acos(max(-1.0, min(1.0, (float(np.trace(change[:3, :3])) - 1.0) / 2.0)))
        return float(np.linalg.norm(change[:3, 3])) > MOVE_TOLERANCE_M or angle > MOVE_TOLERANCE_RAD

    def _move_problem(self, T_delta_world: Array) -> None:
        self.T_delta_world = np.array(T_delta_world, dtype=float)
        stitch = self.base.stitch.moved(self.T_delta_world)
        self.problem = dataclasses.replace(self.base, stitch=stitch, cost=self.base.cost.with_stitch(stitch))

    # ------------------------------------------------------------------ solves
    def solve_global(self, *, needle_stamp: float | None = None) -> Solution:
        """The global search for the current needle pose; resets the warm start and the alternatives."""
        start = time.perf_counter()
        self.solves += 1
        result = global_optimise(self.problem.cost, grid=self.config.grid, max_seeds=self.config.max_seeds)
        elapsed = time.perf_counter() - start
        best = result.best
        if best is None or not _finite_result(best.descent):
            self.warm, self.alternatives = None, []
            reason = "no feasible grasp on this stitch"
            cell = result.cost_map.best_cell()
            if cell is None:
                reason += f"; e.g. at z = [0, 0]: {result.cost_map.reason(0, 0)}"
            return Solution(_infeasible(reason, needle_stamp=needle_stamp, solve_time_s=elapsed), result.cost_map)
        self.warm = WarmOptimiser(self.problem.cost, z0=best.descent.z)
        self.alternatives = [np.asarray(m.z, dtype=float) for m in result.minima[1:]]
        return Solution(self._optimum(best.descent, needle_stamp, time.perf_counter() - start), result.cost_map)

    def solve_moved(self, T_delta_world: Array, *, needle_stamp: float | None = None) -> Solution | None:
        """Warm re-optimisation after a move; None if z* became infeasible (the caller then goes global)."""
        self._move_problem(T_delta_world)
        if self.warm is None or self.warm.z_opt is None:
            return None
        if not math.isfinite(self.problem.cost.value(self.warm.z_opt)):
            return None
        start = time.perf_counter()
        self.solves += 1
        update = self.warm.update(self.problem.stitch)
        if not update.warm or not _finite_result(update.result):
            return None
        self.alternatives = self._follow_alternatives(update.result.z)
        return Solution(self._optimum(update.result, needle_stamp, time.perf_counter() - start), None)

    def cost_map(self) -> CostMap:
        return compute_cost_map(self.problem.cost, self.config.grid)

    def _follow_alternatives(self, z_star: Array) -> list[Array]:
        span = self.problem.manifold.upper - self.problem.manifold.lower
        kept: list[Array] = []
        for z in self.alternatives:
            res = projected_gradient_descent(self.problem.cost, z)
            distinct = all(np.linalg.norm((res.z - other) / span) > 2e-2 for other in [z_star, *kept])
            if math.isfinite(res.H) and distinct:
                kept.append(res.z)
        return kept

    def _optimum(self, best: DescentResult, needle_stamp: float | None, solve_time_s: float) -> Optimum:
        branch = _branch(best)
        try:
            T_psmbase_tip, _ = psm_grasp_pose(self.problem, best.z, self.problem.stitch.T_base_needle_at(0.0))
        except NeedleGuideError as exc:
            self.warm = None
            return _infeasible(f"z* has no PSM pose: {exc}", needle_stamp=needle_stamp, solve_time_s=solve_time_s)
        candidates = []
        for z in self.alternatives[: self.config.max_alternatives]:
            batch = self.problem.cost.evaluate(z[None, :])
            alt_branch = batch.branch(0)
            if math.isfinite(float(batch.H[0])) and alt_branch is not None:
                candidates.append(
                    GraspCandidate(
                        z=(float(z[0]), float(z[1])),
                        H=float(batch.H[0]),
                        branch=Branch(**alt_branch.as_dict()),  # type: ignore[arg-type]
                    )
                )
        candidates.sort(key=lambda c: c.H)
        assert branch is not None  # _finite_result checked it
        return Optimum(
            stamp=time.time(),
            feasible=True,
            z_star=(float(best.z[0]), float(best.z[1])),
            H=float(best.H),
            branch=branch,
            alternatives=candidates,
            needle_stamp=needle_stamp,
            solve_time_s=solve_time_s,
            T_psmbase_tip=pose_payload(T_psmbase_tip),
            history=descent_history(best),
            cost=self.cost_definition(),
        )


# ------------------------------------------------------------------------------------------------ service


class _Inbox:
    """What the subscriber callbacks hand to the service thread: the newest needle pose and the commands."""

    def __init__(self) -> None:
        self.wake = threading.Event()
        self.commands: queue.SimpleQueue[tuple[str, object]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._needle: tuple[PoseMsg, float] | None = None  # message, arrival (monotonic)
        self.last_needle_arrival_s = -math.inf

    def needle(self, message: PoseMsg, arrival_s: float) -> None:
        with self._lock:
            self._needle = (message, arrival_s)
            self.last_needle_arrival_s = arrival_s
        self.wake.set()

    def take_needle(self) -> tuple[PoseMsg, float] | None:
        with self._lock:
            out, self._needle = self._needle, None
        return out

    def put(self, kind: str, item: object) -> None:
        self.commands.put((kind, item))
        self.wake.set()


class OptimiserService:
    """Glue between :class:`OptimumTracker` and the bus; everything but storing input runs in ``run``."""

    def __init__(self, ctx: ServiceContext) -> None:
        from app.bus.session import BULK, EVENT, declare_publisher

        self.ctx = ctx
        self.tracker = OptimumTracker(ctx.settings.scenario)
        self.inbox = _Inbox()
        app = ctx.keys.app
        self.optimum_pub = declare_publisher(ctx.session, app.optimiser_optimum, JsonCodec(Optimum), qos=EVENT)
        self.costmap_pub = declare_publisher(ctx.session, app.optimiser_costmap, JsonCodec(Costmap), qos=BULK)
        ctx.on_close(self.optimum_pub.close)
        ctx.on_close(self.costmap_pub.close)
        self.last_optimum: Optimum | None = None
        self.last_published_s = -math.inf
        self.last_solve_s = -math.inf
        self.pending_move: tuple[Array, float | None] | None = None  # displacement, needle stamp
        self.costmap_due = False
        self.last_costmap_s = -math.inf

    def subscribe(self) -> None:
        from app.bus.session import declare_config, declare_subscriber

        ctx = self.ctx
        needle = declare_subscriber(
            ctx.session,
            ctx.keys.robot.needle_measured_cp,
            FrameChecked(POSE_STAMPED, ctx.keys.robot.frame_of("needle_measured_cp")),
            lambda r: self.inbox.needle(r.message, r.arrival_s),
            counters=ctx.counters,
        )
        commands = declare_subscriber(
            ctx.session,
            ctx.keys.app.commands_all,
            CommandCodec(ctx.keys.app),
            lambda r: self._on_command(r.message),
            counters=ctx.counters,
        )
        config = declare_config(
            ctx.session,
            ctx.keys.app,
            "optimiser",
            get_values=self.config_values,
            set_values=self._set_config,
            counters=ctx.counters,
        )
        for handle in (needle, commands, config):
            ctx.on_close(handle.close)

    # ------------------------------------------------------------------ callbacks (zenoh threads)
    def _on_command(self, message: Payload) -> None:
        if isinstance(message, Scenario | NeedleNudge | Reset):
            self.inbox.put(type(message).__name__, message)

    def config_values(self) -> dict[str, ConfigValue]:
        cfg = self.tracker.config
        return {
            "scenario": self.tracker.scenario,
            "grid": cfg.grid,
            "samples": cfg.samples if cfg.samples is not None else self.tracker.base.stitch.n_samples,
            "max_seeds": cfg.max_seeds,
            "min_interval_s": cfg.min_interval_s,
            "max_alternatives": cfg.max_alternatives,
            "joint_limit_lambda": float(1.0 / self.tracker.base.cost.inv_lambda),
            "manipulability_weight": float(self.tracker.base.cost.w_manip),
            "solves": self.tracker.solves,
        }

    def _set_config(self, values: Mapping[str, ConfigValue]) -> dict[str, ConfigValue]:
        config = self.tracker.config.with_values(values)  # raises ValueError with what is allowed
        self.inbox.put("config", config)
        current = self.config_values()
        current.update({k: v for k, v in dataclasses.asdict(config).items() if v is not None})
        return current

    # ------------------------------------------------------------------ service thread
    def publish(self, solution: Solution) -> None:
        self.optimum_pub.put(solution.optimum)
        self.last_optimum = solution.optimum
        self.last_published_s = time.monotonic()
        if solution.optimum.feasible:
            self.ctx.log.info(
                "optimum z* = [%.4f, %.4f], H = %.4f (%s, %.1f ms)",
                *solution.optimum.z_star or (math.nan, math.nan),
                solution.optimum.H,
                "global" if solution.cost_map is not None else "warm",
                1e3 * (solution.optimum.solve_time_s or 0.0),
            )
        else:
            self.ctx.log.warning("no optimum: %s", solution.optimum.reason)
        if solution.cost_map is not None:
            self._publish_costmap(solution.cost_map)
        else:
            self.costmap_due = True

    def _publish_costmap(self, cmap: CostMap) -> None:
        self.costmap_pub.put(costmap_payload(cmap, time.time()))
        self.last_costmap_s = time.monotonic()
        self.costmap_due = False

    def _solve_safely(self, solve: str, needle_stamp: float | None) -> None:
        """Solve (global, or warm for ``self.pending_move``) and publish; any failure becomes feasible=false."""
        try:
            if solve == "warm" and self.pending_move is not None:
                T_delta, _ = self.pending_move
                solution = self.tracker.solve_moved(T_delta, needle_stamp=needle_stamp)
                if solution is None:
                    reason = "z* became infeasible after the needle moved; re-optimising globally"
                    self.optimum_pub.put(_infeasible(reason, needle_stamp=needle_stamp))
                    solution = self.tracker.solve_global(needle_stamp=needle_stamp)
            else:
                solution = self.tracker.solve_global(needle_stamp=needle_stamp)
        except Exception as exc:  # the optimum must say something, whatever broke
            self.ctx.log.exception("solve failed")
            solution = Solution(_infeasible(f"optimiser error: {type(exc).__name__}: {exc}", needle_stamp=None), None)
        finally:
            self.pending_move = None
            self.last_solve_s = time.monotonic()
        self.publish(solution)

    def _handle(self, kind: str, item: object) -> bool:
        """Apply one command; True if a global solve is needed."""
        key = self.ctx.keys.app
        if isinstance(item, Scenario):
            try:
                self.tracker.load(item.name)
            except NeedleGuideError as exc:
                self.ctx.counters.reject(key.command("scenario"), f"scenario refused: {exc}")
                return False
            return True
        if isinstance(item, Reset):
            self.tracker.load(self.tracker.scenario)
            return True
        if isinstance(item, NeedleNudge):
            if time.monotonic() - self.inbox.last_needle_arrival_s < TRACKER_TIMEOUT_S:
                return False  # a tracker applies the nudge; its measurement will follow
            self.pending_move = (self.tracker.nudged(item), None)
            return False
        if isinstance(item, OptimiserConfig):
            resolve = self.tracker.cost_changed(item) or (item.grid, item.max_seeds) != (
                self.tracker.config.grid,
                self.tracker.config.max_seeds,
            )
            self.tracker.reconfigure(item)
            return resolve
        self.ctx.log.error("unexpected inbox item %s", kind)
        return False

    def _take_measurement(self) -> None:
        taken = self.inbox.take_needle()
        if taken is None:
            return
        message, _ = taken
        T_delta = self.tracker.displacement_from_measurement(message.to_transform())
        if self.tracker.moved_beyond_tolerance(T_delta) or self.pending_move is not None:
            self.pending_move = (T_delta, message.stamp.to_seconds())

    def step(self) -> None:
        """One wake-up of the service thread: commands, then the needle, then periodic publications."""
        resolve_global = False
        while True:
            try:
                kind, item = self.inbox.commands.get_nowait()
            except queue.Empty:
                break
            resolve_global = self._handle(kind, item) or resolve_global
        if resolve_global:
            self.pending_move = None
            self._solve_safely("global", None)
        self._take_measurement()
        now = time.monotonic()
        if self.pending_move is not None and now - self.last_solve_s >= self.tracker.config.min_interval_s:
            self._solve_safely("warm", self.pending_move[1])
        now = time.monotonic()
        if self.costmap_due and now - self.last_costmap_s >= COSTMAP_INTERVAL_S:
            self._publish_costmap(self.tracker.cost_map())
        if self.last_optimum is not None and now - self.last_published_s >= REPUBLISH_INTERVAL_S:
            self.optimum_pub.put(self.last_optimum)
            self.last_published_s = now

    def run(self) -> None:
        self.subscribe()
        self._solve_safely("global", None)
        while not self.ctx.stop.is_set():
            self.step()
            timeout = IDLE_WAIT_S
            if self.pending_move is not None:
                timeout = max(0.0, self.tracker.config.min_interval_s - (time.monotonic() - self.last_solve_s))
            self.inbox.wake.wait(timeout)
            self.inbox.wake.clear()


def _body(ctx: ServiceContext) -> None:
    try:
        os.nice(OPTIMISER_NICENESS)
    except OSError:
        ctx.log.info("could not lower the optimiser's priority")
    OptimiserService(ctx).run()


def main(settings: Settings) -> int:
    """Run the optimiser service until SIGINT/SIGTERM; returns the process exit code."""
    return run_service("optimiser", settings, _body)


def _parse(argv: list[str]) -> Settings:
    parser = argparse.ArgumentParser(prog="python -m app.services.optimiser", description=__doc__.splitlines()[0])
    parser.add_argument("--connect", help="Zenoh endpoint of the router (default: NEEDLEGUIDE_CONNECT or tcp/7447)")
    parser.add_argument("--scenario", help="scenario to load (default: NEEDLEGUIDE_SCENARIO or paper-exp1)")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in vars(args).items() if v is not None}
    return Settings(**overrides)


if __name__ == "__main__":
    sys.exit(main(_parse(sys.argv[1:])))
