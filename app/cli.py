"""The ``needleguide`` command.

With ``--json`` a command prints exactly one JSON object on stdout (non-finite numbers as null) and
nothing else; progress and logs go to stderr. Bad input exits with status 2 and a one-line message
on stderr saying what was wrong and what is allowed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import NeedleGuideError
from app.study.cli import add_scenario_source, add_study_command, scenario_of

__all__ = ["main"]


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def _emit(payload: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    if as_json:
        sys.stdout.write(json.dumps(_jsonable(payload)) + "\n")
    else:
        sys.stdout.write(text(payload) + "\n")


def _z_pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected N,ALPHA (two numbers separated by a comma), got '{text}'")
    try:
        n, alpha = float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected N,ALPHA as numbers, got '{text}'") from exc
    if not (math.isfinite(n) and math.isfinite(alpha)):
        raise argparse.ArgumentTypeError(f"N and ALPHA must be finite, got '{text}'")
    return n, alpha


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got '{text}'") from exc
    if value < 2:
        raise argparse.ArgumentTypeError(f"expected an integer >= 2, got {value}")
    return value


# ---------------------------------------------------------------------------- commands
def _cmd_scenarios(args: argparse.Namespace) -> None:
    from app.models import list_scenarios

    items = [
        {
            "name": s.name,
            "description": s.description,
            "needle": s.needle,
            "limit_profile": s.limit_profile,
            "samples": s.samples,
        }
        for s in list_scenarios()
    ]
    _emit(
        {"scenarios": items},
        args.json,
        lambda p: "\n".join(f"{s['name']:<22} {s['description']}" for s in p["scenarios"]),
    )


def _cmd_fk(args: argparse.Namespace) -> None:
    from app.kinematics import PsmKinematics
    from app.models import load_psm

    q = np.array(args.q, dtype=float)
    if not np.all(np.isfinite(q)):
        raise NeedleGuideError("joint values must be finite")
    T = PsmKinematics.from_description(load_psm()).fk(q)
    _emit(
        {"robot": args.robot, "q": q, "T_base_tip": T},
        args.json,
        lambda p: np.array2string(np.asarray(p["T_base_tip"]), precision=6),
    )


def _problem(args: argparse.Namespace, *, timed: bool = False) -> Any:
    """The problem of --scenario (or --study/--index); ``timed``: with the compiled kernel loaded first, so
    that the command's reported wall times exclude loading it; --task-length: x_hat's L ("paper",
    "needle_radius" or metres; None: the scenario's)."""
    from app.grasp import GraspProblem

    problem = GraspProblem.from_scenario(scenario_of(args), samples=args.samples)
    if args.task_length is not None:
        problem = problem.with_task_length(None if args.task_length == "paper" else args.task_length)
    if timed:
        problem.cost.evaluate(problem.manifold.clip(problem.z0), grad=True)
        problem.cost.evaluate(np.tile(problem.manifold.lower, (64, 1)))  # the threaded variant too
    return problem


def _task_length(text: str) -> float | str:
    """x_hat's L from the command line: "paper", "needle_radius" or a length in metres."""
    if text in ("paper", "needle_radius"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--task-length must be paper, needle_radius or metres, got {text!r}"
        ) from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"--task-length must be a positive length [m], got {text!r}")
    return value


def _cmd_cost(args: argparse.Namespace) -> None:
    problem = _problem(args)
    z = np.array(args.z, dtype=float)
    batch = problem.cost.evaluate(z, grad=args.grad)
    results = []
    for g in range(len(z)):
        branch = batch.branch(g)
        result = {
            "z": z[g],
            "H": batch.H[g],
            "feasible": bool(batch.feasible[g]),
            "grad": batch.grad[g] if batch.grad is not None and batch.feasible[g] else None,
            "reason": batch.reason(g),
            "branch": branch.as_dict() if branch else None,
        }
        if args.joints:
            # The joint path (samples x 6) on the branch used: the cheapest feasible one, else the one a
            # robot would follow (null from the first unreachable sample).
            path = problem.cost.trajectory(z[g], branch)
            result["q_path"] = path.q
            result["q_path_branch"] = path.branch.as_dict()
        results.append(result)
    _emit(
        {"scenario": args.scenario, "samples": problem.stitch.n_samples, "results": results},
        args.json,
        lambda p: "\n".join(f"z={r['z']} H={r['H']} {r['reason'] or ''}" for r in _jsonable(p)["results"]),
    )


def _cmd_optimise(args: argparse.Namespace) -> None:
    from app.optimiser import global_optimise, projected_gradient_descent
    from app.sim.experiments import optimisation_summary

    problem = _problem(args, timed=True)
    z0 = np.array(args.z0 if args.z0 is not None else problem.z0)
    if args.global_search:
        result = global_optimise(problem.cost, grid=args.grid)
        if result.best is None:
            raise NeedleGuideError(
                f"no feasible grasp on scenario '{args.scenario}' (cost map {args.grid} x {args.grid})"
            )
        payload = optimisation_summary(result.best.descent, problem.stitch.n_samples)
        payload["wall_time_s"] = result.wall_time_s
        payload["z0"] = None
        payload["H0"] = None
        payload["mode"] = "global"
        payload["local_minima"] = [{"z": m.z, "H": m.H, "branch": m.branch} for m in result.minima]
    else:
        payload = optimisation_summary(projected_gradient_descent(problem.cost, z0), problem.stitch.n_samples)
        payload["mode"] = "local"
    payload["scenario"] = args.scenario
    _emit(
        payload,
        args.json,
        lambda p: f"z* = {p['z_opt']}  H = {p['H_opt']}  ({p['iterations']} iterations, {p['stop_reason']})",
    )


def _cmd_costmap(args: argparse.Namespace) -> None:
    from app.optimiser import compute_cost_map

    problem = _problem(args, timed=True)
    cmap = compute_cost_map(problem.cost, args.grid)
    payload: dict[str, Any] = {
        "scenario": args.scenario,
        "n": cmap.n,
        "alpha": cmap.alpha,
        "H": cmap.H,
        "layout": "H[i][j] is the cost at n[i], alpha[j]; null where infeasible or n[i] is outside usable_n",
        "usable_n": [problem.manifold.n_min, problem.manifold.n_max],
        "feasible_fraction": float(np.mean(cmap.feasible)),
        "wall_time_s": cmap.wall_time_s,
    }
    if args.reasons:
        payload["reasons"] = cmap.reasons()
    if args.png:
        from app.reports.plots import plot_cost_map

        best = cmap.best_cell()
        marks: dict[str, Sequence[float]] | None = (
            {"best cell": [float(cmap.n[best[0]]), float(cmap.alpha[best[1]])]} if best else None
        )
        payload["png"] = str(plot_cost_map(cmap.n, cmap.alpha, cmap.H, Path(args.png), f"H(z): {args.scenario}", marks))
    _emit(
        payload,
        args.json,
        lambda p: f"{args.grid}x{args.grid} map, {p['feasible_fraction']:.0%} feasible, {p['wall_time_s']:.3f} s",
    )


def _cmd_experiment(args: argparse.Namespace) -> None:
    from app.sim.experiments import run_experiment

    plots = Path(args.plots) if args.plots else None
    payload = run_experiment(args.number, plots)
    _emit(
        payload,
        args.json,
        lambda p: json.dumps(_jsonable({k: v for k, v in p.items() if k != "optimisation"}), indent=2),
    )


def _cmd_step_response(args: argparse.Namespace) -> None:
    from app.control import run_step_response

    payload = run_step_response(
        axis=args.axis, offset=args.offset, model_error=args.model_error, duration_s=args.duration
    )
    _emit(
        payload,
        args.json,
        lambda p: (
            f"axis {p['axis']}: overshoot {p['overshoot']:.4f} (analytic {p['analytic']['overshoot']:.4f}), "
            f"settling {p['settling_time_s']} s, max deviation {p['max_deviation_from_analytic']:.4f} of the step"
        ),
    )


SERVICE_MODULES = ("sim", "optimiser", "guidance", "grasp", "recorder", "api", "dashboard")
FRONT_DOOR_START_S = 60.0  # `up` waits this long for the front door before printing where to go


def _settings(args: argparse.Namespace) -> Any:
    from pydantic import ValidationError

    from app.services.settings import Settings

    pairs = (
        ("connect", getattr(args, "connect", None)),
        ("scenario", args.scenario),
        ("profile", getattr(args, "profile", None)),
    )
    overrides = {k: v for k, v in pairs if v}
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise NeedleGuideError(f"setting {'.'.join(map(str, err['loc']))}: {err['msg']}") from exc


INSECURE_DEV_WARNING = (
    "WARNING: --insecure-dev: the dashboard on 127.0.0.1 admits any local web page or process without the front "
    "door's secret, and ?role=supervisor makes it a supervisor (gains, force cap, scenario). For development "
    "without the front door only; never with a real master. `needleguide up` never runs it this way."
)


def _cmd_service(args: argparse.Namespace) -> None:
    import importlib

    settings = _settings(args)
    if args.insecure_dev and args.name != "dashboard":
        raise NeedleGuideError("--insecure-dev applies to the dashboard only")
    module = importlib.import_module(f"app.services.{args.name}")
    if args.insecure_dev:
        print(f"[needleguide] {INSECURE_DEV_WARNING}", file=sys.stderr, flush=True)
        raise SystemExit(module.main(settings, insecure_dev=True))
    raise SystemExit(module.main(settings))


def _cmd_up(args: argparse.Namespace) -> None:
    from app.services.launcher import Launcher, plan_front_door, prepare_kernels, services_for

    settings = _settings(args)
    services = services_for(settings, headless=args.headless)
    plan = None
    if not args.headless:
        from pydantic import ValidationError

        from app.api.settings import ApiSettings

        try:
            plan = plan_front_door(ApiSettings())
        except ValidationError as exc:
            err = exc.errors()[0]
            name = "_".join(map(str, err["loc"])).upper()
            raise NeedleGuideError(f"setting NEEDLEGUIDE_API_{name}: {err['msg']}") from exc
    extra_env = plan.env if plan is not None else {}
    try:
        prepare_kernels()
    except KeyboardInterrupt:  # Ctrl-C while compiling: nothing was started yet
        raise SystemExit(130) from None
    launcher = Launcher(settings, services=services, listen=args.listen, router=args.router, extra_env=extra_env)
    launcher.handle_signals()
    launcher.start()
    print(f"[needleguide] bus: {launcher.connect}  scenario: {settings.scenario}  (Ctrl-C stops all)", flush=True)
    if plan is not None:
        ready = launcher.wait_for_port(plan.port, FRONT_DOOR_START_S)
        print(f"[needleguide] front door: {plan.url}" + ("" if ready else " (not answering yet)"), flush=True)
        for role, link in plan.links.items():
            print(f"[needleguide]   sign in as {role}: {link}", flush=True)
        if plan.links:
            print("[needleguide] open a sign-in link in a browser; the 3D view is under /view/", flush=True)
        else:
            print("[needleguide] sign in with a token configured in NEEDLEGUIDE_API_TOKENS", flush=True)
    launcher.run()


def _cmd_record(args: argparse.Namespace) -> None:
    from app.services.recorder import record

    raise SystemExit(record(_settings(args), out=args.out, duration_s=args.duration))


def _cmd_replay(args: argparse.Namespace) -> None:
    from app.services.replay import replay

    settings = _settings(args)
    print(f"[needleguide] replaying {args.file} on {settings.connect} (Ctrl-C stops)", file=sys.stderr, flush=True)
    try:
        stats = replay(args.file, connect=settings.connect, speed=args.speed, loop=args.loop)
    except KeyboardInterrupt:
        return
    _emit(
        {"file": args.file, "messages": stats.messages, "loops": stats.loops, "duration_s": stats.duration_s},
        args.json,
        lambda p: f"replayed {p['messages']} messages in {p['duration_s']:.1f} s",
    )


def _cmd_bench(args: argparse.Namespace) -> None:
    if args.what == "first-start":
        from app.services.first_start import measure_first_start

        payload = measure_first_start(cold=args.cold)
        _emit(
            payload,
            args.json,
            lambda p: "\n".join(
                [*p["launcher_output"], f"first optimum on the state API {p['seconds_to_first_optimum']} s after up"]
            ),
        )
        return
    if args.what == "bus":
        from app.services.bench import run_bus_benchmark

        payload = run_bus_benchmark(
            duration_s=3.0 if args.quick else args.duration,
            stale_periods=args.stale_periods,
            ui=not args.no_ui,
            viewers=args.viewers,
        )
        _emit(payload, args.json, lambda p: json.dumps(_jsonable(p), indent=2))
        return
    from app.benchmarks import run_benchmarks

    payload = run_benchmarks(quick=args.quick)
    _emit(payload, args.json, lambda p: json.dumps(_jsonable(p), indent=2))


def _verdict(item: dict[str, Any]) -> str:
    return "passed" if item["passed"] else "FAILED " + ", ".join(item["failed_checks"])


def _cmd_campaign(args: argparse.Namespace) -> None:
    from app.campaign.extra import require_campaign_extra
    from app.campaign.runner import ITEMS, run_campaign

    require_campaign_extra()  # a plain install: exit 2 naming the extra, before any item starts
    if not (math.isfinite(args.minutes) and args.minutes > 0):
        raise NeedleGuideError(f"--minutes must be a positive number, got {args.minutes}")
    unknown = sorted(set(args.only or ()) - set(ITEMS))
    if unknown:
        raise NeedleGuideError(f"unknown campaign items {unknown}; one of {', '.join(ITEMS)}")
    payload = run_campaign(
        minutes=args.minutes, short=args.short, only=args.only, log_dir=Path(args.logs) if args.logs else None
    )
    _emit(
        payload,
        args.json,
        lambda p: "\n".join(f"{i['name']:<40} {_verdict(i)}" for i in p["items"]),
    )
    if not payload["passed"]:
        raise SystemExit(1)


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="needleguide", description="Haptic-guided needle grasping for the dVRK")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, handler: Callable[[argparse.Namespace], None], help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        p.set_defaults(handler=handler)
        return p

    add("scenarios", _cmd_scenarios, "list the scenario presets")

    p = add("fk", _cmd_fk, "tool-tip forward kinematics in the PSM base (RCM) frame")
    p.add_argument("robot", choices=["psm"])
    p.add_argument(
        "--q",
        nargs=6,
        type=float,
        required=True,
        metavar=("Q1", "Q2", "Q3", "Q4", "Q5", "Q6"),
        help="rad, rad, m, rad, rad, rad",
    )

    def scenario_args(p: argparse.ArgumentParser) -> None:
        add_scenario_source(p)  # --scenario NAME or --study FILE --index I
        p.add_argument("--samples", type=_positive_int, default=None, help="stitch samples N (default: the scenario's)")
        length_help = "x_hat's characteristic length: paper (the plain vector), needle_radius, or metres"
        p.add_argument("--task-length", type=_task_length, default=None, metavar="L", help=length_help)

    p = add("cost", _cmd_cost, "cost H(z) (and gradient) of grasps")
    scenario_args(p)
    p.add_argument("--z", type=_z_pair, action="append", required=True, metavar="N,ALPHA")
    p.add_argument("--grad", action="store_true")
    p.add_argument("--joints", action="store_true", help="each result's joint path q_path (samples x 6)")

    p = add("optimise", _cmd_optimise, "find the optimal grasp z*")
    scenario_args(p)
    p.add_argument("--z0", type=_z_pair, default=None, metavar="N,ALPHA")
    p.add_argument("--global", dest="global_search", action="store_true", help="global search over the whole manifold")
    p.add_argument("--grid", type=_positive_int, default=24, help="cost-map grid of the global search")

    p = add("costmap", _cmd_costmap, "cost over an n x alpha grid")
    scenario_args(p)
    p.add_argument("--grid", type=_positive_int, default=32)
    p.add_argument("--png", default=None, metavar="FILE")
    p.add_argument("--reasons", action="store_true", help="include the reason of every infeasible cell")

    p = add("experiment", _cmd_experiment, "run one of the paper's experiments")
    p.add_argument("number", type=int, choices=[1, 2, 3])
    p.add_argument("--plots", default=None, metavar="DIR", help="write PNG plots into DIR")

    p = add("step-response", _cmd_step_response, "closed-loop guidance step response against eq. (22)")
    p.add_argument("--axis", choices=["x", "y", "z", "rx", "ry", "rz"], default="x")
    p.add_argument("--offset", type=float, default=None, help="step [m or rad]; default 0.01 m / 0.1 rad")
    p.add_argument("--model-error", type=float, default=0.0, help="fractional error of the plant against the model")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")

    p = add("service", _cmd_service, "run one service process (the launcher starts these)")
    p.add_argument("name", choices=SERVICE_MODULES)
    p.add_argument("--connect", default=None, metavar="ENDPOINT", help="zenoh router, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--scenario", default=None)
    p.add_argument(
        "--insecure-dev",
        action="store_true",
        help="dashboard only: run without the front door's secret (loopback, ?role= honoured); development only",
    )

    p = add("up", _cmd_up, "run the whole system: router, simulated dVRK, optimiser, guidance, dashboard, front door")
    p.add_argument("--headless", action="store_true", help="no dashboard and no front door (the bus services only)")
    p.add_argument(
        "--profile", choices=["sim", "dvrk"], default=None, help="dvrk: a real dVRK behind zenoh-bridge-ros2dds"
    )
    p.add_argument("--scenario", default=None)
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT", help="embedded router endpoint")
    p.add_argument("--router", default=None, metavar="ENDPOINT", help="use this external router instead")

    p = add("record", _cmd_record, "record every documented key of the bus to an MCAP file")
    p.add_argument("--connect", default=None, metavar="ENDPOINT", help="zenoh router, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--out", default=None, metavar="FILE", help="default recordings/needleguide-<time>.mcap")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.set_defaults(scenario=None)

    p = add("replay", _cmd_replay, "republish an MCAP recording on the bus with its original timing")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--connect", default=None, metavar="ENDPOINT", help="zenoh router, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="time scale: 2 plays twice as fast")
    p.add_argument("--loop", action="store_true", help="start again after the last message")
    p.set_defaults(scenario=None)

    p = add("bench", _cmd_bench, "performance figures, all measured in this run")
    p.add_argument("what", nargs="?", choices=["optimiser", "bus", "first-start"], default="optimiser")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for tests)")
    p.add_argument("--duration", type=float, default=10.0, help="bus: seconds recorded")
    p.add_argument("--stale-periods", type=int, default=3, help="bus: the guidance watchdog's limit [periods]")
    p.add_argument("--no-ui", action="store_true", help="bus: without the dashboard and the API")
    p.add_argument("--viewers", type=int, default=1, help="bus: websocket viewers connected to the dashboard")
    p.add_argument(
        "--cold", action="store_true", help="first-start: delete numba's kernel cache first (a fresh checkout)"
    )
    p = add("campaign", _cmd_campaign, "faults, bad input, load and soak against the running system, with figures")
    p.add_argument("--minutes", type=float, default=30.0, help="wall-clock budget; the soak gets what is left")
    p.add_argument("--short", action="store_true", help="the CI version of every item (minutes, not hours)")
    p.add_argument("--only", action="append", default=None, metavar="ITEM", help="run only this item (repeatable)")
    p.add_argument("--logs", default=None, metavar="DIR", help="keep every service's log here")
    add_study_command(add)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except NeedleGuideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
