"""The simulated side of a flight, built the same way for real-time and lockstep flights: the
on-board camera looking at the world's vehicle, the landing spot, the marker settings the
world decides, and the simulator's verdict on how the flight ended."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from cfvision.frames import rotation_zyx, wrap_angle
from cfvision.mission.config import MissionConfig
from cfvision.mission.runner import MissionResult, MissionRunner
from cfvision.mission.states import Outcome
from cfvision.sim.camera import miscalibration
from cfvision.sim.camera.camera import SimCamera
from cfvision.sim.camera.render import Renderer
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import World
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]

# Yaw rate of the true pose, by finite difference over this interval (for motion blur).
YAW_RATE_DT_S = 0.01


def pose_source_for(world: World) -> Callable[[float], tuple[F64, F64, F64, float]]:
    """t -> (R_W_B, p_W_B, v_W_B, yaw rate) from the world's pose history (ground truth)."""

    def pose(t_s: float) -> tuple[F64, F64, F64, float]:
        p = world.pose_at(t_s)
        before = world.pose_at(t_s - YAW_RATE_DT_S)
        yaw_rate = wrap_angle(p.yaw_rad - before.yaw_rad) / YAW_RATE_DT_S
        R = rotation_zyx(p.yaw_rad, p.pitch_rad, p.roll_rad)
        return R, np.array(p.position_m), np.array(p.velocity_mps), yaw_rate

    return pose


def rates_source_for(world: World) -> Callable[[float], F64]:
    """t -> the vehicle's angular velocity in W (roll, pitch and yaw rates), by the finite
    difference of its true attitude over YAW_RATE_DT_S (for motion blur)."""

    def rates(t_s: float) -> F64:
        p, before = world.pose_at(t_s), world.pose_at(t_s - YAW_RATE_DT_S)
        R = rotation_zyx(p.yaw_rad, p.pitch_rad, p.roll_rad)
        R0 = rotation_zyx(before.yaw_rad, before.pitch_rad, before.roll_rad)
        # R = exp([w] dt) R0: the rotation vector of R R0^T, over dt
        D = R @ R0.T
        angle = math.acos(max(-1.0, min(1.0, (float(np.trace(D)) - 1.0) / 2.0)))
        axis = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
        scale = 0.5 if angle < 1e-9 else angle / (2.0 * math.sin(angle))
        return axis * scale / YAW_RATE_DT_S

    return rates


def sim_camera_for(world: World, scenario: Scenario, seed: int, backend: str = "rust") -> SimCamera:
    """The simulated on-board camera of `scenario`, looking at `world`'s vehicle, its frames
    drawn by `backend`'s renderer kernels."""
    cam_cfg = scenario.camera
    renderer = Renderer(
        cam_cfg.calibration(scenario.source_dir), scenario.scene(), seed=seed, backend=backend
    )
    return SimCamera(
        cam_cfg,
        renderer,
        pose_source_for(world),
        faults=world.faults,
        seed=seed,
        rates_source=rates_source_for(world),
        stand_source=world.stand_offset,
    )


def told_calibration(
    scenario: Scenario, lens: CameraCalibration, seed: int
) -> tuple[CameraCalibration, miscalibration.DrawnError]:
    """The calibration the mission is given in the simulator when its config names no file:
    the lens the camera renders through with the scenario's `[camera.calibration_error]`
    drawn for `seed` (the lens itself when that is all 0)."""
    return miscalibration.perturbed(lens, scenario.camera.calibration_error, seed)


def mission_calibration(
    config: MissionConfig, scenario: Scenario, lens: CameraCalibration, seed: int
) -> tuple[CameraCalibration, miscalibration.DrawnError | None]:
    """The calibration a simulated flight's mission works with, real time and lockstep
    alike: the file its config names explicitly (a user's own calibration of this lens, with
    whatever error it has; None for the drawn error), else `told_calibration`. A file that
    cannot be read raises `CalibrationError`."""
    path = config.camera.calibration_file
    if path and "camera.calibration_file" in config.explicit:
        return CameraCalibration.from_name_or_file(path), None
    return told_calibration(scenario, lens, seed)


def capture_stamp_latency_s(scenario: Scenario, config: MissionConfig) -> float | None:
    """What the mission's frames are stamped with: None, their exposure time (the simulator
    knows it); or, with `frame_timestamps = "receiver"`, arrival less this latency (the
    mission's own `camera.video_latency_s`, as `camera.capture.CaptureThread` stamps a real
    camera's frames)."""
    if scenario.camera.frame_timestamps == "receiver":
        return float(config.camera.video_latency_s)
    return None


def target_for(scenario: Scenario, standoff_m: float) -> tuple[float, float]:
    """The landing spot: `standoff_m` in front of the marker face, on its axis, in the stand's
    home frame (W while the stand has not moved; `World.landing_spot` says where it is); a
    marker on the floor is landed on: its centre."""
    if scenario.marker.on_floor:
        return scenario.marker.floor_x_m, scenario.marker.floor_y_m
    yaw = math.radians(float(scenario.marker.yaw_deg))
    return standoff_m * math.cos(yaw), standoff_m * math.sin(yaw)


def config_for_sim(config: MissionConfig, scenario: Scenario) -> MissionConfig:
    """Marker settings from the simulated world where the file left them open."""
    m = scenario.marker
    chosen = {
        "dictionary": m.dictionary,
        "id": m.id,
        # what the marker was ordered as, not what the printer made of it
        "length_m": m.told_size_m,
    }
    values = {k: v for k, v in chosen.items() if f"marker.{k}" not in config.explicit}
    config = _precland_for_sim(config, scenario)
    if values:
        dictionary = values.get("dictionary")
        if dictionary is not None and not str(dictionary).upper().startswith("DICT_"):
            values["dictionary"] = "DICT_" + str(dictionary).upper()
        config = config.replace("marker", **values)
    return config


def _precland_for_sim(config: MissionConfig, scenario: Scenario) -> MissionConfig:
    """A marker on the floor is landed on (precision landing) and the mission is told the
    simulated camera's pitch, where the file left them open."""
    if not scenario.marker.on_floor:
        return config
    if "precland.mode" not in config.explicit:
        config = config.replace("precland", mode="floor")
    if "control.mount_pitch_up_rad" not in config.explicit:
        pitch = math.radians(scenario.camera.mount_pitch_deg)
        config = config.replace("control", mount_pitch_up_rad=pitch)
    return config


class CrashVerdict(Protocol):
    """The simulator's word on a crash (a `World`, or the simulator's process)."""

    @property
    def crashed(self) -> bool: ...

    @property
    def crash_reason(self) -> str: ...


def judge_crash(world: CrashVerdict, runner: MissionRunner, result: MissionResult) -> None:
    """A crash in the simulator's judgement overrides the mission's outcome and reason (the
    vehicle may have hit the stand while the mission thought it was landing)."""
    if world.crashed:
        reason = f"{world.crash_reason or 'crashed'} (mission: {result.reason})"
        runner.mission.mark_crashed(reason)
        result.outcome, result.reason = Outcome.CRASHED, reason


def sim_truth(world: World) -> dict[str, Any]:
    """The simulator's ground truth at the end: at rest on the ground? crashed? how hard the
    last touchdown was."""
    pose = world.truth()
    touchdowns = list(world.vehicle.touchdowns)
    last = touchdowns[-1] if touchdowns else None
    truth: dict[str, Any] = {
        "on_ground": bool(pose.on_ground),
        "z_m": float(pose.z_m),
        "crashed": bool(world.crashed),
        "crash_reason": world.crash_reason or None,
        "touchdowns": len(touchdowns),
        "touchdown_vertical_mps": float(last.vertical_speed_mps) if last else None,
    }
    path = world.scenario.marker.path
    if path.segments:
        # where the stand was, and how fast it went, at the last touchdown (now, before any)
        t = float(last.t_s) if last else world.t_s
        offset = world.stand_offset(t)
        vx, vy, yaw_rate = path.velocity_at(t)
        truth["marker"] = {
            "t_s": t,
            "dx_m": offset.dx_m,
            "dy_m": offset.dy_m,
            "dyaw_deg": offset.dyaw_deg,
            "vx_mps": vx,
            "vy_mps": vy,
            "yaw_rate_deg_s": yaw_rate,
        }
    return truth


def landing_truth(world: World, target_xy_m: tuple[float, float]) -> dict[str, Any]:
    """The simulator's ground truth of a landing at rest: the distance to the landing spot
    and to the charging pad's centre (None without a pad), and the state of charge."""
    err = world.landing_error(*target_xy_m)
    return {
        "landing_error_m": None if err is None else err.distance_m,
        "landing_dx_m": None if err is None else err.dx_m,
        "landing_dy_m": None if err is None else err.dy_m,
        "pad_distance_m": world.pad_distance_m() if world.charger is not None else None,
        "battery_charge": world.battery.charge,
    }
