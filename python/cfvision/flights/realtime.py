"""One flight, wired end to end: configuration, vehicle link, camera, vision, core, log.

`fly(FlightOptions)` is what `cfvision fly` runs. With no `uri` it starts the simulator in a
process of its own (`flights.sim_process`) on a free UDP port and flies it through cflib
(`udp://127.0.0.1:PORT`), its camera's frames coming over a shared-memory video ring as a
receiver's would; with a `uri` it flies that Crazyflie with frames from `camera` (index, file,
URL or the AI-deck's `aideck://HOST`). `sim_camera` "aideck-raw" / "aideck-jpeg" has the
simulator's process serve its camera as an AI-deck WiFi stream on loopback instead, read back
through `camera.aideck` as a deck's frames would come. Either way a capture thread puts the
frames into the latest-frame slot and the
mission is the same `MissionRunner`. The result is the `--json` object and a
summary.json in the log folder.

Every ending is a safe one: what the user can mend (a URI, a log folder in use or
unwritable) is refused before anything starts, leaving nothing behind; SIGINT, SIGTERM and
SIGHUP land, a second cuts the motors (`FlightSignals`); a log that stops writing lands too;
and the summary says how it ended (`ending`) and whether its log is whole (`log`).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.camera.aideck import AideckSource
from cfvision.camera.capture import CaptureThread, FrameSource, StreamSource, open_source
from cfvision.camera.ring import RingSource
from cfvision.camera.slot import LatestFrameSlot
from cfvision.core import BACKENDS
from cfvision.flightlog.mcap_log import (
    MCAP_NAME,
    McapSink,
    McapUnavailableError,
    parse_log_formats,
    require_mcap,
)
from cfvision.flightlog.writer import (
    CSV_NAME,
    SUMMARY_NAME,
    VIDEO_NAME,
    FlightLogWriter,
    LogDirError,
    VideoRecorder,
    prepare_log_dir,
    write_summary,
)
from cfvision.flights.route_truth import route_summary, spot_in_world
from cfvision.flights.signals import FlightSignals, GuardedFeed
from cfvision.flights.sim_process import InProcessSim, SimProcess, SimProcessGoneError
from cfvision.flights.simulated import (
    capture_stamp_latency_s,
    config_for_sim,
    judge_crash,
    mission_calibration,
    target_for,
)
from cfvision.flights.summary import finite_or_none, flight_summary, summary_file
from cfvision.link.base import Clock
from cfvision.link.cflib_link import SCHEMES, CflibLink, MonotonicClock
from cfvision.mission.build import FrameCoreAdapter, VisionDetector, config_for_lens
from cfvision.mission.config import MissionConfig, load_config
from cfvision.mission.recharge import RechargeLoop
from cfvision.mission.route import Leg, Route, configure, landing_offset, legs_for
from cfvision.mission.runner import INTERRUPTED_BY_USER, MissionResult, MissionRunner, Status
from cfvision.mission.sinks import joined_frames, joined_ticks
from cfvision.mission.states import Mission, Outcome
from cfvision.sim.camera.camera import SimCameraConfig
from cfvision.sim.physics.vehicle import TruePose
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import LandingError
from cfvision.vision.calibration import CalibrationError, CameraCalibration

if TYPE_CHECKING:
    from cfvision.view.live import ViewSink

U8 = npt.NDArray[np.uint8]

# How long to wait, after the mission ends in the simulator, for the vehicle to come to rest.
SETTLE_TIMEOUT_S = 5.0
SETTLE_POLL_S = 0.05
# `sim_camera`: how the simulator's frames reach the mission.
SIM_CAMERAS = ("direct", "aideck-raw", "aideck-jpeg")
# How long the simulated deck waits for the flight's stream client to connect.
AIDECK_CONNECT_S = 5.0


@dataclass
class FlightOptions:
    uri: str | None = None
    camera: str | None = None
    scenario: Path | None = None
    seed: int = 0
    config_path: Path | None = None
    backend: str = "rust"
    log_dir: Path | None = None
    record: bool = False
    on_status: Callable[[Status], None] | None = None
    # for tests and tools: a ready configuration / scenario instead of files
    config: MissionConfig | None = None
    scenario_obj: Scenario | None = None
    on_sim_start: Callable[[SimRig], None] | None = None  # e.g. to inject faults, read truth
    # SIGINT, SIGTERM and SIGHUP land (the main thread only; see FlightSignals), and what it
    # does is said through on_notice (one line each)
    handle_signals: bool = False
    on_notice: Callable[[str], None] | None = None
    # the Rerun view (`cfvision.view`): served live for a viewer, and/or saved to an .rrd
    view_serve: bool = False
    view_save: Path | None = None
    # the log's formats (`flightlog.mcap_log.LOG_FORMATS`); flight.csv is written always (the
    # flight lands when it stops writing), "mcap" adds flight.mcap for Foxglove
    log_formats: tuple[str, ...] = ("csv",)
    # a route over a marker map (`cfvision fly --mission`, mission.route); None: the target
    route: Route | None = None
    # `cfvision fly --cycles N`: N missions, charging on the pad between (mission.recharge)
    cycles: int = 1
    # the simulator's frames: over the shared-memory ring ("direct") or a loopback AI-deck
    # stream its process serves, raw Bayer or JPEG (`cfvision fly --sim-camera`)
    sim_camera: str = "direct"
    # `cfvision fly --sim-in-process`: the simulator in this process (sim_process.InProcessSim)
    sim_in_process: bool = False


def _cycled(
    runner: MissionRunner, cycles: int, signals: FlightSignals, rig: SimRig | None
) -> MissionResult:
    """`--cycles`: the missions one after another on the runner's link, with charging."""

    def on_new_mission(mission: Mission) -> None:
        signals.mission = mission  # a signal in flight lands this cycle's mission

    def stop_requested() -> str:
        # while it waits landed the signals are only noted (FlightSignals.waiting)
        return INTERRUPTED_BY_USER if signals.received else ""

    def on_wait(waiting: bool) -> None:
        signals.waiting = waiting

    judge = None
    if rig is not None:
        sim, target = rig.sim, rig.target_xy_m

        def judge() -> dict[str, Any]:
            return sim.landing_truth(target)

    runner.on_new_mission = on_new_mission
    looped = RechargeLoop(
        runner, cycles, stop_requested=stop_requested, judge=judge, on_wait=on_wait
    )
    return looped.run()


@dataclass
class SimRig:
    """The simulator's process (its camera in it), started; `target_xy_m` is the landing spot
    in the marker stand's home frame (W until it moves: the landing is graded where it was at
    touchdown); `calibration` the lens the camera renders through."""

    sim: SimProcess
    scenario: Scenario
    target_xy_m: tuple[float, float]
    calibration: CameraCalibration

    @property
    def camera_config(self) -> SimCameraConfig:
        return self.scenario.camera

    def stop(self) -> None:
        self.sim.close()


def load_calibration(config: MissionConfig) -> tuple[CameraCalibration | None, str]:
    """(calibration, problem): the configured file, or the default (`CameraCalibration.default`)."""
    path = config.camera.calibration_file
    if not path:
        return CameraCalibration.default(), ""
    try:
        return CameraCalibration.from_name_or_file(path), ""
    except CalibrationError as exc:
        return None, f"calibration: {exc}"
    except OSError as exc:
        return None, f"calibration: cannot read {path!r}: {exc.strerror}"


def fly(options: FlightOptions) -> dict[str, Any]:
    """Flies one mission; returns {"json": the --json object, "result": MissionResult}.

    Raises ValueError (LogDirError for the log folder) for what the user can mend, before
    anything flies; FlightInterrupt for a signal before take-off. Every other way it ends
    (a refused preflight included) is a result."""
    config = options.config or load_config(options.config_path)
    if options.backend not in BACKENDS:
        raise ValueError(f"backend: expected 'rust' or 'python', got {options.backend!r}")
    signals = FlightSignals(options.on_notice)
    with contextlib.ExitStack() as stack:
        if options.handle_signals:
            stack.enter_context(signals)
        return _fly(options, config, signals)
    raise AssertionError("unreachable")  # for mypy: ExitStack may swallow


def _fly(options: FlightOptions, config: MissionConfig, signals: FlightSignals) -> dict[str, Any]:
    problems: list[str] = []
    rig: SimRig | None = None
    capture: CaptureThread | None = None
    source: FrameSource | None = None
    ring_source: RingSource | None = None
    slot = LatestFrameSlot()
    clock: Clock
    calibration: CameraCalibration | None
    scenario: Scenario | None = None

    # Everything the user can get wrong is checked before the log folder is made or anything
    # starts: a bad argument leaves nothing behind.
    if options.sim_camera not in SIM_CAMERAS:
        raise ValueError(
            f"--sim-camera: expected one of {', '.join(SIM_CAMERAS)}, got {options.sim_camera!r}"
        )
    if options.uri is None:
        if options.camera is not None:
            raise ValueError("camera: --camera needs --uri (the simulator has its own camera)")
        scenario = options.scenario_obj
        if scenario is None:
            scenario = Scenario.from_file(options.scenario) if options.scenario else Scenario()
    else:
        if not options.uri.startswith(SCHEMES):
            raise ValueError(f"--uri: expected radio://, usb:// or udp://..., got {options.uri!r}")
        if options.sim_camera != "direct":
            raise ValueError("--sim-camera: only for the simulator (leave out --uri)")
    formats = parse_log_formats(",".join(options.log_formats))
    if "mcap" in formats:
        try:
            require_mcap("--log-format")
        except McapUnavailableError as exc:
            raise ValueError(str(exc)) from None
    link: CflibLink | None = None
    recorder: VideoRecorder | None = None
    view: ViewSink | None = None
    mcap: McapSink | None = None
    runner: MissionRunner | None = None
    result: MissionResult | None = None
    landing: LandingError | None = None
    truth: dict[str, Any] | None = None
    legs: tuple[Leg, ...] = ()
    truths: dict[int, TruePose] = {}
    if options.route is not None and options.cycles > 1:
        # each recharge cycle starts the mission afresh, without the route's legs
        raise ValueError("--cycles: a route (--mission) is flown once; give one or the other")
    if options.route is not None:
        # checked before the log folder is made (a bad route leaves nothing behind); the
        # simulator's marker settings first, as they would be below
        if scenario is not None:
            config = config_for_sim(config, scenario)
        config = configure(options.route, config)
        legs = legs_for(options.route, config)
    log_dir, created = prepare_log_dir(options.log_dir)
    try:
        flight_log = FlightLogWriter(log_dir)
    except OSError as exc:
        _remove_new_log_dir(log_dir, created)
        raise LogDirError(f"--log-dir: cannot write {str(log_dir / CSV_NAME)!r}: {exc}") from exc
    except BaseException:
        # A signal while the log is being opened (after flight.csv exists, before the flight's
        # own clean-up below is in force) must not leave the folder behind either.
        _remove_new_log_dir(log_dir, created)
        raise
    try:
        if "mcap" in formats:
            mcap = McapSink(log_dir / MCAP_NAME)
        if scenario is not None:
            # the lens the child's renderer draws through (flights.simulated.sim_camera_for)
            sim_cal = scenario.camera.calibration(scenario.source_dir)
            try:
                # the renderer keeps the true lens
                calibration, _ = mission_calibration(config, scenario, sim_cal, options.seed)
            except CalibrationError as exc:
                calibration = None
                problems.append(f"calibration: {exc}")
            config = config_for_sim(config, scenario)
            stamp_latency_s = capture_stamp_latency_s(scenario, config)
            # The rig first, so that a signal during start-up still stops what started.
            spot = target_for(scenario, config.approach.standoff_m)
            if options.route is not None:
                forward_m, lateral_m = landing_offset(options.route, config)
                spot = spot_in_world(scenario, legs[-1].marker_id, forward_m, lateral_m)[:2]
            kind = InProcessSim if options.sim_in_process else SimProcess
            aideck = None if options.sim_camera == "direct" else options.sim_camera
            sim = kind(scenario, seed=options.seed, aideck_format=aideck)
            rig = SimRig(sim, scenario, spot, sim_cal)
            sim.start()
            clock = sim.clock
            uri = sim.uri
            if options.on_sim_start is not None:
                options.on_sim_start(rig)
            if options.sim_camera == "direct":
                # The frames as a receiver hands them over: stamped on arrival, on the mission
                # clock; captured at their exposure (the simulator knows it), or, with
                # `frame_timestamps = "receiver"`, at arrival less the assumed latency.
                ring_source = sim.video_source()
                capture = CaptureThread(
                    ring_source,
                    slot,
                    clock,
                    stamp_latency_s or 0.0,
                    source_stamps=stamp_latency_s is None,
                ).start()
            else:
                # the deck's header has no time: stamped as a real camera's frames are
                assert sim.aideck_url is not None
                source = AideckSource(sim.aideck_url)
                capture = CaptureThread(source, slot, clock, config.camera.video_latency_s).start()
        else:
            assert options.uri is not None
            uri = options.uri
            clock = MonotonicClock()
            calibration, problem = load_calibration(config)
            if problem:
                problems.append(problem)
            # OpenCV logs its failed backends as several WARN lines; the ValueError says it.
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
            source = open_source(options.camera if options.camera is not None else "0")
            capture = CaptureThread(source, slot, clock, config.camera.video_latency_s).start()

        # The recording plays at the camera's own rate (a device that does not say: 30 fps).
        if rig is not None:
            frame_period_s = rig.camera_config.frame_period_s
        else:
            assert source is not None
            frame_period_s = source.frame_period_s() or 1.0 / 30.0
        link = CflibLink(
            uri,
            clock=clock,
            log_period_ms=config.link.log_period_ms,
            stale_s=config.safety.link_stale_s,
        )
        detector: Any = None
        core: Any = None
        if calibration is not None:
            config = config_for_lens(config, calibration)
            if options.route is not None:  # the landing leg's stand-off follows the lens
                legs = legs_for(options.route, config)
            detector = VisionDetector(config, calibration, options.backend)
            core = FrameCoreAdapter(config, calibration, options.backend)
            if options.record:
                recorder = VideoRecorder(log_dir / VIDEO_NAME, 1.0 / frame_period_s)
        if options.view_serve or options.view_save is not None:
            view = _open_view(options, config, calibration, log_dir)

        def on_leg(leg: Leg) -> None:
            core.retarget(leg)
            detector.retarget(leg)

        def on_waypoint(entry: dict[str, Any]) -> None:
            if rig is not None:
                with contextlib.suppress(SimProcessGoneError):
                    truths[int(entry["leg"])] = rig.sim.truth()

        if legs and core is not None:
            on_leg(legs[0])
        runner = MissionRunner(
            config,
            link,
            GuardedFeed(slot, signals, flight_log),
            detector,
            core,
            clock,
            image_size=calibration.image_size if calibration is not None else None,
            flight_log=joined_ticks(flight_log, view, mcap),
            recorder=joined_frames(recorder, view, mcap),
            on_status=options.on_status,
            preflight_problems=problems,
            legs=legs,
            on_leg=on_leg if legs else None,
            on_waypoint=on_waypoint if legs else None,
        )
        signals.mission = runner.mission
        try:
            if options.cycles > 1:
                result = _cycled(runner, options.cycles, signals, rig)
            else:
                result = runner.run()
        except KeyboardInterrupt:
            # A signal between the preflight's own handling and take-off: end it as the
            # runner ends a loop that stopped early (motors stopped, link closed).
            result = runner.finish()
        if rig is not None:
            try:
                landing = _settle_and_measure(rig, runner, result)
                truth = rig.sim.sim_truth()
            except SimProcessGoneError as exc:  # its fault path flew: the summary says so
                truth = {"error": str(exc)}
    except BaseException:
        if runner is None:
            # Setup failed (a camera that does not open, a signal): nothing flew and the
            # error says why; the log folder is not left half-made.
            flight_log.close()
            if mcap is not None:
                mcap.close()
                with contextlib.suppress(OSError):
                    (log_dir / MCAP_NAME).unlink(missing_ok=True)
            _remove_new_log_dir(log_dir, created)
        raise
    finally:
        # the capture first: a stream client stopped before its simulated deck sees no drop
        if ring_source is not None:
            ring_source.interrupt()
        if capture is not None:
            capture.stop()
        if source is not None:
            source.release()
        if rig is not None:
            rig.stop()
        slot.close()
        flight_log.close()
        if recorder is not None:
            recorder.close()
        if view is not None:
            view.close()
        if mcap is not None:
            mcap.close()
        if link is not None and runner is None:
            link.close()

    assert result is not None and link is not None
    summary = flight_summary(
        result,
        uri=uri,
        backend=options.backend,
        sim=(
            {
                "scenario": rig.scenario.name,
                "seed": options.seed,
                "truth": truth,
                **_process_figures(rig, ring_source),
            }
            if rig is not None
            else None
        ),
        landing=landing,
        log_dir=log_dir,
        log=flight_log.status().as_dict(),
        signals=signals.received,
    )
    if options.route is not None:
        summary["route"] = route_summary(
            rig.scenario if rig is not None else None,
            legs,
            result.route,
            truths,
            rig.sim.truth() if rig is not None and landing is not None else None,
            landing_offset(options.route, config)[0],
            result.outcome is Outcome.LANDED,
        )
    if isinstance(source, StreamSource):
        stream = summary["camera_stream"] = _camera_stream(source, rig)
        if stream.get("ended") and str(summary["reason"]).startswith("camera: no frame"):
            # the mission saw frames stop; the stream knows why
            summary["reason"] = f"{summary['reason']} ({stream['source']}: {stream['ended']})"
    if view is not None:
        summary["view"] = view.status()
    if mcap is not None:
        summary["mcap"] = mcap.status()
    try:
        write_summary(
            log_dir, summary_file(summary, result, config, flight_log=flight_log, link=link)
        )
        summary["log"]["summary_written"] = True
    except OSError as exc:  # a full disk: the --json line (and one stderr line) must say it
        summary["log"]["complete"] = False
        summary["log"]["summary_error"] = f"{SUMMARY_NAME}: {type(exc).__name__}: {exc}"
    return {"json": summary, "result": result}


def _open_view(
    options: FlightOptions,
    config: MissionConfig,
    calibration: CameraCalibration | None,
    log_dir: Path,
) -> ViewSink:
    """The flight's Rerun view; its address is said through on_notice when it is served."""
    from cfvision.view.live import open_flight_view

    view = open_flight_view(
        config, calibration, serve=options.view_serve, save=options.view_save, name=log_dir.name
    )
    if view.recording.uri is not None and options.on_notice is not None:
        options.on_notice(f"view: open it with `rerun {view.recording.uri}`")
    return view


def _camera_stream(source: StreamSource, rig: SimRig | None) -> dict[str, Any]:
    """The summary's `camera_stream`: what the stream delivered, and (simulated) what the
    simulator's deck sent and its camera rendered."""
    out = dict(source.stream_stats())
    if rig is not None:
        report = rig.sim.report
        if report.get("aideck") is not None:
            # the renderer's own counts: exposures it missed on a busy machine are gaps too
            out["sim_server"] = {**report["aideck"], "camera": report.get("camera")}
    clean: dict[str, Any] = finite_or_none(out)
    return clean


def _remove_new_log_dir(log_dir: Path, created: bool) -> None:
    """Undoes a log folder this flight made, when the flight never started."""
    with contextlib.suppress(OSError):
        (log_dir / CSV_NAME).unlink(missing_ok=True)
        if created:
            log_dir.rmdir()


def _settle_and_measure(
    rig: SimRig, runner: MissionRunner, result: MissionResult
) -> LandingError | None:
    """Waits for the simulated vehicle to rest, then reads where it landed; a crash in the
    simulator's judgement overrides the mission's outcome."""
    sim = rig.sim
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    while time.monotonic() < deadline:
        truth = sim.truth()
        if truth.on_ground and math.hypot(truth.vx_mps, truth.vy_mps) < 1e-3:
            break
        time.sleep(SETTLE_POLL_S)
    judge_crash(sim, runner, result)
    return sim.landing_error(*rig.target_xy_m)


def _process_figures(rig: SimRig, source: RingSource | None) -> dict[str, Any]:
    """The simulator's process and the video ring between it and the mission: the frames its
    camera rendered and wrote, those the ring lost before the mission's receiver read them."""
    report = rig.sim.report
    ring = source.counts() if source is not None else None
    return {
        "process": {
            "pid": rig.sim.pid,
            "exit_code": rig.sim.exit_code,
            "camera": report.get("camera"),
            "slowdown_s": report.get("slowdown_s"),
            "error": report.get("error") or rig.sim.stop_error or None,
        },
        "transport": {
            "slots": rig.sim.ring.slots,
            "written": ring.written if ring is not None else None,
            "read": ring.read if ring is not None else None,
            "dropped": ring.dropped if ring is not None else None,
        },
    }
