"""The sim section of `cfvision bench`: one lockstep trial of the thesis scenario per backend,
as `cfvision eval` flies it (`flights.lockstep.fly_lockstep`), timed stage by stage.

The trial is the thesis scenario (the default `Scenario` and `MissionConfig`) with a fixed
seed and a fixed processing charge of zero, so both backends fly the same simulated flight
and differ only in the wall time their work takes. For the bench run only, the stage methods
are wrapped with an exclusive-time accumulator (a stage's time excludes the stages called
inside it) and restored afterwards; normal flights run unwrapped:

- physics: `World.advance_to` and `World.handle_command` (vehicle and firmware stepping),
- render: `SimCamera._render` (one rendered frame per call),
- detection: `VisionDetector.locate`, core: `FrameCoreAdapter.process`,
- mission: `MissionRunner.run` less the stages above (state machine, lockstep link and feed).

The camera's frames are drawn by the renderer's Rust kernels in both (the simulator's side,
not the mission's backend); a third trial, `rust_twin_render`, flies the Rust core with the
renderer's numpy/OpenCV twin, for the renderer's speed-up measured in the same run. Besides
wall time, each trial's CPU time (OpenCV on one thread, as in an evaluation's workers) gives
simulated seconds per CPU second: on a shared machine that is one core's speed.

Set-up (world, camera and renderer, detector and core built before the runner starts) is
reported apart; shares are of the flight's wall time after set-up, so what no stage covers
(the summary after the flight) is the gap between their sum and 1.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable, Iterator
from typing import Any

from cfvision.core import BACKENDS
from cfvision.mission.config import MissionConfig
from cfvision.sim.world.scenario import Scenario

SEED = 0
# --quick: the mission gives up and lands after this long (a smoke run, not a full landing).
QUICK_MISSION_TIMEOUT_S = 8.0
STAGES = ("physics", "render", "detection", "core", "mission")
TWIN_RENDER = "rust_twin_render"  # the report's entry: Rust core, Python renderer kernels


class StageTimer:
    """Exclusive wall time per stage: entering a stage pauses the one it was called from."""

    def __init__(self, counter: Callable[[], float] = time.perf_counter) -> None:
        self._counter = counter
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.calls = dict.fromkeys(STAGES, 0)
        self._stack: list[list[Any]] = []  # [stage, time it (re)started]
        self.first_entry: dict[str, float] = {}

    def enter(self, stage: str) -> None:
        now = self._counter()
        if self._stack:
            parent = self._stack[-1]
            self.seconds[parent[0]] += now - parent[1]
        self.first_entry.setdefault(stage, now)
        self.calls[stage] += 1
        self._stack.append([stage, now])

    def leave(self) -> None:
        now = self._counter()
        stage, started = self._stack.pop()
        self.seconds[stage] += now - started
        if self._stack:
            self._stack[-1][1] = now


def _stage_methods() -> list[tuple[type, str, str]]:
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.mission.runner import MissionRunner
    from cfvision.sim.camera.camera import SimCamera
    from cfvision.sim.world.world import World

    return [
        (World, "advance_to", "physics"),
        (World, "handle_command", "physics"),
        (SimCamera, "_render", "render"),
        (VisionDetector, "locate", "detection"),
        (FrameCoreAdapter, "process", "core"),
        (MissionRunner, "run", "mission"),
    ]


@contextlib.contextmanager
def timed_stages(timer: StageTimer) -> Iterator[None]:
    """The stage methods wrapped to charge `timer` while the block runs; the class
    attributes are put back as they were when it ends, however it ends."""
    saved: list[tuple[type, str, Any]] = []
    try:
        for owner, name, stage in _stage_methods():
            original = owner.__dict__[name]
            saved.append((owner, name, original))
            setattr(owner, name, _wrapped(original, stage, timer))
        yield
    finally:
        for owner, name, original in reversed(saved):
            setattr(owner, name, original)


def _wrapped(method: Callable[..., Any], stage: str, timer: StageTimer) -> Callable[..., Any]:
    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        timer.enter(stage)
        try:
            return method(*args, **kwargs)
        finally:
            timer.leave()

    return wrapper


def time_trial(backend: str, quick: bool, render_backend: str = "rust") -> dict[str, Any]:
    """One lockstep trial of the thesis scenario with `backend`, its frames drawn by
    `render_backend`'s renderer kernels, timed by stage."""
    from cfvision.flights.lockstep import fly_lockstep

    config = MissionConfig()
    if quick:
        config = config.replace("flight", mission_timeout_s=QUICK_MISSION_TIMEOUT_S)
    _warm_up(backend, config)
    timer = StageTimer()
    with timed_stages(timer), _one_thread():
        t0 = time.perf_counter()
        c0 = time.process_time()
        flight = fly_lockstep(
            Scenario(), config, seed=SEED, backend=backend, render_backend=render_backend,
            charge_processing=False,
        )  # fmt: skip
        wall_s = time.perf_counter() - t0
        cpu_s = time.process_time() - c0
    setup_s = timer.first_entry.get("mission", t0) - t0
    flown_s = wall_s - setup_s
    sim_s = float(flight.world.t_s)
    frames = timer.calls["render"]
    return {
        "outcome": flight.result.outcome.value,
        "sim_s": sim_s,
        "wall_s": wall_s,
        "setup_s": setup_s,
        "flight_wall_s": flown_s,
        "sim_s_per_wall_s": sim_s / flown_s,
        # CPU time of the whole trial (set-up included): on a shared machine the wall time
        # counts the other processes' turns, this only ours.
        "cpu_s": cpu_s,
        "sim_s_per_cpu_s": sim_s / cpu_s,
        "frames_rendered": frames,
        "frames_per_s": frames / flown_s,
        "stage_s": dict(timer.seconds),
        "stage_share": {k: v / flown_s for k, v in timer.seconds.items()},
    }


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """OpenCV on one thread, as an evaluation's workers run it (`evaluation.runner`), so the
    trial's CPU time is one core's."""
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


def _warm_up(backend: str, config: MissionConfig) -> None:
    """What the trial builds, built once untimed: the first build's imports and caches are
    not a trial's set-up (an evaluation of many trials pays them once)."""
    from cfvision.flights.simulated import config_for_sim, sim_camera_for
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.sim.world.world import World

    scenario = Scenario()
    world = World(scenario, seed=SEED)
    calibration = sim_camera_for(world, scenario, SEED).renderer.calibration
    config = config_for_sim(config, scenario)
    VisionDetector(config, calibration, backend)
    FrameCoreAdapter(config, calibration, backend)


def run_sim_bench(quick: bool = False) -> dict[str, Any]:
    """{"sim": {"scenario", "seed", "mission_timeout_s", "rust": {...}, "python": {...}}}."""
    timeout = QUICK_MISSION_TIMEOUT_S if quick else MissionConfig().flight.mission_timeout_s
    sim: dict[str, Any] = {"scenario": "thesis", "seed": SEED, "mission_timeout_s": timeout}
    for backend in BACKENDS:
        sim[backend] = time_trial(backend, quick)
    # The Rust core with the renderer's numpy/OpenCV twin: the renderer's own speed-up, side
    # by side in one run (its frames differ from the Rust kernels' by float rounding, so its
    # flight may differ a little).
    sim[TWIN_RENDER] = time_trial("rust", quick, render_backend="python")
    return {"sim": sim}
