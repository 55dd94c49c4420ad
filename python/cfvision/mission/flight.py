"""One flight, wired end to end: configuration, vehicle link, camera, vision, core, log.

`fly(FlightOptions)` is what `cfvision fly` runs. With no `uri` it starts the simulator
in-process on a free UDP port and flies it through cflib (`udp://127.0.0.1:PORT`) with the
simulator's camera pushing frames into the latest-frame slot; with a `uri` it flies that
Crazyflie with frames from `camera` (index, file or URL) on a capture thread. Either way the
mission is the same `MissionRunner`. The result is the `--json` object (issue 4 item 7) and a
summary.json in the log folder.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.camera.capture import CaptureThread, open_source
from cfvision.camera.slot import Frame, LatestFrameSlot
from cfvision.core import BACKENDS
from cfvision.flightlog.writer import (
    VIDEO_NAME,
    FlightLogWriter,
    VideoRecorder,
    new_log_dir,
    write_summary,
)
from cfvision.frames import rotation_zyx, wrap_angle
from cfvision.link.base import Clock
from cfvision.link.cflib_link import CflibLink, MonotonicClock
from cfvision.mission.build import FrameCoreAdapter, VisionDetector
from cfvision.mission.config import MissionConfig, load_config
from cfvision.mission.runner import MissionResult, MissionRunner, Status
from cfvision.mission.states import Outcome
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


def fly(options: FlightOptions) -> dict[str, Any]:
    """Flies one mission; returns {"json": the --json object, "result": MissionResult}."""
    config = options.config or load_config(options.config_path)
    if options.backend not in BACKENDS:
        raise ValueError(f"backend: expected 'rust' or 'python', got {options.backend!r}")
    log_dir = Path(options.log_dir) if options.log_dir else new_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    problems: list[str] = []
    rig: SimRig | None = None
    capture: CaptureThread | None = None
    slot = LatestFrameSlot()
    clock: Clock
    calibration: CameraCalibration | None

    if options.uri is None:
        from cfvision.sim.scenario import Scenario
        from cfvision.sim.simulator import Simulator

        if options.camera is not None:
            raise ValueError("camera: --camera needs --uri (the simulator has its own camera)")
        scenario = options.scenario_obj
        if scenario is None:
            scenario = Scenario.from_file(options.scenario) if options.scenario else Scenario()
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
        sim.start()
        clock = sim.clock
        rig = SimRig(
            sim, camera, scenario, target_for(scenario, config.approach.standoff_m), sim_cal
        )
        uri = sim.uri
        if options.on_sim_start is not None:
            options.on_sim_start(rig)

        counter = itertools.count()

        def on_frame(image: U8, t_capture_s: float) -> None:
            # the camera's delivery thread: stamp arrival on the mission clock and hand over
            slot.put(Frame(image, t_capture_s, clock.now_s(), next(counter)))

        camera.start(on_frame, clock=sim.clock.now_s)
    else:
        uri = options.uri
        clock = MonotonicClock()
        calibration, problem = load_calibration(config)
        if problem:
            problems.append(problem)
        source = open_source(options.camera if options.camera is not None else "0")
        capture = CaptureThread(source, slot, clock, config.camera.video_latency_s).start()

    # The recording plays at the camera's own rate (a device that does not say: 30 fps).
    if rig is not None:
        frame_period_s = rig.camera.config.frame_period_s
    else:
        frame_period_s = source.frame_period_s() or 1.0 / 30.0
    flight_log = FlightLogWriter(log_dir)
    recorder = None
    link = CflibLink(
        uri,
        clock=clock,
        log_period_ms=config.link.log_period_ms,
        stale_s=config.safety.link_stale_s,
    )
    try:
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
            slot,
            detector,
            core,
            clock,
            image_size=calibration.image_size if calibration is not None else None,
            flight_log=flight_log,
            recorder=recorder,
            on_status=options.on_status,
            preflight_problems=problems,
        )
        result = runner.run()
        landing = None
        if rig is not None:
            landing = _settle_and_measure(rig, runner, result)
    finally:
        if rig is not None:
            rig.stop()
        if capture is not None:
            capture.stop()
        slot.close()
        flight_log.close()
        if recorder is not None:
            recorder.close()

    summary = {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "uri": uri,
        "backend": options.backend,
        "sim": ({"scenario": rig.scenario.name, "seed": options.seed} if rig is not None else None),
        "duration_s": result.duration_s,
        "loop": result.loop,
        "frames": result.frames,
        "landing": landing,
        "log_dir": str(log_dir),
    }
    summary = _finite_or_none(summary)
    write_summary(
        log_dir,
        {
            **summary,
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
    return {"json": summary, "result": result}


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
