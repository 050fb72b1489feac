"""The dashboard service: a viser server on 127.0.0.1 showing the live system, with per-role controls.

Zenoh callbacks only store the newest message of each key (:class:`~app.bus.session.Latest`); a tick
thread paced at ``rate_hz`` (60 Hz by default, >= 30 Hz required) reads them and updates the shared
scene (:class:`~app.dashboard.painter.ScenePainter`), so a burst of 1 kHz state never reaches viser
and the scene never waits on the bus. GUI callbacks run on viser's threads and publish commands
through :class:`~app.dashboard.commands.CommandHandlers` after the role and value checks; the gizmos a
trainee drags and the jog keys are :class:`~app.dashboard.driving.DriveControls` (per client, per role),
the live plots :class:`~app.dashboard.plots.LivePlots` (redrawn from the tick, rate-limited). A "Run stitch"
preview outcome (``StitchOutcome.kind`` "preview", from any client or the API) is played in the scene by
:class:`~app.dashboard.stitch_preview.StitchPlayback`, one frame per tick: the instrument and the needle
follow the trace, live PSM and needle updates wait, and the live pose returns when it is over.

Port: ``Settings.dashboard_port`` (``NEEDLEGUIDE_DASHBOARD_PORT``, default 8080), or ``port=`` to :func:`main`.
viser moves to the next port when one is taken; the dashboard refuses that (the front door proxies a fixed port).
Its listener answers 403 to every request without the run's secret (:mod:`app.dashboard.gate`), unless
``insecure_dev`` (``needleguide service dashboard --insecure-dev``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.bus.cdr import JOINT_STATE, POSE_STAMPED
from app.bus.codec import FrameChecked
from app.bus.messages import JointStateMsg, PoseMsg
from app.bus.schemas import (
    Costmap,
    GraspTaken,
    GuidanceState,
    JsonCodec,
    Optimum,
    Payload,
    Reset,
    Scenario,
    StitchOutcome,
    StitchRefused,
)
from app.bus.session import (
    EVENT,
    Latest,
    TypedPublisher,
    TypedSubscriber,
    declare_latest,
    declare_publisher,
    declare_subscriber,
    set_config,
)
from app.dashboard.commands import CommandHandlers, Outcome
from app.dashboard.driving import DriveControls
from app.dashboard.errors import DashboardError
from app.dashboard.force import force_arrow, guidance_switched_on, guidance_text
from app.dashboard.gate import gate_for, open_viser
from app.dashboard.heatmap import OUT_OF_RANGE_RGB, heat_map
from app.dashboard.instrument import InstrumentGeometry, instrument_geometry
from app.dashboard.lockdown import refuse_share_links
from app.dashboard.painter import ScenePainter
from app.dashboard.panel import ClientPanel
from app.dashboard.plots import LivePlots
from app.dashboard.roles import Role, role_of, user_of
from app.dashboard.site import initial_camera
from app.dashboard.stitch_preview import StitchPlayback
from app.grasp.manifold import GraspManifold
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import transform_inverse
from app.models.registry import list_scenarios
from app.services.runtime import ServiceContext, pace, run_service
from app.services.settings import Settings
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

__all__ = ["DEFAULT_RATE_HZ", "Dashboard", "TickStats", "main"]

DEFAULT_RATE_HZ = 60.0  # scene updates per second (at least 30 with five viewers is the target)
MIN_RATE_HZ, MAX_RATE_HZ = 10.0, 240.0  # below 30 only for slow browsers (software rendering on loaded CPUs)
CONFIG_TIMEOUT_S = 3.0  # a service's answer to a settings change from the panel [s]
GUIDANCE_SILENT_S = 0.5  # no guidance state for this long: the panel says so and no force is drawn
HEATMAP_PERIOD_S = 0.2  # the 2-D map is re-encoded as an image at most 5 times a second
# Shown until the optimiser's first optimum arrives (it loads its compiled kernels and solves the scenario first).
WAITING_FOR_OPTIMUM = (
    "**Waiting for the optimiser:** the best grasp appears on the needle once it has solved the scenario "
    "(seconds after the start)"
)
WAITING_FOR_COSTMAP = "waiting for the optimiser's cost map"
# The cost map's legend in plain words; the paper's symbol after them (Selvaggio et al. 2019, eq. 8).
SCORE_LEGEND = "Joint-limit and dexterity score (H, eq. 8), good (low) to poor (high)"
_COMMANDS = ("accept_grasp", "gains", "guidance_enable", "needle_nudge", "reset", "run_stitch", "scenario")


@dataclass
class TickStats:
    ticks: int = 0
    started_s: float = field(default_factory=time.monotonic)
    last_tick_s: float = 0.0  # duration of the last tick [s]
    max_tick_s: float = 0.0

    def rate_hz(self) -> float:
        elapsed = time.monotonic() - self.started_s
        return self.ticks / elapsed if elapsed > 0 else 0.0


class Dashboard:
    """The viser server, its scene, its per-client panels and the bus subscriptions of one process."""

    def __init__(
        self, ctx: ServiceContext, *, port: int, rate_hz: float = DEFAULT_RATE_HZ, insecure_dev: bool = False
    ) -> None:
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise DashboardError(f"rate_hz must be in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate_hz}")
        self.ctx = ctx
        self.period_s = 1.0 / rate_hz
        self.stats = TickStats()
        self.scenarios = tuple(s.name for s in list_scenarios())
        self.problem = GraspProblem.from_name(ctx.settings.scenario)
        self._pending_scenario: str | None = None
        robot, app = ctx.keys.robot, ctx.keys.app
        c = ctx.counters
        self.psm_js: Latest[JointStateMsg] = declare_latest(ctx.session, robot.psm_measured_js, JOINT_STATE, counters=c)
        self.jaw_js: Latest[JointStateMsg] = declare_latest(
            ctx.session, robot.psm_jaw_measured_js, JOINT_STATE, counters=c
        )
        self.needle_cp: Latest[PoseMsg] = declare_latest(
            ctx.session,
            robot.needle_measured_cp,
            FrameChecked(POSE_STAMPED, robot.frame_of("needle_measured_cp")),
            counters=c,
        )
        self.optimum: Latest[Optimum] = declare_latest(
            ctx.session, app.optimiser_optimum, JsonCodec(Optimum), counters=c
        )
        self.costmap: Latest[Costmap] = declare_latest(
            ctx.session, app.optimiser_costmap, JsonCodec(Costmap), counters=c
        )
        self.guidance: Latest[GuidanceState] = declare_latest(
            ctx.session, app.guidance_view, JsonCodec(GuidanceState), counters=c
        )
        self.taken: Latest[GraspTaken] = declare_latest(ctx.session, app.grasp_taken, JsonCodec(GraspTaken), counters=c)
        self.outcome: Latest[StitchOutcome] = declare_latest(
            ctx.session, app.stitch_outcome, JsonCodec(StitchOutcome), counters=c
        )
        self.refused: Latest[StitchRefused] = declare_latest(
            ctx.session, app.stitch_refused, JsonCodec(StitchRefused), counters=c
        )
        self._latests: list[Latest[Any]] = [
            self.refused,
            self.psm_js,
            self.jaw_js,
            self.needle_cp,
            self.optimum,
            self.costmap,
            self.guidance,
            self.taken,
            self.outcome,
        ]
        self._publishers: dict[str, TypedPublisher[Payload]] = {
            name: declare_publisher(ctx.session, app.command(name), JsonCodec(Payload), qos=EVENT)  # type: ignore[arg-type]
            for name in _COMMANDS
        }
        self._publishers["hand"] = declare_publisher(ctx.session, app.sim_hand, JsonCodec(Payload), qos=EVENT)
        self.handlers = CommandHandlers(
            publish=self._publish,
            limits=EPISODE_SAFETY,
            dt_s=1.0 / ctx.settings.guidance_rate_hz,
            scenarios=self.scenarios,
            gains=EPISODE_GAINS,
            configure_service=lambda service, values: (
                set_config(
                    ctx.session,
                    ctx.keys.app,
                    service,  # type: ignore[arg-type]
                    values,
                    timeout_s=CONFIG_TIMEOUT_S,
                ).values
            ),
            settings={
                "force_cap_N": EPISODE_SAFETY.force_cap_N,
                "torque_cap_Nm": EPISODE_SAFETY.torque_cap_Nm,
                "motion_scale": ctx.settings.teleoperation_scale,
                "samples": float(self.problem.stitch.n_samples),
                "joint_limit_lambda": float(1.0 / self.problem.cost.inv_lambda),
                "manipulability_weight": float(self.problem.cost.w_manip),
            },
        )
        self.gate = gate_for(ctx.settings, ctx.counters, insecure_dev=insecure_dev)
        self.server = open_viser(self.gate, host="127.0.0.1", port=port, label="NeedleGuide", verbose=False)
        if self.server.get_port() != port:
            bound = self.server.get_port()
            self.server.stop()
            raise DashboardError(
                f"port {port} is taken (viser would have moved to {bound}); set NEEDLEGUIDE_DASHBOARD_PORT"
            )
        self.port = port
        refuse_share_links(self.server, ctx.counters, ctx.log)
        self.roles: dict[int, Role] = {}
        self.panels: dict[int, ClientPanel] = {}
        self._panels_lock = threading.Lock()
        self.painter = ScenePainter(self.server.scene)
        self.painter.draw_scenario(self.problem)
        self._frame_camera()
        self.heatmap_image = self.server.gui.add_image(
            np.zeros((8, 8, 3), np.uint8),
            label="Cost map: n across, alpha up (ring z*, squares alternatives, magenta the descent, cross you)",
        )
        self.legend = self.server.gui.add_markdown(WAITING_FOR_COSTMAP)
        self.grasp_status = self.server.gui.add_markdown(WAITING_FOR_OPTIMUM)
        self.guidance_status = self.server.gui.add_markdown(guidance_text(None))  # on, off, or why not
        self.stitch_status = self.server.gui.add_markdown("")  # the "Run stitch" preview: playing, then its flag
        self.playback: StitchPlayback | None = None
        self.plots = LivePlots(self.server.gui)
        self.drive = DriveControls(
            self.handlers,
            role_for=self._role_for,
            notify=self._notify,
            subscribe_mtm=lambda: declare_latest(
                ctx.session,
                robot.mtm_measured_cp,
                FrameChecked(POSE_STAMPED, robot.frame_of("mtm_measured_cp")),
                counters=c,
            ),
            scale=ctx.settings.teleoperation_scale,
            registration=ctx.settings.teleoperation_registration(),
            T_world_psmbase=self.problem.stitch.T_world_base,
            T_world_needle_start=self.problem.stitch.T_world_needle(0.0),
        )
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self._seen: dict[int, float] = {}
        self.instrument: InstrumentGeometry | None = None
        self.current_z: np.ndarray | None = None
        self._heatmap_due = 0.0
        self._heatmap_inputs: tuple[Any, ...] = ()
        # A reset or a scenario from anyone (this dashboard, the API, a script) rebuilds the simulated dVRK:
        # its hand lets go, so the gizmo's coupling must be latched again, and the scene follows the scenario.
        self._commands_heard: list[TypedSubscriber[Any]] = [
            declare_subscriber(
                ctx.session, app.command("reset"), JsonCodec(Reset), lambda _r: self.drive.release(), counters=c
            ),
            declare_subscriber(
                ctx.session, app.command("scenario"), JsonCodec(Scenario), self._heard_scenario, counters=c
            ),
        ]

    # ------------------------------------------------------------------ bus out
    def _publish(self, name: str, payload: Payload) -> None:
        self._publishers[name].put(payload)
        if name == "scenario":
            self._pending_scenario = getattr(payload, "name", None)
        if name in ("reset", "scenario"):
            self.drive.release()  # the sim rebuilds its dVRK: its hand lets go

    def _heard_scenario(self, received: Any) -> None:
        if received.message.name in self.scenarios:  # the sim refuses an unknown one and keeps its own
            self._pending_scenario = received.message.name
            self.drive.release()

    # ------------------------------------------------------------------ clients
    def _role_for(self, client_id: int | None) -> Role:
        return self.roles.get(client_id, Role.OBSERVER) if client_id is not None else Role.OBSERVER

    def _on_connect(self, client: Any) -> None:
        try:
            self._add_panel(client)
        except Exception:  # viser would only print it; a client without a panel must show up in the log
            self.ctx.log.exception("building the panel of client %s failed", getattr(client, "client_id", "?"))

    def _add_panel(self, client: Any) -> None:
        role = role_of(client, self.gate)
        self.roles[client.client_id] = role
        panel = ClientPanel(
            client,
            role,
            self.handlers,
            scenarios=self.scenarios,
            scenario=self.problem.scenario.name,
            role_for_client=self._role_for,
            let_go=self.drive.let_go,
            user=user_of(client, self.gate),
        )
        self.drive.add_client(client, role)
        with self._panels_lock:
            self.panels[client.client_id] = panel
        self.ctx.log.info("client %d connected as %s", client.client_id, role.value)

    def _on_disconnect(self, client: Any) -> None:
        self.drive.remove_client(client.client_id)
        with self._panels_lock:
            self.panels.pop(client.client_id, None)
        self.roles.pop(client.client_id, None)

    def _frame_camera(self) -> None:
        """Where a new viewer's camera starts (and "Reset View" returns): the needle and the tool."""
        stitch = self.problem.stitch
        pose = initial_camera(
            stitch.T_world_needle(0.0),
            stitch.T_world_base[:3, 3],
            self.problem.scenario.stitch.tissue_normal,
            self.problem.manifold.radius_m,
        )
        camera = self.server.initial_camera
        camera.position, camera.look_at, camera.up = pose.position, pose.look_at, pose.up
        camera.near = 0.001

    def _notify(self, client_id: int, outcome: Outcome) -> None:
        """Show a gizmo's or a jog's outcome to that client only."""
        with self._panels_lock:
            panel = self.panels.get(client_id)
        if panel is not None:
            panel.show(outcome)

    # ------------------------------------------------------------------ tick
    def _fresh(self, latest: Latest[Any]) -> Any:
        """The newest message if it arrived since the last tick, else None."""
        received = latest.get()
        if received is None or self._seen.get(id(latest)) == received.arrival_s:
            return None
        self._seen[id(latest)] = received.arrival_s
        return received.message

    def _reload_scenario(self, name: str) -> None:
        self.problem = GraspProblem.from_name(name)
        self.playback = None  # a preview of the old scenario's stitch
        self._seen.clear()
        self.painter.draw_scenario(self.problem)
        self._frame_camera()
        self.drive.set_scenario(self.problem.stitch.T_world_base, self.problem.stitch.T_world_needle(0.0))

    def tick(self) -> None:
        start = time.perf_counter()
        if self._pending_scenario is not None and self._pending_scenario != self.problem.scenario.name:
            name, self._pending_scenario = self._pending_scenario, None
            self._reload_scenario(name)
        with self.server.atomic():
            self._update_scene()
        self.drive.tick(
            T_world_tip=None if self.instrument is None else self.instrument.T_world_tip,
            T_world_needle=self._T_world_needle(),
        )
        self.plots.tick(time.monotonic())
        self._update_heatmap()
        elapsed = time.perf_counter() - start
        self.stats.ticks += 1
        self.stats.last_tick_s = elapsed
        self.stats.max_tick_s = max(self.stats.max_tick_s, elapsed)

    def _T_world_needle(self) -> np.ndarray:
        received = self.needle_cp.get()
        if received is None:
            return np.asarray(self.problem.stitch.T_world_needle(0.0))
        return received.message.to_transform()

    def _update_scene(self) -> None:
        problem = self.problem
        needle = self._fresh(self.needle_cp)
        if needle is not None and self.playback is None:  # a preview being played owns the needle and the PSM
            self.painter.update_needle(needle.to_transform())
        js, jaw = self._fresh(self.psm_js), self._fresh(self.jaw_js)
        if js is not None or jaw is not None:
            latest_js, latest_jaw = self.psm_js.get(), self.jaw_js.get()
            if latest_js is not None and latest_js.message.position.size == 6:
                jaw_rad = (
                    float(latest_jaw.message.position[0]) if latest_jaw and latest_jaw.message.position.size else 0.0
                )
                self.instrument = instrument_geometry(
                    problem.kin, latest_js.message.position, jaw_rad=jaw_rad, T_world_base=problem.stitch.T_world_base
                )
                if self.playback is None:
                    self.painter.update_instrument(self.instrument)
                T_needle_tip = transform_inverse(self._T_world_needle()) @ self.instrument.T_world_tip
                self.current_z = problem.manifold.project(T_needle_tip).z
        optimum = self._fresh(self.optimum)
        if optimum is not None:
            self.painter.update_optimum(optimum, problem)
            self.plots.show_optimum(optimum.history)
            if self.grasp_status.content == WAITING_FOR_OPTIMUM:
                self.grasp_status.content = ""
        costmap = self._fresh(self.costmap)
        if costmap is not None:
            self.painter.update_costmap(costmap, problem)
        state = self._fresh(self.guidance)
        if state is not None:
            self._update_guidance(state)
        else:
            self._check_guidance_silent(time.monotonic())
        taken = self._fresh(self.taken)
        if taken is not None:
            verdict = "accepted" if taken.accepted else "refused"
            self.grasp_status.content = f"**Grasp {verdict}** at z = [{taken.z[0]:.3f}, {taken.z[1]:.3f}]" + (
                f": {taken.message}" if taken.message else ""
            )
        outcome = self._fresh(self.outcome)
        if outcome is not None and outcome.kind == "preview":
            self._start_preview(outcome)
        elif outcome is not None:
            self.grasp_status.content += f"  \nStitch: {'success' if outcome.success else outcome.reason}" + (
                f"; min limit margin {outcome.min_limit_margin:.1%} (q{outcome.min_limit_margin_joint}), "
                f"peak joint speed {outcome.peak_joint_speed_rad_s:.2f} rad/s (q{outcome.peak_joint_speed_joint}), "
                f"peak tracking error {outcome.max_tracking_error_m * 1e3:.2f} mm"
                if outcome.min_limit_margin is not None and outcome.peak_joint_speed_rad_s is not None
                else ""
            )
        if outcome is not None:
            self.plots.show_stitch(outcome.trace)
        refused = self._fresh(self.refused)
        if refused is not None and refused.request_id == self.handlers.last_stitch_request:
            self.stitch_status.content = f"**Run stitch refused:** {refused.reason}"
        self._play_preview(time.monotonic())

    # ------------------------------------------------------------------ "Run stitch"
    def _start_preview(self, outcome: StitchOutcome) -> None:
        try:
            self.playback = StitchPlayback(
                outcome, started_s=time.monotonic(), stitch_duration_s=self.problem.stitch.duration_s
            )
        except DashboardError as exc:
            self.stitch_status.content = f"**Run stitch:** cannot play it: {exc}"
            return
        self.stitch_status.content = _preview_text(self.playback, "playing")

    def _play_preview(self, now_s: float) -> None:
        """One frame of the preview being played; at its end, the live PSM and needle again."""
        if self.playback is None:
            return
        frame = self.playback.frame(now_s)
        if frame is None:
            self.stitch_status.content = _preview_text(self.playback, "played")
            self.playback = None
            if self.instrument is not None:
                self.painter.update_instrument(self.instrument)
            self.painter.update_needle(self._T_world_needle())
            return
        stitch = self.problem.stitch
        self.painter.update_instrument(
            instrument_geometry(self.problem.kin, frame.q, jaw_rad=0.0, T_world_base=stitch.T_world_base)
        )
        self.painter.update_needle(np.asarray(stitch.T_world_needle(frame.s)))

    def _update_guidance(self, state: GuidanceState) -> None:
        self.plots.push_force(time.monotonic(), state.wrench, state.force_cap_N)
        with self._panels_lock:
            panels = list(self.panels.values())
        for panel in panels:
            panel.sync_guidance(guidance_switched_on(state))
        text = guidance_text(state)
        if text != self.guidance_status.content:
            self.guidance_status.content = text
        if self.instrument is None or not state.enabled:
            self.painter.update_force(None)
            return
        self.painter.update_force(
            force_arrow(
                state.wrench,
                tool_world=self.instrument.T_world_tip[:3, 3],
                R_world_psmbase=self.problem.stitch.T_world_base[:3, :3],
                force_cap_N=state.force_cap_N,
            )
        )

    def _check_guidance_silent(self, now_s: float) -> None:
        """No guidance state for :data:`GUIDANCE_SILENT_S`: say so (the service is down or cut off) and draw
        no force, rather than leave its last words on the screen."""
        received = self.guidance.get()
        age = None if received is None else now_s - received.arrival_s
        if age is not None and age < GUIDANCE_SILENT_S:
            return
        text = guidance_text(None) + ("" if age is None else f" for {age:.0f} s")
        if text != self.guidance_status.content:
            self.guidance_status.content = text
            self.painter.update_force(None)

    def _update_heatmap(self) -> None:
        now = time.monotonic()
        received = self.costmap.get()
        if received is None or now < self._heatmap_due:
            return
        optimum = self.optimum.get()
        current = None if self.current_z is None else tuple(np.round(self.current_z, 3))
        inputs = (received.arrival_s, None if optimum is None else optimum.arrival_s, current)
        if inputs == self._heatmap_inputs:
            return
        self._heatmap_inputs, self._heatmap_due = inputs, now + HEATMAP_PERIOD_S
        m, o = received.message, None if optimum is None else optimum.message
        image = heat_map(
            m.n,
            m.alpha,
            m.H,
            z_star=o.z_star if o is not None else None,
            alternatives=[a.z for a in o.alternatives] if o is not None else (),
            current=self.current_z,
            path=[it.z for it in o.history] if o is not None else (),
            usable_n=(self.problem.manifold.n_min, self.problem.manifold.n_max),
        )
        self.heatmap_image.image = image.image
        legend = " ".join(f"<span style='color:rgb{rgb}'>&#9632;</span> {h:.3g}" for h, rgb in image.scale.legend(5))
        self.legend.content = (
            f"{SCORE_LEGEND}: {legend} &nbsp; <span style='color:rgb(215,38,38)'>&#9632;</span> the stitch fails there"
            + _range_legend(self.problem.manifold)
        )

    def run(self) -> None:
        deadline = time.monotonic() + self.period_s
        self.stats = TickStats()
        while not self.ctx.stop.is_set():
            try:
                self.tick()
            except Exception:  # a bad message must not stop the scene
                self.ctx.log.exception("scene tick failed")
            deadline = pace(self.period_s, deadline)  # sleeps to deadline, returns the next one

    def close(self) -> None:
        for subscriber in self._commands_heard:
            subscriber.close()
        self.drive.release()
        for latest in self._latests:
            latest.close()
        for publisher in self._publishers.values():
            publisher.close()
        self.server.stop()


def _preview_text(playback: StitchPlayback, state: str) -> str:
    z = playback.outcome.z
    return f"**Run stitch** from z = [{z[0]:.3f}, {z[1]:.3f}] ({state}): {playback.flag}"


def _body(
    ctx: ServiceContext,
    *,
    port: int,
    rate_hz: float,
    on_ready: Callable[[Dashboard], None] | None,
    insecure_dev: bool,
) -> None:
    dashboard = Dashboard(ctx, port=port, rate_hz=rate_hz, insecure_dev=insecure_dev)
    ctx.on_close(dashboard.close)
    ctx.log.info("dashboard on http://127.0.0.1:%d/", port)
    if on_ready is not None:
        on_ready(dashboard)
    dashboard.run()


def main(
    settings: Settings | None = None,
    *,
    port: int | None = None,
    rate_hz: float | None = None,
    on_ready: Callable[[Dashboard], None] | None = None,
    insecure_dev: bool = False,
) -> int:
    """Run the dashboard service until SIGINT/SIGTERM (or ``ctx.stop``); ``on_ready`` gets the Dashboard.
    ``port`` and ``rate_hz`` default to the settings' ``dashboard_port`` and ``dashboard_rate_hz``;
    ``insecure_dev`` admits requests without the front door's secret (:mod:`app.dashboard.gate`)."""
    settings = settings or Settings()
    chosen = settings.dashboard_port if port is None else port
    tick_hz = settings.dashboard_rate_hz if rate_hz is None else rate_hz
    return run_service(
        "dashboard",
        settings,
        lambda ctx: _body(ctx, port=chosen, rate_hz=tick_hz, on_ready=on_ready, insecure_dev=insecure_dev),
    )


if __name__ == "__main__":
    raise SystemExit(main())


def _range_legend(manifold: GraspManifold) -> str:
    """The heat map's legend entry for cells outside the usable grasp range (none on the whole needle)."""
    if manifold.n_min <= 0.0 and manifold.n_max >= 1.0:
        return ""
    grey = "rgb" + str(OUT_OF_RANGE_RGB)
    return (
        f" &nbsp; <span style='color:{grey}'>&#9632;</span> out of range: outside the usable grasp range "
        f"n in [{manifold.n_min:g}, {manifold.n_max:g}] (too close to the swage or the point)"
    )
