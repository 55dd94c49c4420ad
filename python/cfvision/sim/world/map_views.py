"""Views of a scenario's markers for mapping them (`cfvision map --sim`): the camera walked
along an arc in front of the stands, at 1.4-2.2 m from their middle, higher and lower, each
view aimed at the middle with a little jitter of aim and roll."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from cfvision.frames import rot_z
from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import Renderer
from cfvision.sim.world.scenario import Scenario

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

ARC_HALF_DEG = 45.0  # the arc's half angle about the markers' mean facing direction
NEAR_M, FAR_M = 1.4, 2.2
AIM_JITTER_M = 0.1
ROLL_JITTER_DEG = 8.0


def look_at(p_W_C: F64, target_W: F64, roll_rad: float = 0.0) -> F64:
    """R_W_C of a camera at `p_W_C` with its optical axis on `target_W`, image x level
    (then rolled by `roll_rad` about the axis)."""
    f = np.asarray(target_W, dtype=np.float64) - p_W_C
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    return np.column_stack([c * x + s * y, -s * x + c * y, f])


def map_path(scenario: Scenario, views: int, seed: int = 0) -> list[tuple[F64, F64]]:
    """(R_W_C, p_W_C) of each view along the arc (inside the room, clear of the stands)."""
    rng = np.random.default_rng(seed)
    centres = [np.array([0.0, 0.0, scenario.marker.height_m])]
    yaws = [0.0]
    for m in scenario.markers:
        centres.append(np.array([m.x_m, m.y_m, m.height_m]))
        yaws.append(m.yaw_deg)
    middle = np.mean(centres, axis=0)
    facing = math.radians(float(np.mean(yaws)))
    room = scenario.room
    out = []
    for k in range(views):
        u = k / max(views - 1, 1)
        angle = facing + math.radians(ARC_HALF_DEG) * (2.0 * u - 1.0)
        distance = NEAR_M + (FAR_M - NEAR_M) * (0.5 + 0.5 * math.sin(5.0 * math.pi * u))
        height = 0.35 + 0.6 * (0.5 + 0.5 * math.cos(3.0 * math.pi * u))
        offset = rot_z(angle) @ np.array([distance, 0.0, 0.0])
        p = middle + offset
        p[2] = height
        p[0] = min(max(p[0], room.back_x_m + 0.1), room.front_x_m - 0.1)
        p[1] = min(max(p[1], -room.half_width_m + 0.1), room.half_width_m - 0.1)
        aim = middle + rng.uniform(-AIM_JITTER_M, AIM_JITTER_M, 3)
        roll = math.radians(rng.uniform(-ROLL_JITTER_DEG, ROLL_JITTER_DEG))
        out.append((look_at(p, aim, roll), p))
    return out


def map_views(
    scenario: Scenario, views: int, seed: int = 0, noise_sigma: float = 2.0
) -> Iterator[tuple[str, U8, F64, F64]]:
    """(label, 8-bit frame, R_W_C, p_W_C) of each view of `map_path`, rendered through the
    scenario camera's true calibration with sensor noise."""
    renderer = Renderer(scenario.camera.calibration(scenario.source_dir), scenario.scene(), seed)
    effects = Effects(noise_sigma=noise_sigma)
    for k, (R, p) in enumerate(map_path(scenario, views, seed)):
        yield f"sim view {k}", renderer.render(R, p, effects=effects), R, p
