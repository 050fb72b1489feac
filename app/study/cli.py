"""``needleguide study grasp``, ``needleguide study guidance`` (:mod:`app.study.trainee`) and the
``--study FILE --index I`` source of ``cost``/``optimise``/``costmap``.

``study grasp`` draws K stitches (:mod:`app.study.generator`), writes them to one study file, scores every
strategy on each (:mod:`app.study.outcomes`) and prints the summary (:mod:`app.study.summary`); the
progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.errors import NeedleGuideError
from app.models.descriptions import ScenarioDescription

__all__ = ["add_scenario_source", "add_study_command", "scenario_of"]

Add = Callable[[str, Callable[[argparse.Namespace], None], str], argparse.ArgumentParser]


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def add_scenario_source(p: argparse.ArgumentParser) -> None:
    """--scenario NAME, or --study FILE --index I (a stitch of a study file)."""
    p.add_argument("--scenario", default=None, help="a preset scenario (or give --study and --index)")
    p.add_argument("--study", default=None, metavar="FILE", help="a study file written by `study grasp`")
    p.add_argument("--index", type=_int, default=None, metavar="I", help="the stitch of --study to use")


def scenario_of(args: argparse.Namespace) -> ScenarioDescription:
    """The scenario the command's arguments name; sets ``args.scenario`` to its name."""
    from app.models.registry import load_scenario
    from app.study.generator import load_study_file

    if args.study is not None:
        if args.index is None or args.scenario is not None:
            raise NeedleGuideError("--study FILE needs --index I and no --scenario")
        scenario = load_study_file(args.study, args.index)
        args.scenario = scenario.name
        return scenario
    if args.scenario is None or args.index is not None:
        raise NeedleGuideError("give --scenario NAME, or --study FILE with --index I")
    return load_scenario(args.scenario)


def _stitches_path(args: argparse.Namespace) -> Path | None:
    if args.stitches_file:
        return Path(args.stitches_file)
    if args.out:
        return Path(args.out).with_suffix(".stitches.json")
    if args.plots:
        return Path(args.plots) / "stitches.json"
    return None


def _cmd_study_grasp(args: argparse.Namespace) -> None:
    import json

    from app.cli import _emit, _jsonable
    from app.study.generator import StudyError, generate_stitches, load_study, write_study_file
    from app.study.runner import run_outcomes
    from app.study.summary import summarise

    if args.stitches <= 0:
        raise StudyError(f"--stitches must be a positive integer, got {args.stitches}")
    study = load_study(args.config)
    stitches = generate_stitches(study, args.seed, args.stitches, args.needle)
    stitches_file = _stitches_path(args)
    if stitches_file is not None:
        write_study_file(stitches_file, study, args.seed, stitches)
    start = time.perf_counter()
    if args.dask is not None and args.workers != 1:
        raise StudyError("give --workers (local processes) or --dask (a cluster), not both")
    outcomes = run_outcomes(stitches, workers=args.workers, dask=args.dask, progress=not args.no_progress)
    payload: dict[str, Any] = {
        "study": study.name,
        "seed": args.seed,
        "stitches": len(stitches),
        "needle": args.needle,
        "workers": args.workers,
        "dask": args.dask,
        "wall_time_s": time.perf_counter() - start,
        "stitches_file": None if stitches_file is None else str(stitches_file),
        "summary": summarise(outcomes),
        "outcomes": outcomes,
        "plots": [],
    }
    if args.plots:
        from app.study.plots import study_plots

        payload["plots"] = [str(p) for p in study_plots(payload["summary"], outcomes, Path(args.plots))]
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(_jsonable(payload)) + "\n", encoding="utf-8")
    _emit(payload, args.json, _text)


def _cmd_study_guidance(args: argparse.Namespace) -> None:
    from app.cli import _emit
    from app.study.generator import load_study
    from app.study.runner import map_rows
    from app.study.summary import summarise_trainee
    from app.study.trainee import episode_row, trainee_stitches

    study = load_study(args.config)
    start = time.perf_counter()
    chosen = trainee_stitches(study, args.seed, args.episodes)
    items = [(e, index, args.seed, s.model_dump()) for e, (index, s) in enumerate(chosen)]
    rows = map_rows(episode_row, items, workers=args.workers, progress=not args.no_progress, what=("episodes", "ep"))
    payload = {
        "study": study.name, "seed": args.seed, "episodes": len(rows), "workers": args.workers,
        "wall_time_s": time.perf_counter() - start, "summary": summarise_trainee(rows), "rows": rows,
    }  # fmt: skip
    _emit(payload, args.json, _trainee_text)


def _trainee_text(payload: dict[str, Any]) -> str:
    s = payload["summary"]
    return (
        f"{payload['episodes']} episodes: re-grasp with guidance {s['guided']['rate']:.1%}, "
        f"without {s['unguided']['rate']:.1%}, difference {s['paired']['difference']:+.1%}"
    )


def _text(payload: dict[str, Any]) -> str:
    lines = [f"{payload['stitches']} stitches in {payload['wall_time_s']:.1f} s"]
    for s in payload["summary"]["strategies"]:
        solv = s["on_solvable"]["rate"]
        lines.append(
            f"{s['strategy']:<13} re-grasp {s['rate']:.1%}" + ("" if solv is None else f"  on solvable {solv:.1%}")
        )
    return "\n".join(lines)


def _add_shared_options(p: argparse.ArgumentParser, count: str, what: str) -> None:
    """The options both studies take: ``--json``, the count (``--stitches`` or ``--episodes``), the seed,
    the local workers, the study description and the progress bar."""
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(count, type=_int, required=True, metavar="K", help=f"number of {what}")
    p.add_argument("--seed", type=_int, default=1, metavar="S")
    p.add_argument("--workers", type=_int, default=1, metavar="W", help="local worker processes")
    p.add_argument("--config", default="default", help="study description: robots/studies/NAME.yaml or a path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def add_study_command(add: Add) -> None:
    """Register ``study grasp`` and ``study guidance`` through the main parser's ``add``."""
    p = add("study", lambda a: a.study_handler(a), "studies over many generated stitches")
    sub = p.add_subparsers(dest="study_command", required=True)
    g = sub.add_parser("grasp", help="how often each way of choosing a grasp forces a re-grasp")
    g.set_defaults(study_handler=_cmd_study_grasp)
    _add_shared_options(g, "--stitches", "stitches")
    g.add_argument("--dask", default=None, metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://HOST:8786")
    g.add_argument("--needle", default=None, help="only this needle family")
    g.add_argument("--plots", default=None, metavar="DIR", help="write the study's PNGs into DIR")
    g.add_argument("--out", default=None, metavar="FILE", help="write the whole JSON payload here too")
    g.add_argument("--stitches-file", default=None, metavar="FILE", help="where to write the stitches")
    t = sub.add_parser("guidance", help="the simulated trainee, with and without guidance (in this process)")
    t.set_defaults(study_handler=_cmd_study_guidance)
    _add_shared_options(t, "--episodes", "episodes")
