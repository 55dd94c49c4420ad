"""One flight, wired end to end: configuration, vehicle link, camera, vision, core, log.

`fly(FlightOptions)` is what `cfvision fly` runs. With no `uri` it starts the simulator
in-process on a free UDP port and flies it through cflib (`udp://127.0.0.1:PORT`) with the
simulator's camera pushing frames into the latest-frame slot; with a `uri` it flies that
Crazyflie with frames from `camera` (index, file or URL) on a capture thread. Either way the
mission is the same `MissionRunner`. The result is the `--json` object and a
summary.json in the log folder.

Every ending is a safe one: what the user can mend (a URI, a log folder in use or
unwritable) is refused before anything starts, leaving nothing behind; SIGINT, SIGTERM and
SIGHUP land, a second cuts the motors (`FlightSignals`); a log that stops writing lands too;
and the summary says how it ended (`ending`) and whether its log is whole (`log`).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.camera.capture import CaptureThread, VideoCaptureSource, open_source
from cfvision.camera.slot import Frame, FrameCounts, LatestFrameSlot
from cfvision.core import BACKENDS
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
from cfvision.frames import rotation_zyx, wrap_angle
from cfvision.link.base import Clock
from cfvision.link.cflib_link import SCHEMES, CflibLink, MonotonicClock
from cfvision.mission.build import FrameCoreAdapter, VisionDetector
from cfvision.mission.config import MissionConfig, load_config
from cfvision.mission.runner import INTERRUPTED_BY_USER, MissionResult, MissionRunner, Status
from cfvision.mission.states import FLYING, Mission, Outcome, State
from cfvision.vision.calibration import CalibrationError, CameraCalibration

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# How long to wait, after the mission ends in the simulator, for the vehicle to come to rest.
SETTLE_TIMEOUT_S = 5.0
SETTLE_POLL_S = 0.05
# Yaw rate of the true pose, by finite difference over this interval (for motion blur).
YAW_RATE_DT_S = 0.01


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
    scenario_obj: Any = None
    on_sim_start: Callable[[SimRig], None] | None = None  # e.g. to inject faults, read truth
    # SIGINT, SIGTERM and SIGHUP land (the main thread only; see FlightSignals), and what it
    # does is said through on_notice (one line each)
    handle_signals: bool = False
    on_notice: Callable[[str], None] | None = None


@dataclass
class SimRig:
    """The simulator and its camera, started; `target_xy_m` is the landing spot in W."""

    sim: Any
    camera: Any
    scenario: Any
    target_xy_m: tuple[float, float]
    calibration: CameraCalibration

    def stop(self) -> None:
        self.camera.stop()
        self.sim.stop()


def scene_for(scenario: Any) -> Any:
    """The renderer's scene for a scenario (its marker, stand and board)."""
    return scenario.scene()


def pose_source_for(world: Any) -> Callable[[float], tuple[F64, F64, F64, float]]:
    """t -> (R_W_B, p_W_B, v_W_B, yaw rate) from the world's pose history (ground truth)."""

    def pose(t_s: float) -> tuple[F64, F64, F64, float]:
        p = world.pose_at(t_s)
        before = world.pose_at(t_s - YAW_RATE_DT_S)
        yaw_rate = wrap_angle(p.yaw_rad - before.yaw_rad) / YAW_RATE_DT_S
        R = rotation_zyx(p.yaw_rad, p.pitch_rad, p.roll_rad)
        return R, np.array(p.position_m), np.array(p.velocity_mps), yaw_rate

    return pose


def sim_camera_for(world: Any, scenario: Any, seed: int) -> Any:
    """The simulated on-board camera of `scenario`, looking at `world`'s vehicle."""
    from cfvision.sim.camera import SimCamera
    from cfvision.sim.render import Renderer

    cam_cfg = scenario.camera
    renderer = Renderer(cam_cfg.calibration(scenario.source_dir), scene_for(scenario), seed=seed)
    return SimCamera(cam_cfg, renderer, pose_source_for(world), faults=world.faults, seed=seed)


def target_for(scenario: Any, standoff_m: float) -> tuple[float, float]:
    """The landing spot in W: `standoff_m` in front of the marker face, on its axis."""
    yaw = math.radians(float(scenario.marker.yaw_deg))
    return standoff_m * math.cos(yaw), standoff_m * math.sin(yaw)


def config_for_sim(config: MissionConfig, scenario: Any) -> MissionConfig:
    """Marker settings from the simulated world where the file left them open."""
    m = scenario.marker
    chosen = {
        "dictionary": m.dictionary,
        "id": m.id,
        "length_m": m.size_m,
    }
    values = {k: v for k, v in chosen.items() if f"marker.{k}" not in config.explicit}
    if values:
        dictionary = values.get("dictionary")
        if dictionary is not None and not str(dictionary).upper().startswith("DICT_"):
            values["dictionary"] = "DICT_" + str(dictionary).upper()
        config = config.replace("marker", **values)
    return config


def load_calibration(config: MissionConfig) -> tuple[CameraCalibration | None, str]:
    """(calibration, problem): the configured file, or the thesis calibration."""
    path = config.camera.calibration_file
    if not path:
        return CameraCalibration.thesis_default(), ""
    try:
        return CameraCalibration.load(path), ""
    except CalibrationError as exc:
        return None, f"calibration: {exc}"
    except OSError as exc:
        return None, f"calibration: cannot read {path!r}: {exc.strerror}"


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    return value


class FlightInterrupt(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM, SIGHUP) asked the flight to end; str() says which. A
    KeyboardInterrupt, so whatever already treats Ctrl-C as "land now" treats it so."""


# The signals that end a flight: the same landing for each (a terminal closing sends SIGHUP, a
# service manager or `timeout` SIGTERM).
END_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)


def _signal_label(name: str) -> str:
    return "Ctrl-C" if name == "SIGINT" else name


def _interrupted_by(name: str) -> str:
    # SIGINT keeps the runner's own words for Ctrl-C
    return INTERRUPTED_BY_USER if name == "SIGINT" else f"interrupted by {name}"


class FlightSignals:
    """Ends a flight safely on SIGINT, SIGTERM or SIGHUP, and says what it does.

    Before take-off a signal raises FlightInterrupt at once (nothing flies: the preflight
    refuses, or setup stops). In flight the handler only counts: the interrupt is delivered at
    the start of the next tick (`deliver`, called from the feed's wait), never in the middle
    of a send or a state change. The first lands; the second cuts the motors (the vehicle
    drops); a third restores the default action and re-raises it, for a process stuck where no
    tick runs (the firmware's commander watchdog stops motors that get no setpoints). Once the
    mission is over, signals are noted and ignored so its summary is still written.

    SIGXFSZ is ignored meanwhile: a log outgrowing a file size limit must fail its write (the
    log writer handles that), not kill the process mid-flight."""

    def __init__(self, notice: Callable[[str], None] | None = None) -> None:
        self._notice = notice or (lambda msg: log.warning("%s", msg))
        self.mission: Mission | None = None
        self.received: list[str] = []  # signal names, in order
        self._delivered = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> FlightSignals:
        if threading.current_thread() is not threading.main_thread():
            return self  # signal handlers can only be set from the main thread
        for signum in END_SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)
        if hasattr(signal, "SIGXFSZ"):
            self._previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _say(self, msg: str) -> None:
        try:
            self._notice(msg)
        except Exception as exc:  # a hung-up terminal: the handler must not raise for it
            log.debug("notice: %s", exc)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        name = signal.Signals(signum).name
        label = _signal_label(name)
        self.received.append(name)
        n = len(self.received)
        m = self.mission
        if m is not None and m.finished:
            self._say(f"{label}: the flight is over; finishing its log")
            return
        if m is None or m.state is State.PREFLIGHT:
            if n == 1:
                self._say(f"{label}: stopping before take-off")
            raise FlightInterrupt(_interrupted_by(self.received[0]))
        if n == 1:
            doing = "already landing" if m.state is State.LAND else "landing"
            self._say(f"{label}: {doing}; press Ctrl-C again to cut the motors (it drops)")
        elif n == 2:
            self._say(f"{label} again: cutting the motors")
        else:
            self._say(f"{label} a third time: quitting now")
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def deliver(self) -> None:
        """Raises the next undelivered interrupt (at most two: land, then cut); called where
        the runner catches KeyboardInterrupt at the top of a tick."""
        m = self.mission
        pending = min(len(self.received), 2)
        if m is None or self._delivered >= pending or m.finished:
            return
        self._delivered += 1
        if self._delivered == 1 and m.state is State.LAND:
            return  # already landing: the first signal changes nothing
        again = " again" if self._delivered == 2 else ""
        raise FlightInterrupt(_interrupted_by(self.received[self._delivered - 1]) + again)


class _GuardedFeed:
    """The runner's frame feed, ending the flight from its wait (the first thing a tick does,
    inside the runner's KeyboardInterrupt handling, so never mid-send): FlightSignals'
    interrupts, and a flight log that stopped writing (a full disk, a file size limit: the
    vehicle lands rather than fly on unrecorded)."""

    def __init__(
        self, feed: LatestFrameSlot, signals: FlightSignals, flight_log: FlightLogWriter
    ) -> None:
        self._feed = feed
        self._signals = signals
        self._flight_log = flight_log
        self._log_fault_delivered = False

    def _check(self) -> None:
        self._signals.deliver()
        m = self._signals.mission
        error = self._flight_log.error
        if error and not self._log_fault_delivered and m is not None and m.state in FLYING:
            self._log_fault_delivered = True
            raise FlightInterrupt(f"flight log: {error}")

    def wait(self, timeout_s: float) -> Frame | None:
        self._check()
        t0 = time.monotonic()
        frame = self._feed.wait(timeout_s)
        if frame is None and self._feed.closed:
            # A camera that ended (unplugged, a file at its end) closes the slot, whose wait
            # then returns at once: keep the tick rate, not thousands of empty ticks a second,
            # while the mission lands for want of frames.
            time.sleep(max(0.0, timeout_s - (time.monotonic() - t0)))
        self._check()
        return frame

    def counts(self) -> FrameCounts:
        return self._feed.counts()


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
    source: VideoCaptureSource | None = None
    slot = LatestFrameSlot()
    clock: Clock
    calibration: CameraCalibration | None
    scenario: Any = None

    # Everything the user can get wrong is checked before the log folder is made or anything
    # starts: a bad argument leaves nothing behind.
    if options.uri is None:
        from cfvision.sim.scenario import Scenario

        if options.camera is not None:
            raise ValueError("camera: --camera needs --uri (the simulator has its own camera)")
        scenario = options.scenario_obj
        if scenario is None:
            scenario = Scenario.from_file(options.scenario) if options.scenario else Scenario()
    else:
        if not options.uri.startswith(SCHEMES):
            raise ValueError(f"--uri: expected radio://, usb:// or udp://..., got {options.uri!r}")
    log_dir, created = prepare_log_dir(options.log_dir)
    try:
        flight_log = FlightLogWriter(log_dir)
    except OSError as exc:
        _remove_new_log_dir(log_dir, created)
        raise LogDirError(f"--log-dir: cannot write {str(log_dir / CSV_NAME)!r}: {exc}") from exc

    link: CflibLink | None = None
    recorder: VideoRecorder | None = None
    runner: MissionRunner | None = None
    result: MissionResult | None = None
    landing: dict[str, float] | None = None
    truth: dict[str, Any] | None = None
    try:
        if scenario is not None:
            from cfvision.sim.simulator import Simulator

            sim = Simulator(scenario, seed=options.seed)
            camera = sim_camera_for(sim.world, scenario, options.seed)
            sim_cal = camera.renderer.calibration
            if "camera.calibration_file" in config.explicit:
                calibration, problem = load_calibration(config)
                if problem:
                    problems.append(problem)
            else:
                calibration = sim_cal
            config = config_for_sim(config, scenario)
            # The rig first, so that a signal during start-up still stops what started.
            rig = SimRig(
                sim, camera, scenario, target_for(scenario, config.approach.standoff_m), sim_cal
            )
            sim.start()
            clock = sim.clock
            uri = sim.uri
            if options.on_sim_start is not None:
                options.on_sim_start(rig)

            counter = itertools.count()

            def on_frame(image: U8, t_capture_s: float) -> None:
                # the camera's delivery thread: stamp arrival on the mission clock, hand over
                slot.put(Frame(image, t_capture_s, clock.now_s(), next(counter)))

            camera.start(on_frame, clock=sim.clock.now_s)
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
            frame_period_s = rig.camera.config.frame_period_s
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
            detector = VisionDetector(config, calibration, options.backend)
            core = FrameCoreAdapter(config, calibration, options.backend)
            if options.record:
                recorder = VideoRecorder(log_dir / VIDEO_NAME, 1.0 / frame_period_s)
        runner = MissionRunner(
            config,
            link,
            _GuardedFeed(slot, signals, flight_log),
            detector,
            core,
            clock,
            image_size=calibration.image_size if calibration is not None else None,
            flight_log=flight_log,
            recorder=recorder,
            on_status=options.on_status,
            preflight_problems=problems,
        )
        signals.mission = runner.mission
        try:
            result = runner.run()
        except KeyboardInterrupt:
            # A signal between the preflight's own handling and take-off: end it as the
            # runner ends a loop that stopped early (motors stopped, link closed).
            result = runner.finish()
        if rig is not None:
            landing = _settle_and_measure(rig, runner, result)
            truth = _sim_truth(rig)
    except BaseException:
        if runner is None:
            # Setup failed (a camera that does not open, a signal): nothing flew and the
            # error says why; the log folder is not left half-made.
            flight_log.close()
            _remove_new_log_dir(log_dir, created)
        raise
    finally:
        if rig is not None:
            rig.stop()
        if capture is not None:
            capture.stop()
        elif source is not None:
            source.release()
        slot.close()
        flight_log.close()
        if recorder is not None:
            recorder.close()
        if link is not None and runner is None:
            link.close()

    assert result is not None and link is not None
    took_off = any(tr["to"] == State.TAKEOFF.value for tr in result.transitions)
    ending = _ending(result, took_off)
    log_status = flight_log.status()
    summary = {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "uri": uri,
        "backend": options.backend,
        "sim": (
            {"scenario": rig.scenario.name, "seed": options.seed, "truth": truth}
            if rig is not None
            else None
        ),
        "duration_s": result.duration_s,
        "loop": result.loop,
        "frames": result.frames,
        "landing": landing if took_off else None,
        "log_dir": str(log_dir),
        # how it ended, in words the summary can speak of (fields added, none renamed)
        "ending": ending,
        "took_off": took_off,
        "landed": ending in ("landed", "landed_early"),
        "signals": list(signals.received),
        "log": {**log_status.as_dict(), "summary_written": False},
    }
    summary = _finite_or_none(summary)
    try:
        write_summary(
            log_dir,
            {
                **summary,
                "log": {**summary["log"], "summary_written": True},
                "transitions": result.transitions,
                "max_setpoint_gap_s": _finite_or_none(result.max_setpoint_gap_s),
                # what reached cflib, the sender's hold keep-alives included
                "link_max_setpoint_gap_s": link.max_setpoint_gap_s,
                "link_keepalives_sent": link.keepalives_sent,
                "log_rows": flight_log.rows_written,
                "log_error": flight_log.error,
                "config": _config_dict(config),
            },
        )
        summary["log"]["summary_written"] = True
    except OSError as exc:  # a full disk: the --json line (and one stderr line) must say it
        summary["log"]["complete"] = False
        summary["log"]["summary_error"] = f"{SUMMARY_NAME}: {type(exc).__name__}: {exc}"
    return {"json": summary, "result": result}


# How a flight ended, for the summary: "not_flown" (the preflight refused), "landed" (at the
# target after the approach), "landed_early" (an aborted flight that landed under control),
# "motors_stopped" (cut in the air: a second interrupt, a tumble, a loop that gave up),
# "crashed" (the vehicle's tilt or the simulator says so).


def _ending(result: MissionResult, took_off: bool) -> str:
    if not took_off:
        return "not_flown"
    if result.outcome is Outcome.CRASHED:
        return "crashed"
    # Every path that cuts the motors (the mission's stop, the runner's give-up) ends its
    # reason so.
    if result.reason.endswith("motors stopped"):
        return "motors_stopped"
    return "landed" if result.outcome is Outcome.LANDED else "landed_early"


def _sim_truth(rig: SimRig) -> dict[str, Any]:
    """The simulator's ground truth at the end: at rest on the ground? crashed? how hard the
    last touchdown was."""
    sim = rig.sim
    pose = sim.truth()
    touchdowns = list(sim.world.vehicle.touchdowns)
    last = touchdowns[-1] if touchdowns else None
    return {
        "on_ground": bool(pose.on_ground),
        "z_m": float(pose.z_m),
        "crashed": bool(sim.crashed),
        "crash_reason": sim.crash_reason or None,
        "touchdowns": len(touchdowns),
        "touchdown_vertical_mps": float(last.vertical_speed_mps) if last else None,
    }


def _remove_new_log_dir(log_dir: Path, created: bool) -> None:
    """Undoes a log folder this flight made, when the flight never started."""
    with contextlib.suppress(OSError):
        (log_dir / CSV_NAME).unlink(missing_ok=True)
        if created:
            log_dir.rmdir()


def _settle_and_measure(
    rig: SimRig, runner: MissionRunner, result: MissionResult
) -> dict[str, float] | None:
    """Waits for the simulated vehicle to rest, then reads where it landed; a crash in the
    simulator's judgement overrides the mission's outcome."""
    sim = rig.sim
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    while time.monotonic() < deadline:
        truth = sim.truth()
        if truth.on_ground and math.hypot(truth.vx_mps, truth.vy_mps) < 1e-3:
            break
        time.sleep(SETTLE_POLL_S)
    if sim.crashed:
        reason = f"{sim.crash_reason or 'crashed'} (mission: {result.reason})"
        runner.mission.mark_crashed(reason)
        result.outcome, result.reason = Outcome.CRASHED, reason
    err = sim.landing_error(*rig.target_xy_m)
    if err is None:
        return None
    return {
        "x_m": float(err.dx_m),
        "y_m": float(err.dy_m),
        "error_m": float(err.distance_m),
        "yaw_error_deg": math.degrees(float(err.yaw_rel_rad)),
    }


def _config_dict(config: MissionConfig) -> dict[str, Any]:
    import dataclasses

    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.name == "explicit":
            out[f.name] = sorted(value)
        elif dataclasses.is_dataclass(value):
            out[f.name] = dataclasses.asdict(value)  # type: ignore[arg-type]
        else:
            out[f.name] = dict(value)
    return out
