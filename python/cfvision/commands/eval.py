"""`cfvision eval`: Monte-Carlo landings in the lockstep simulator, and the loop-rate study.

    cfvision eval --trials 100 --seed 1                 # table, landing diagram, JSON files
    cfvision eval --trials 20 --seed 1 --json           # the statistics as one JSON object
    cfvision eval --trials 20 --sweep-rate 5,10,20,30,60 --out sweep/

Files in --out (default: a new folder under ./evals): summary.json, trials.json, table.txt,
landing.png; with --sweep-rate: sweep.json and sweep.png (plus one landing diagram per rate).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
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
    scenario_arg,
    seed_arg,
)

if TYPE_CHECKING:
    from cfvision.evaluation.runner import EvalOptions
    from cfvision.evaluation.trials import TrialSpec
    from cfvision.mission.config import MissionConfig
    from cfvision.sim.world.scenario import Scenario

HELP = "fly many randomised simulated landings (lockstep) and report their accuracy"

MAX_TRIALS = 100_000
MAX_WORKERS = 256


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=20, help="number of trials")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the trials")
    parser.add_argument("--scenario", metavar="FILE", default=None, help="scenario TOML")
    parser.add_argument("--config", metavar="FILE", default=None, help="mission config TOML")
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
        help="run the same trials at each loop rate and plot error and time-to-land",
    )  # fmt: skip
    parser.add_argument(
        "--start", choices=("random", "scenario"), default="random",
        help="random: distance 1-2 m, angle +-40 deg, lateral offset, yaw; "
        "scenario: the scenario's own start pose (lighting, noise, drift still vary)",
    )  # fmt: skip
    parser.add_argument(
        "--workers", type=int, default=None, help="processes (default: one per core)"
    )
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


def validate(args: argparse.Namespace) -> tuple[EvalOptions, list[float] | None]:
    """Every argument and file checked, and the first trial's world, camera, detector and
    core built once, before any trial runs or any file is written: what a trial would
    refuse is refused here, in one line."""
    from cfvision.evaluation.runner import EvalOptions, parse_rates
    from cfvision.evaluation.trials import generate_trials

    int_arg(args.trials, "--trials", 1, MAX_TRIALS)
    seed_arg(args.seed)
    if args.workers is not None:
        int_arg(args.workers, "--workers", 1, MAX_WORKERS)
    fixed = args.fixed_processing_ms
    if fixed is not None:
        number_arg(fixed, "--fixed-processing-ms", 0.0, 1000.0)
    if args.rate_limit is not None:
        number_arg(args.rate_limit, "--rate-limit", 0.5, 1000.0)
    rates = None
    if args.sweep_rate is not None:
        try:
            rates = parse_rates(args.sweep_rate)
        except ValueError as exc:
            raise InputError(f"--{exc}") from None
    if args.out is not None:
        out_dir_arg(args.out, "--out")
    scenario = scenario_arg(args.scenario)
    config = config_arg(args.config)
    # The simulator's camera does not use it, but a file named must be a good one.
    config_calibration(config, args.config)
    try:
        options = EvalOptions(
            scenario=args.scenario,
            config=args.config,
            backend=args.backend,
            rate_limit_hz=args.rate_limit,
            start=args.start,
            charge_processing=fixed is None,
            fixed_processing_s=0.0 if fixed is None else fixed / 1000.0,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    spec = generate_trials(1, args.seed)[0]
    try:
        _dry_build(spec, options, scenario, config)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{files_named(scenario=args.scenario, config=args.config)}: {exc}"
        ) from None
    return options, rates


def _dry_build(
    spec: TrialSpec, options: EvalOptions, scenario: Scenario, config: MissionConfig
) -> None:
    """What a trial builds before it flies (evaluation.runner.fly_trial, fly_lockstep)."""
    from cfvision.evaluation.trials import trial_scenario
    from cfvision.flights.simulated import config_for_sim, sim_camera_for
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.sim.world.world import World

    scenario = trial_scenario(spec, scenario, random_start=options.start == "random")
    world = World(scenario, seed=spec.seed)
    calibration = sim_camera_for(world, scenario, spec.seed).renderer.calibration
    config = config_for_sim(config, scenario)
    VisionDetector(config, calibration, options.backend)
    FrameCoreAdapter(config, calibration, options.backend)


def _dump(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")


def run(args: argparse.Namespace) -> int:
    from cfvision.evaluation.progress import EvalProgress
    from cfvision.evaluation.runner import run_sweep, run_trials
    from cfvision.evaluation.stats import check_goal, format_table, summarise
    from cfvision.evaluation.trials import generate_trials

    options, rates = validate(args)
    out = _out_dir(args.out)
    if args.logs:
        options = dataclasses.replace(options, log_root=str(out / "logs"))

    specs = generate_trials(args.trials, args.seed)
    meta = {"seed": args.seed, "backend": args.backend, "scenario": args.scenario,
            "start": args.start, "rate_limit_hz": args.rate_limit}  # fmt: skip

    if rates is not None:
        with EvalProgress(len(specs) * len(rates), label="sweep") as progress:
            sweep = run_sweep(specs, options, rates, args.workers, progress.result, progress.event)
        # The plots' module after the trials: matplotlib takes seconds to import, and the
        # progress is to show from the first second.
        from cfvision.evaluation.report import THESIS_LOOP_RATE_HZ, landing_diagram, sweep_plot

        entries = [{"rate_hz": e["rate_hz"], "summary": e["summary"]} for e in sweep]
        doc = {"thesis_rate_hz": THESIS_LOOP_RATE_HZ, **meta, "sweep": entries}
        _dump(out / "sweep.json", doc)
        _dump(
            out / "sweep_trials.json",
            [{"rate_hz": e["rate_hz"], "trials": [r.as_dict() for r in e["results"]]}
             for e in sweep],
        )  # fmt: skip
        sweep_plot(entries, out / "sweep.png")
        for e in sweep:
            landing_diagram(e["results"], out / f"landing_{e['rate_hz']:g}hz.png",
                            title=f"landing points at {e['rate_hz']:g} Hz")  # fmt: skip
        if args.json:
            print(json.dumps(doc, indent=2))
        else:
            print(f"{'rate [Hz]':>9} {'landed':>7} {'<5cm':>5} {'mean [cm]':>9} {'p95 [cm]':>8} "
                  f"{'std x':>6} {'std y':>6} {'t50 [s]':>7}")  # fmt: skip
            for e in entries:
                s = e["summary"]

                def cm(v: float | None) -> str:
                    return "-" if v is None else f"{100 * v:.2f}"

                t50 = s["time_to_land_s"]["p50"]
                print(
                    f"{e['rate_hz']:>9g} {s['landed']:>3}/{s['trials']:<3} {s['within_5cm']:>5} "
                    f"{cm(s['error_m']['mean']):>9} {cm(s['error_m']['p95']):>8} "
                    f"{cm(s['x_m']['std']):>6} {cm(s['y_m']['std']):>6} "
                    f"{'-' if t50 is None else f'{t50:.1f}':>7}"
                )
            print(f"plot: {out / 'sweep.png'}   data: {out / 'sweep.json'}")
        return 0

    with EvalProgress(len(specs)) as progress:
        results = run_trials(specs, options, args.workers, progress.result, progress.event)
    from cfvision.evaluation.report import THESIS_MEAN_X_Y_YAW, THESIS_STD_X_Y_YAW, landing_diagram

    thesis = {"mean_x_y_yaw": THESIS_MEAN_X_Y_YAW, "std_x_y_yaw": THESIS_STD_X_Y_YAW}
    summary = summarise(results)
    _dump(out / "summary.json", {**summary, "meta": meta})
    _dump(out / "trials.json", [r.as_dict() for r in results])
    table = format_table(results, summary, thesis=thesis)
    (out / "table.txt").write_text(table + "\n", encoding="utf-8")
    landing_diagram(results, out / "landing.png")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table(results, summary, max_rows=20, thesis=thesis))
        misses = check_goal(summary)
        print("goal (all land, >= 99 % within 5 cm, std <= 1.5 cm per axis): "
              + ("met" if not misses else "missed: " + "; ".join(misses)))  # fmt: skip
        print(f"diagram: {out / 'landing.png'}   table: {out / 'table.txt'}   "
              f"data: {out / 'summary.json'}, {out / 'trials.json'}")  # fmt: skip
    return 0
