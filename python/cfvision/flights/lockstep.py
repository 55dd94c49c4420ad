"""A mission flown in lockstep with the simulator: the `cfvision fly` mission code, stepped by
its own loop, no sockets and no wall clock (`sim.drivers.lockstep` has the link, feed and clock).

The world, camera, detector and core are built exactly as the real-time simulator flight
builds them (`flights.simulated`, `mission.build`); only the link, the feed and the clock are
the lockstep ones. Deterministic for a seed with `charge_processing=False`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cfvision.core import BACKENDS
from cfvision.flightlog.mcap_log import MCAP_NAME, McapSink, parse_log_formats
from cfvision.flightlog.writer import FlightLogWriter, write_summary
from cfvision.flights.route_truth import route_summary, spot_in_world
from cfvision.flights.simulated import (
    capture_stamp_latency_s,
    config_for_sim,
    judge_crash,
    landing_truth,
    mission_calibration,
    sim_camera_for,
    sim_truth,
    target_for,
)
from cfvision.flights.summary import flight_summary, summary_file
from cfvision.mission.build import FrameCoreAdapter, VisionDetector, config_for_lens
from cfvision.mission.config import MissionConfig
from cfvision.mission.recharge import RechargeLoop
from cfvision.mission.route import Leg, Route, configure, landing_offset, legs_for
from cfvision.mission.runner import MissionResult, MissionRunner
from cfvision.mission.sinks import joined_frames, joined_ticks
from cfvision.mission.states import Outcome
from cfvision.sim.drivers.lockstep import LOCKSTEP_URI, LockstepClock, LockstepFeed, LockstepLink
from cfvision.sim.physics.vehicle import TruePose
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import LandingError, World

# After the mission ends, the world runs on (motors stopping, the vehicle settling) for at most
# this long, in steps of SETTLE_STEP_S, until the vehicle rests on the ground.
SETTLE_MAX_S = 5.0
SETTLE_STEP_S = 0.05
REST_SPEED_MPS = 1e-3


@dataclass
class LockstepFlight:
    """One mission flown in lockstep, with the simulator's ground truth."""

    result: MissionResult
    world: World  # settled after the mission
    target_xy_m: tuple[float, float]  # the landing spot in W (where the stand was at touchdown)
    landing: LandingError | None  # None if the vehicle never touched down
    touchdown_t_s: float  # simulated time of the last touchdown (NaN: none)
    wall_s: float  # wall time of the whole flight
    charged_s: float  # processing time charged to simulated time
    log_dir: Path | None
    config: MissionConfig  # the configuration flown (marker from the scenario)
    summary: dict[str, Any]  # what `cfvision fly --json` says of a flight, for this one

    @property
    def crashed(self) -> bool:
        return bool(self.world.crashed) or self.result.outcome is Outcome.CRASHED


def fly_lockstep(
    scenario: Scenario,
    config: MissionConfig,
    *,
    seed: int = 0,
    backend: str = "rust",
    render_backend: str = "rust",
    rate_limit_hz: float | None = None,
    charge_processing: bool = True,
    fixed_processing_s: float = 0.0,
    log_dir: str | Path | None = None,
    view_save: str | Path | None = None,
    log_formats: tuple[str, ...] = ("csv",),
    cycles: int = 1,
    route: Route | None = None,
) -> LockstepFlight:
    """Flies `config` in the world of `scenario` with the mission code of `cfvision fly`, in
    lockstep; with `log_dir`, writes its flight.csv and summary.json there; with `view_save`,
    the Rerun view of it (`cfvision fly --view-save`) to that .rrd. `log_formats` are
    `cfvision fly --log-format`'s: "mcap" writes flight.mcap in `log_dir` (every row and
    frame: a lockstep flight waits for its writer rather than drop), "csv" flight.csv.
    `render_backend` draws the camera's frames (the simulator's side, apart from the
    mission's `backend`): the Rust kernels or their numpy/OpenCV twin."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected 'rust' or 'python', got {backend!r}")
    if render_backend not in BACKENDS:
        raise ValueError(f"render_backend: expected 'rust' or 'python', got {render_backend!r}")
    wall0 = time.perf_counter()
    world = World(scenario, seed=seed)
    camera = sim_camera_for(world, scenario, seed, render_backend)
    # The renderer keeps the true lens; the mission is told the calibration with its errors
    # (or the config's own file).
    calibration, calibration_error = mission_calibration(
        config, scenario, camera.renderer.calibration, seed
    )
    config = config_for_lens(config_for_sim(config, scenario), calibration)
    target = target_for(scenario, config.approach.standoff_m)
    legs: tuple[Leg, ...] = ()
    if route is not None and cycles > 1:
        # each recharge cycle starts the mission afresh, without the route's legs
        raise ValueError("cycles: a route is flown once; give one or the other")
    if route is not None:
        config = configure(route, config)
        legs = legs_for(route, config)
        target = spot_in_world(scenario, legs[-1].marker_id, *landing_offset(route, config))[:2]
    clock = LockstepClock(charge_processing, fixed_processing_s)
    link = LockstepLink(world, clock, world.params, stale_s=config.safety.link_stale_s)
    faults = world.faults

    def link_faults(t_s: float) -> tuple[bool, bool]:
        return (
            faults.active("link_drop", t_s) is not None,
            faults.active("link_silent", t_s) is not None,
        )

    feed = LockstepFeed(
        world,
        camera,
        link,
        clock,
        log_period_s=config.link.log_period_ms / 1000.0,
        rate_limit_hz=rate_limit_hz,
        link_faults=link_faults,
        stamp_latency_s=capture_stamp_latency_s(scenario, config),
    )
    detector = VisionDetector(config, calibration, backend)
    core = FrameCoreAdapter(config, calibration, backend)
    truths: dict[int, TruePose] = {}

    def on_leg(leg: Leg) -> None:
        core.retarget(leg)
        detector.retarget(leg)

    def on_waypoint(entry: dict[str, Any]) -> None:
        truths[int(entry["leg"])] = world.truth()

    if legs:
        on_leg(legs[0])
    log_path = None if log_dir is None else Path(log_dir)
    formats = parse_log_formats(",".join(log_formats))
    flight_log = None
    mcap = None
    if log_path is not None:
        if "csv" in formats:
            flight_log = FlightLogWriter(log_path)
        if "mcap" in formats:
            log_path.mkdir(parents=True, exist_ok=True)
            mcap = McapSink(log_path / MCAP_NAME, block=True)
    view = None
    if view_save is not None:
        from cfvision.view.live import open_flight_view

        view = open_flight_view(config, calibration, serve=False, save=Path(view_save), block=True)
    clock.hold(world.t_s)  # building the pipeline is not charged to the flight
    runner = MissionRunner(
        config,
        link,
        feed,
        detector,
        core,
        clock,
        image_size=calibration.image_size,
        flight_log=joined_ticks(flight_log, view, mcap),
        recorder=joined_frames(view, mcap),
        legs=legs,
        on_leg=on_leg if legs else None,
        on_waypoint=on_waypoint if legs else None,
    )

    def judge() -> dict[str, Any]:
        return landing_truth(world, target)

    try:
        looped = RechargeLoop(runner, cycles, judge=judge) if cycles > 1 else runner
        result = looped.run()
    finally:
        if flight_log is not None:
            flight_log.close()
        if view is not None:
            view.close()
        if mcap is not None:
            mcap.close()
    _settle(world)
    if result.outcome is not Outcome.CRASHED:  # the mission's own crash keeps its reason
        judge_crash(world, runner, result)
    landing = world.landing_error(*target)
    touchdown = world.touchdown
    wall_s = time.perf_counter() - wall0
    sim: dict[str, Any] = {
        "scenario": scenario.name,
        "seed": seed,
        "lockstep": True,
        "truth": sim_truth(world),
    }
    if scenario.camera.calibration_error.active and calibration_error is not None:
        sim["calibration_error"] = calibration_error.as_dict()  # what the mission was told
    summary = flight_summary(
        result,
        uri=LOCKSTEP_URI,
        backend=backend,
        sim=sim,
        landing=landing,
        log_dir=log_path,
        log=None if flight_log is None else flight_log.status().as_dict(),
    )
    if route is not None:
        summary["route"] = route_summary(
            scenario,
            legs,
            result.route,
            truths,
            world.truth() if landing is not None else None,
            landing_offset(route, config)[0],
            result.outcome is Outcome.LANDED,
        )
    if view is not None:
        summary["view"] = view.status()
    if mcap is not None:
        summary["mcap"] = mcap.status()
    if log_path is not None:
        write_summary(log_path, summary_file(summary, result, config, flight_log=flight_log))
        summary["log"]["summary_written"] = True
    return LockstepFlight(
        result=result,
        world=world,
        target_xy_m=world.landing_spot(*target),
        landing=landing,
        touchdown_t_s=math.nan if touchdown is None else float(touchdown.t_s),
        wall_s=wall_s,
        charged_s=clock.charged_s,
        log_dir=log_path,
        config=config,
        summary=summary,
    )


def _settle(world: World) -> None:
    """Lets the world run on until the vehicle rests on the ground (or SETTLE_MAX_S)."""
    t_end = world.t_s + SETTLE_MAX_S
    while world.t_s < t_end:
        truth = world.truth()
        if truth.on_ground and math.hypot(truth.vx_mps, truth.vy_mps) < REST_SPEED_MPS:
            return
        world.advance_to(world.t_s + SETTLE_STEP_S)
