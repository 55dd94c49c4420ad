"""Running trials: one lockstep flight each, spread over a process pool (both cores).

Each worker process flies whole trials; a trial depends only on its `TrialSpec` and the
options, so the results do not depend on the number of workers or the order they finish in
(up to the processing time charged to simulated time, which is measured, not scripted).
OpenCV is held to one thread per worker: the workers already use every core, and a detector
spreading over cores would only make the charged processing times noisier.
"""

from __future__ import annotations

import importlib.util
import math
import os
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol

from cfvision.core import BACKENDS
from cfvision.evaluation import overrides
from cfvision.evaluation.overrides import Override
from cfvision.evaluation.progress import POINT, POOL, READY, STARTED
from cfvision.evaluation.route_cycles import cycles_record, route_record
from cfvision.evaluation.stats import TrialResult
from cfvision.evaluation.trials import TrialSpec, trial_scenario

START_MODES = ("random", "scenario")
# Where the trials run: this machine's process pool, or a Dask cluster (evaluation.dask_engine).
ENGINES = ("local", "dask")
# How often the parent looks at the workers' events (trial started, worker ready).
EVENT_POLL_S = 0.25


@dataclass(frozen=True)
class EvalOptions:
    """How every trial of one evaluation is flown."""

    scenario: str | None = None  # scenario TOML; None: the simulator's default (the thesis's)
    config: str | None = None  # mission TOML; None: the documented defaults
    backend: str = "rust"
    rate_limit_hz: float | None = None  # at most this many processed frames per second
    start: str = "random"  # "random": the spec's start; "scenario": the scenario's own start
    charge_processing: bool = True  # real per-tick processing time advances simulated time
    fixed_processing_s: float = 0.0  # charged per tick instead, when charge_processing is off
    log_root: str | None = None  # write each trial's flight log under this folder
    # Keys set over the files' own (evaluation.overrides): a sweep point's values.
    config_overrides: tuple[Override, ...] = ()
    scenario_overrides: tuple[Override, ...] = ()
    mission: str | None = None  # a route TOML (mission.route): every trial flies it
    cycles: int = 1  # missions flown, recharging on the scenario's pad in between

    def __post_init__(self) -> None:
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or self.cycles < 1:
            raise ValueError(f"cycles: must be an integer >= 1, got {self.cycles!r}")
        if self.mission is not None and self.cycles > 1:
            # each recharge cycle starts the mission afresh, without the route's legs
            raise ValueError("cycles: a route (mission) is flown once; give one or the other")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: expected 'rust' or 'python', got {self.backend!r}")
        if self.start not in START_MODES:
            raise ValueError(f"start: expected one of {START_MODES}, got {self.start!r}")
        fixed = self.fixed_processing_s
        if not (math.isfinite(fixed) and 0.0 <= fixed <= 1.0):
            raise ValueError(f"fixed_processing_s: must be in [0, 1] s, got {fixed}")
        hz = self.rate_limit_hz
        if hz is not None and not (math.isfinite(hz) and 0.5 <= hz <= 1000.0):
            raise ValueError(f"rate_limit_hz: must be in [0.5, 1000] Hz, got {hz}")


class EngineError(RuntimeError):
    """The engine cannot be used: not installed, not reachable, no workers."""


def require_engine(engine: str) -> None:
    """Raises EngineError (saying how to install it) unless `engine` can run here."""
    if engine not in ENGINES:
        raise EngineError(f"--engine: expected one of {ENGINES}, got {engine!r}")
    if engine == "dask" and importlib.util.find_spec("distributed") is None:
        raise EngineError(
            "--engine dask: needs Dask distributed, which is not installed: install"
            " cfvision[dask] (pip install 'cfvision[dask]', or pip install 'dask[distributed]')"
        )


class TrialEngine(Protocol):
    """Runs trials somewhere other than this machine's pool (evaluation.dask_engine)."""

    def workers(self) -> int: ...

    def run(
        self,
        specs: Sequence[TrialSpec],
        options: EvalOptions,
        on_result: Callable[[TrialResult], None] | None = None,
        on_event: Callable[[str, float], None] | None = None,
    ) -> list[TrialResult]: ...


def run_trial(spec: TrialSpec, options: EvalOptions) -> TrialResult:
    """Flies one trial in lockstep; a failure of the harness itself is reported as an
    aborted trial with the exception as its reason (the evaluation goes on)."""
    try:
        return fly_trial(spec, options)
    except Exception as exc:
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return TrialResult(
            index=spec.index,
            seed=spec.seed,
            outcome="aborted",
            reason=f"harness error: {detail}",
            spec=spec.as_dict(),
        )


def fly_trial(spec: TrialSpec, options: EvalOptions) -> TrialResult:
    """One trial flown in lockstep, as a `TrialResult` read from the ground truth."""
    from cfvision.flights.lockstep import fly_lockstep
    from cfvision.mission.route import load_route

    base = overrides.scenario(options.scenario, options.scenario_overrides)
    scenario = trial_scenario(spec, base, random_start=options.start == "random")
    config = overrides.mission_config(options.config, options.config_overrides)
    log_dir = None
    if options.log_root is not None:
        log_dir = Path(options.log_root) / f"trial_{spec.index:04d}"
    route = None if options.mission is None else load_route(options.mission)
    flight = fly_lockstep(
        scenario,
        config,
        seed=spec.seed,
        backend=options.backend,
        rate_limit_hz=options.rate_limit_hz,
        charge_processing=options.charge_processing,
        fixed_processing_s=options.fixed_processing_s,
        log_dir=log_dir,
        cycles=options.cycles,
        route=route,
    )
    r = flight.result
    outcome, reason = r.outcome.value, r.reason
    if flight.crashed:
        outcome = "crashed"
    elif outcome == "landed" and flight.landing is None:
        outcome, reason = "aborted", f"never touched down ({reason})"
    fields: dict[str, float] = {}
    if flight.landing is not None and outcome != "crashed":
        err = flight.landing
        fields = {
            "x_m": float(err.dx_m),
            "y_m": float(err.dy_m),
            "error_m": float(err.distance_m),
            "yaw_deg": math.degrees(float(err.yaw_rel_rad)),
            "time_to_land_s": flight.touchdown_t_s,
        }
    return TrialResult(
        index=spec.index,
        seed=spec.seed,
        outcome=outcome,
        reason=reason,
        sim_time_s=float(flight.world.t_s),
        wall_time_s=flight.wall_s,
        rate_hz_mean=float(r.loop.get("rate_hz_mean", math.nan)),
        latency_ms_p50=float(r.loop.get("latency_ms_p50", math.nan)),
        spec=spec.as_dict(),
        wind_vx_M_mps=-float(r.wind_comp_M_mps[0]),
        wind_vy_M_mps=-float(r.wind_comp_M_mps[1]),
        route=None
        if route is None
        else route_record(flight.summary["route"], flight.touchdown_t_s, flight.config),
        cycles=None
        if options.cycles == 1
        else cycles_record(r.cycles, options.cycles, flight.config),
        **fields,
    )


# The events queue of this worker process (set by init_worker), None in the parent.
_EVENTS: Any = None


def init_worker(events: Any = None, options: EvalOptions | None = None) -> None:
    """Does a worker's one-off work before its first trial, then says it is ready: the imports
    (numpy, OpenCV, the simulator, the mission) and the renderer's per-pixel lens rays, which
    are cached per calibration and take seconds. Otherwise the first trial of each worker
    would carry that cost, looking slower than the rest and skewing the first ETA."""
    global _EVENTS
    import cv2

    cv2.setNumThreads(1)
    if options is not None:
        _warm_up(options)
    _EVENTS = events
    if events is not None:
        events.put((READY, os.getpid()))


def _warm_up(options: EvalOptions) -> None:
    from cfvision.sim.camera.render import Renderer

    try:
        scenario = overrides.scenario(options.scenario, options.scenario_overrides)
        # the ray grids (per calibration) and the scene's textures (per scene) are cached
        Renderer(scenario.camera.calibration(scenario.source_dir), scenario.scene())
    except Exception:  # a bad scenario is reported by every trial (run_trial), not here
        return


def _run_trial_reporting(spec: TrialSpec, options: EvalOptions) -> TrialResult:
    if _EVENTS is not None:
        _EVENTS.put((STARTED, spec.index))
    return run_trial(spec, options)


def default_workers() -> int:
    """Both cores when there are two (or more): the machine this runs on has two."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, n)


def run_trials(
    specs: Sequence[TrialSpec],
    options: EvalOptions,
    workers: int | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
    on_event: Callable[[str, float], None] | None = None,
    engine: TrialEngine | None = None,
) -> list[TrialResult]:
    """All trials, sorted by index. `workers` 1 runs them in this process; an `engine` runs
    them on its own workers instead. `on_result` gets each result as it comes;
    `on_event(kind, value)` what happens before results do (`evaluation.progress`: "pool"
    with the number of workers, "ready" with a worker's pid, "started" with a trial's
    index), called in this thread."""
    if engine is not None:
        return engine.run(specs, options, on_result, on_event)
    n_pool = pool_size(len(specs), workers)
    results: list[TrialResult] = []

    def event(kind: str, value: float) -> None:
        if on_event is not None:
            on_event(kind, value)

    if n_pool == 1:
        event(POOL, 1)
        init_worker(None, options)
        event(READY, os.getpid())
        for spec in specs:
            event(STARTED, spec.index)
            r = run_trial(spec, options)
            results.append(r)
            if on_result is not None:
                on_result(r)
        return sorted(results, key=lambda r: r.index)
    # spawn, not fork: the parent may hold threads (log writers, OpenCV's pool).
    ctx = get_context("spawn")
    events = ctx.SimpleQueue() if on_event is not None else None

    def drain() -> None:
        while events is not None and not events.empty():
            event(*events.get())

    event(POOL, n_pool)
    with ProcessPoolExecutor(
        max_workers=n_pool,
        mp_context=ctx,
        initializer=init_worker,
        initargs=(events, options),
    ) as pool:
        pending: set[Future[TrialResult]] = {
            pool.submit(_run_trial_reporting, s, options) for s in specs
        }
        while pending:
            # Wake up now and then for the workers' events: a trial takes tens of seconds.
            done, pending = wait(pending, timeout=EVENT_POLL_S, return_when=FIRST_COMPLETED)
            drain()
            for fut in done:
                r = fut.result()
                results.append(r)
                if on_result is not None:
                    on_result(r)
    return sorted(results, key=lambda r: r.index)


def run_sweep(
    specs: Sequence[TrialSpec],
    points: Sequence[EvalOptions],
    workers: int | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
    on_event: Callable[[str, float], None] | None = None,
    engine: TrialEngine | None = None,
) -> list[list[TrialResult]]:
    """The same trials flown with each point's options (`evaluation.sweep.point_options`):
    each point's results, in the points' order. `on_event` also gets ("point", its index)
    before each point's trials."""
    out: list[list[TrialResult]] = []
    for i, opts in enumerate(points):
        if on_event is not None:
            on_event(POINT, i)
        out.append(run_trials(specs, opts, workers, on_result, on_event, engine))
    return out


def pool_size(n_trials: int, workers: int | None = None) -> int:
    """The worker processes `run_trials` starts for `n_trials` (1: none, in this process)."""
    n_workers = default_workers() if workers is None else workers
    if n_workers < 1:
        raise ValueError(f"workers: must be >= 1, got {n_workers}")
    return 1 if n_trials <= 1 else min(n_workers, n_trials)
