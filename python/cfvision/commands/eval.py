"""`cfvision eval`: Monte-Carlo landings in the lockstep simulator, and the loop-rate study.

    cfvision eval --trials 100 --seed 1                 # table, landing diagram, JSON files
    cfvision eval --trials 20 --seed 1 --json           # the statistics as one JSON object
    cfvision eval --trials 20 --sweep-rate 5,10,20,30,60 --out sweep/
    cfvision eval --trials 20 --sweep approach.standoff_m=0.1,0.2 --sweep camera.frame_rate_hz=15,30
    cfvision eval --scenario scenarios/markers.toml --mission missions/markers-route.toml
    cfvision eval --scenario scenarios/qi-pad.toml --cycles 2

Files in --out (default: a new folder under ./evals): summary.json, trials.json, table.txt,
landing.png; with --sweep or --sweep-rate: sweep.json, sweep_trials.json, sweep.txt and
sweep.png (plus one landing diagram per point). `--sweep-rate HZ,...` is `--sweep
rate_limit_hz=HZ,...`; its points keep their `rate_hz` field. Every JSON written or printed
holds `provenance` (evaluation.provenance): version, git commit, inputs, seeds, engine.
`--engine dask --address tcp://HOST:PORT` flies the trials on a Dask cluster
(evaluation.dask_engine); the results are the same for the same seeds. `--mission FILE` flies
a route (mission.route) in every trial and `--cycles N` N missions recharging in between
(evaluation.route_cycles): the JSON gains `route` or `cycles`, per trial and summarised.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cfvision.commands.errors import InputError
from cfvision.commands.inputs import (
    config_arg,
    config_calibration,
    files_named,
    int_arg,
    number_arg,
    out_dir_arg,
    route_arg,
    scenario_arg,
    seed_arg,
)
from cfvision.evaluation import overrides
from cfvision.evaluation.sweep import (
    SweepAxis,
    grid,
    make_axis,
    point_file_label,
    point_label,
    point_options,
    point_values,
    rate_axis,
    sources_axis,
    split_sweep,
)

if TYPE_CHECKING:
    from cfvision.evaluation.runner import EvalOptions, TrialEngine
    from cfvision.evaluation.trials import TrialSpec
    from cfvision.mission.config import MissionConfig
    from cfvision.mission.route import Route
    from cfvision.sim.world.scenario import Scenario

HELP = "fly many randomised simulated landings (lockstep) and report their accuracy"

MAX_TRIALS = 100_000
MAX_WORKERS = 256
MAX_CYCLES = 100


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=20, help="number of trials")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the trials")
    parser.add_argument("--scenario", metavar="FILE", default=None, help="scenario TOML")
    parser.add_argument("--config", metavar="FILE", default=None, help="mission config TOML")
    parser.add_argument(
        "--mission", metavar="FILE", default=None,
        help="every trial flies this route over a marker map (as cfvision fly --mission), then"
        " lands; per waypoint its true error and leg time",
    )  # fmt: skip
    parser.add_argument(
        "--cycles", type=int, default=1, metavar="N",
        help="every trial flies the mission N times, recharging on the scenario's pad in between"
        " (as cfvision fly --cycles; needs a scenario with [charger]); per cycle its true"
        " landing error, retries and charge time",
    )  # fmt: skip
    parser.add_argument(
        "--backend", choices=("rust", "python"), default="rust",
        help="per-frame core: the Rust core or its pure-Python twin",
    )  # fmt: skip
    parser.add_argument(
        "--rate-limit", type=float, default=None, metavar="HZ",
        help="process at most HZ frames per second (the thesis loop: ~10)",
    )  # fmt: skip
    parser.add_argument(
        "--sweep-rate", default=None, metavar="HZ,HZ,...",
        help="run the same trials at each loop rate and plot error and time-to-land "
        "(the same as --sweep rate_limit_hz=HZ,HZ,...)",
    )  # fmt: skip
    parser.add_argument(
        "--sweep", action="append", default=None, metavar="KEY=V1,V2,...",
        help="run the same trials at each value of KEY: a mission config key "
        "(approach.standoff_m), a scenario key (camera.frame_rate_hz; write config.KEY or "
        "scenario.KEY where both files have it) or rate_limit_hz; values as in TOML. "
        "Repeat for a grid of every combination",
    )  # fmt: skip
    parser.add_argument(
        "--sweep-sources", default=None, metavar="FILE",
        help="run the same trials with none, each and all of the error sources the scenario"
        " FILE switches on (scenarios/realistic.toml), each on top of --scenario (default:"
        " the thesis's): what each source costs alone",
    )  # fmt: skip
    parser.add_argument(
        "--start", choices=("random", "scenario"), default="random",
        help="random: distance 1-2 m, angle +-40 deg, lateral offset, yaw; "
        "scenario: the scenario's own start pose (lighting, noise, drift still vary)",
    )  # fmt: skip
    parser.add_argument(
        "--workers", type=int, default=None,
        help="processes (default: one per core); with --engine dask and no --address, the"
        " local cluster's workers",
    )  # fmt: skip
    parser.add_argument(
        "--engine", choices=("local", "dask"), default="local",
        help="local: this machine's process pool; dask: a Dask cluster (the dask extra),"
        " at --address or, without it, a local one",
    )  # fmt: skip
    parser.add_argument(
        "--address", default=None, metavar="tcp://HOST:PORT",
        help="with --engine dask: the scheduler of a running cluster",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="folder for the results (default: a new one under evals/)",
    )
    parser.add_argument(
        "--logs", action="store_true", help="also keep every trial's flight log in DIR/logs"
    )
    parser.add_argument(
        "--fixed-processing-ms", type=float, default=None, metavar="MS",
        help="charge this processing time per tick instead of the measured one "
        "(bit-for-bit repeatable runs)",
    )  # fmt: skip


def _out_dir(arg: str | None) -> Path:
    try:
        if arg is not None:
            path = Path(arg)
            path.mkdir(parents=True, exist_ok=True)
            return path
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path, n = Path("evals") / stamp, 1
        while path.exists():
            path = Path("evals") / f"{stamp}-{n}"
            n += 1
        path.mkdir(parents=True)
        return path
    except OSError as exc:
        where = arg if arg is not None else "evals/"
        raise InputError(f"--out {where}: cannot create ({exc.strerror or exc})") from None


@dataclass(frozen=True)
class Plan:
    """An evaluation checked and ready to fly: the options every trial shares, the sweep's
    axes (none: no sweep) and the base scenario and mission config."""

    options: EvalOptions
    axes: tuple[SweepAxis, ...]
    scenario: Scenario
    config: MissionConfig
    route: Route | None = None  # --mission's, as read


def _check_engine(args: argparse.Namespace) -> None:
    from cfvision.evaluation.runner import EngineError, require_engine

    if args.address is not None and args.engine != "dask":
        raise InputError("--address: only with --engine dask")
    if args.address is not None and "://" not in args.address:
        raise InputError(f"--address: expected tcp://HOST:PORT, got {args.address!r}")
    try:
        require_engine(args.engine)
    except EngineError as exc:
        raise InputError(str(exc)) from None


@contextmanager
def _engine(args: argparse.Namespace) -> Iterator[TrialEngine | None]:
    """The trial engine asked for (None: the local pool), open for the whole evaluation."""
    if args.engine != "dask":
        yield None
        return
    from cfvision.evaluation.dask_engine import DaskEngine
    from cfvision.evaluation.runner import EngineError

    try:
        with DaskEngine(args.address, args.workers) as engine:
            yield engine
    except EngineError as exc:
        raise InputError(str(exc)) from None


def validate(args: argparse.Namespace) -> Plan:
    """Every argument and file checked, and the first trial's world, camera, detector and
    core built once (once per sweep point), before any trial runs or any file is written:
    what a trial would refuse is refused here, in one line."""
    from cfvision.evaluation.runner import EvalOptions
    from cfvision.evaluation.trials import generate_trials

    int_arg(args.trials, "--trials", 1, MAX_TRIALS)
    seed_arg(args.seed)
    if args.workers is not None:
        int_arg(args.workers, "--workers", 1, MAX_WORKERS)
    _check_engine(args)
    fixed = args.fixed_processing_ms
    if fixed is not None:
        number_arg(fixed, "--fixed-processing-ms", 0.0, 1000.0)
    if args.rate_limit is not None:
        number_arg(args.rate_limit, "--rate-limit", 0.5, 1000.0)
    rate = None
    if args.sweep_rate is not None:
        try:
            rate = rate_axis(args.sweep_rate)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    if args.out is not None:
        out_dir_arg(args.out, "--out")
    _check_mission_cycles(args)
    scenario = scenario_arg(args.scenario)
    config = config_arg(args.config)
    # The simulator's camera does not use it, but a file named must be a good one.
    config_calibration(config, args.config)
    route = route_arg(args.mission, config, scenario) if args.mission is not None else None
    if args.cycles > 1 and not scenario.charger.enabled:
        where = "the thesis scenario" if args.scenario is None else f"--scenario {args.scenario}"
        raise InputError(
            f"--cycles {args.cycles}: {where} has no charging pad (a [charger] table with"
            " enabled = true, as in scenarios/qi-pad.toml)"
        )
    try:
        options = EvalOptions(
            scenario=args.scenario,
            config=args.config,
            backend=args.backend,
            rate_limit_hz=args.rate_limit,
            start=args.start,
            charge_processing=fixed is None,
            fixed_processing_s=0.0 if fixed is None else fixed / 1000.0,
            mission=args.mission,
            cycles=args.cycles,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    axes = _sweep_axes(args, rate)
    spec = generate_trials(1, args.seed)[0]
    for point in grid(axes):
        opts = point_options(options, axes, point)
        where = files_named(scenario=args.scenario, config=args.config)
        if axes:
            where = f"--sweep {point_label(axes, point)} (with {where})"
        try:
            point_scenario = overrides.scenario(options.scenario, opts.scenario_overrides)
            point_config = overrides.mission_config(options.config, opts.config_overrides)
            _dry_build(spec, opts, point_scenario, point_config, route)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: {exc}") from None
    return Plan(options=options, axes=axes, scenario=scenario, config=config, route=route)


def _check_mission_cycles(args: argparse.Namespace) -> None:
    """--mission and --cycles: each alone, and never with a sweep."""
    int_arg(args.cycles, "--cycles", 1, MAX_CYCLES)
    if args.mission is not None and args.cycles > 1:
        raise InputError(
            f"--mission with --cycles {args.cycles}: a route is flown once (each recharge"
            " cycle starts the mission afresh, without the route's legs); give one or the other"
        )
    swept = args.sweep or args.sweep_rate is not None
    flag = "--sweep-rate" if args.sweep_rate is not None and not args.sweep else "--sweep"
    if swept and args.mission is not None:
        raise InputError(f"--mission with {flag}: not supported (the sweep reports landings only)")
    if swept and args.cycles > 1:
        raise InputError(
            f"--cycles {args.cycles} with {flag}: not supported (the sweep reports landings only)"
        )


def _sweep_axes(args: argparse.Namespace, rate: SweepAxis | None) -> tuple[SweepAxis, ...]:
    """The --sweep axes in the order given, then --sweep-rate's; each value checked alone."""
    axes: list[SweepAxis] = []
    for text in args.sweep or ():
        try:
            key, values = split_sweep(text)
            axis = make_axis(
                key, values, scenario_path=args.scenario, config_path=args.config,
                random_start=args.start == "random",
            )  # fmt: skip
        except ValueError as exc:
            raise InputError(f"--sweep {exc}") from None
        axes.append(axis)
    if args.sweep_sources is not None:
        if not Path(args.sweep_sources).is_file():
            raise InputError(f"--sweep-sources {args.sweep_sources}: no such file")
        try:
            axes.append(sources_axis(args.sweep_sources, args.scenario))
        except ValueError as exc:
            raise InputError(f"--sweep-sources {exc}") from None
    if rate is not None:
        axes.append(rate)
    seen: dict[tuple[str, str], str] = {}
    for axis in axes:
        given = "--sweep-rate" if axis is rate else f"--sweep {axis.key}"
        if (axis.target, axis.name) in seen:
            raise InputError(
                f"{given}: {axis.key} is swept twice (also {seen[axis.target, axis.name]})"
            )
        seen[axis.target, axis.name] = given
    flights = len(grid(axes)) * args.trials
    if axes and flights > MAX_TRIALS:
        raise InputError(
            f"--sweep: {len(grid(axes))} points x {args.trials} trials = {flights} flights;"
            f" at most {MAX_TRIALS}"
        )
    return tuple(axes)


def _dry_build(
    spec: TrialSpec,
    options: EvalOptions,
    scenario: Scenario,
    config: MissionConfig,
    route: Route | None = None,
) -> None:
    """What a trial builds before it flies (evaluation.runner.fly_trial, fly_lockstep)."""
    from cfvision.evaluation.trials import trial_scenario
    from cfvision.flights.simulated import config_for_sim, sim_camera_for
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.mission.route import configure
    from cfvision.sim.world.world import World

    scenario = trial_scenario(spec, scenario, random_start=options.start == "random")
    world = World(scenario, seed=spec.seed)
    calibration = sim_camera_for(world, scenario, spec.seed).renderer.calibration
    config = config_for_sim(config, scenario)
    if route is not None:
        config = configure(route, config)
    VisionDetector(config, calibration, options.backend)
    FrameCoreAdapter(config, calibration, options.backend)


def _dump(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")


def _argv(args: argparse.Namespace) -> list[str]:
    """The command line after `cfvision` (cli.main records it; sys.argv when called
    otherwise)."""
    argv = getattr(args, "_argv", None)
    return list(sys.argv[1:] if argv is None else argv)


def run(args: argparse.Namespace) -> int:
    from cfvision.evaluation.progress import EvalProgress
    from cfvision.evaluation.provenance import provenance
    from cfvision.evaluation.runner import pool_size, run_trials
    from cfvision.evaluation.stats import check_goal, format_table, summarise
    from cfvision.evaluation.trials import generate_trials
    from cfvision.flights.simulated import config_for_sim

    plan = validate(args)
    options = plan.options
    out = _out_dir(args.out)
    if args.logs:
        options = dataclasses.replace(options, log_root=str(out / "logs"))

    specs = generate_trials(args.trials, args.seed)
    meta = {"seed": args.seed, "backend": args.backend, "scenario": args.scenario,
            "start": args.start, "rate_limit_hz": args.rate_limit,
            "mission": args.mission, "cycles": args.cycles}  # fmt: skip
    with _engine(args) as engine:
        prov = provenance(
            argv=_argv(args),
            config=config_for_sim(plan.config, plan.scenario),  # as flown: the world's marker
            scenario=plan.scenario,
            seed=args.seed,
            trial_seeds=[s.seed for s in specs],
            workers=engine.workers() if engine else pool_size(len(specs), args.workers),
            sweep=[a.as_dict() for a in plan.axes],
            engine=None if engine is None else f"dask {args.address or 'local cluster'}",
            mission=args.mission,
            route=plan.route,
            cycles=args.cycles,
        )
        if plan.axes:
            return _run_sweep(args, plan.axes, options, specs, meta, prov, out, engine)
        with EvalProgress(len(specs)) as progress:
            results = run_trials(
                specs, options, args.workers, progress.result, progress.event, engine
            )
    from cfvision.evaluation.report import THESIS_MEAN_X_Y_YAW, THESIS_STD_X_Y_YAW, landing_diagram

    thesis = {"mean_x_y_yaw": THESIS_MEAN_X_Y_YAW, "std_x_y_yaw": THESIS_STD_X_Y_YAW}
    summary = summarise(results)
    goal = plan.scenario.goal
    misses = check_goal(summary, goal)
    summary["goal"] = {**dataclasses.asdict(goal), "met": not misses, "misses": misses}
    _dump(out / "summary.json", {**summary, "meta": meta, "provenance": prov})
    _dump(out / "trials.json", [r.as_dict() for r in results])
    table = format_table(results, summary, thesis=thesis)
    (out / "table.txt").write_text(table + "\n", encoding="utf-8")
    landing_diagram(results, out / "landing.png")
    if args.json:
        print(json.dumps({**summary, "provenance": prov}, indent=2))
    else:
        print(format_table(results, summary, max_rows=20, thesis=thesis))
        print(f"goal ({goal.describe()}): "
              + ("met" if not misses else "missed: " + "; ".join(misses)))  # fmt: skip
        print(f"diagram: {out / 'landing.png'}   table: {out / 'table.txt'}   "
              f"data: {out / 'summary.json'}, {out / 'trials.json'}")  # fmt: skip
    return 0


def _run_sweep(
    args: argparse.Namespace,
    axes: Sequence[SweepAxis],
    options: EvalOptions,
    specs: Sequence[TrialSpec],
    meta: dict[str, Any],
    prov: dict[str, Any],
    out: Path,
    engine: TrialEngine | None = None,
) -> int:
    """The same trials at every point of the sweep's grid: sweep.json (one entry per point:
    its values and summary), sweep_trials.json, sweep.txt, sweep.png, a landing diagram per
    point."""
    from cfvision.evaluation.progress import EvalProgress
    from cfvision.evaluation.runner import run_sweep
    from cfvision.evaluation.stats import format_sweep_table, summarise

    points = grid(axes)
    per_point = []
    for point in points:
        opts = point_options(options, axes, point)
        if options.log_root is not None:
            log_root = str(Path(options.log_root) / point_file_label(axes, point))
            opts = dataclasses.replace(opts, log_root=log_root)
        per_point.append(opts)
    labels = [point_label(axes, p) for p in points]
    with EvalProgress(len(specs) * len(points), label="sweep", point_labels=labels) as progress:
        results = run_sweep(specs, per_point, args.workers, progress.result, progress.event, engine)
    # The plots' module after the trials: matplotlib takes seconds to import, and the
    # progress is to show from the first second.
    from cfvision.evaluation.report import THESIS_LOOP_RATE_HZ, landing_diagram, sweep_plot

    rate = next((a for a in axes if a.is_rate), None)
    keys = [a.key for a in axes]
    entries: list[dict[str, Any]] = []
    for point, point_results in zip(points, results, strict=True):
        values = point_values(axes, point)
        entry: dict[str, Any] = {"values": values, "summary": summarise(point_results)}
        if rate is not None:  # the loop-rate study's own field
            entry = {"rate_hz": float(values[rate.key]), **entry}
        entries.append(entry)
    doc: dict[str, Any] = {**meta, "keys": keys, "axes": [a.as_dict() for a in axes],
                           "sweep": entries, "provenance": prov}  # fmt: skip
    if rate is not None:
        doc = {"thesis_rate_hz": THESIS_LOOP_RATE_HZ, **doc}
    _dump(out / "sweep.json", doc)
    _dump(
        out / "sweep_trials.json",
        [{**{k: v for k, v in e.items() if k != "summary"}, "trials": [r.as_dict() for r in rs]}
         for e, rs in zip(entries, results, strict=True)],
    )  # fmt: skip
    table = format_sweep_table(keys, entries)
    (out / "sweep.txt").write_text(table + "\n", encoding="utf-8")
    first = axes[0]
    sweep_plot(
        entries, out / "sweep.png", keys=keys, log_x=first.is_rate,
        reference=(THESIS_LOOP_RATE_HZ, "thesis ~10 Hz") if first.is_rate else None,
        title="landing accuracy and time to land against loop rate" if first.is_rate else "",
        xlabel="loop rate [Hz]" if first.is_rate else "",
    )  # fmt: skip
    for point, point_results, label in zip(points, results, labels, strict=True):
        landing_diagram(point_results, out / f"landing_{point_file_label(axes, point)}.png",
                        title=f"landing points at {label}")  # fmt: skip
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(table)
        print(f"plot: {out / 'sweep.png'}   table: {out / 'sweep.txt'}   "
              f"data: {out / 'sweep.json'}, {out / 'sweep_trials.json'}")  # fmt: skip
    return 0
