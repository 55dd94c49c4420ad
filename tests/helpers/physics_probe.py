"""What the vehicle's physics step (the Rust core's, through `sim.physics.vehicle.Vehicle`) says
a body at a point hits: the collisions the simulator flies with, not a Python copy of them."""

from __future__ import annotations

import numpy as np

from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.geometry import Geometry
from cfvision.sim.physics.vehicle import Vehicle, VehicleConfig
from cfvision.sim.wire.setpoint import NULL_SETPOINT

DT_S = 0.002


def hit_at(geometry: Geometry, point: tuple[float, float, float], radius_m: float = 1e-6) -> str:
    """The crash reason ("hit the ...", or "" for nothing) of a body of `radius_m` at `point`,
    at rest in the air with its motors off, after one step in `geometry`."""
    v = Vehicle(
        VehicleConfig(body_radius_m=radius_m),
        geometry,
        x_m=point[0],
        y_m=point[1],
        yaw_rad=0.0,
        dt_s=DT_S,
        rng=np.random.default_rng(0),
        battery=Battery(),
    )
    v.z = point[2]
    v.on_ground = False
    v.step(NULL_SETPOINT, False, DT_S)
    return v.crash_reason
