"""The vehicle under its on-board controllers, flow deck and battery, stepped with explicit dt.

Not a rigid-body simulation of the firmware's cascade: each controlled axis responds to its
setpoint as the closed loop does (fitted to the firmware's PID cascade at its default gains,
crazyflie-firmware controller/position_controller_pid.c and attitude_pid_controller.c), as a second
order system with the fitted natural frequency, damping and loop delay:

- horizontal velocity (hover and velocity setpoints): the commanded acceleration a_c obeys
  a_c' = wn^2 (v_sp - v_est) - 2 zeta wn a_c, limited by the maximum tilt; position setpoints
  feed v_sp = k (p_sp - p_est) + v_ff first, limited to the firmware's velocity cap;
- height: vz_sp = clamp(kp e + ki integral(e) + vz_ff) with e = z_sp - z_est, then a vertical
  velocity loop of the same second-order form; together they give the fitted z step;
- yaw rate: r'' = wn^2 (r_sp - r) - 2 zeta wn r'; absolute yaw feeds r_sp = k wrap(yaw_sp - yaw).

The controllers act on the on-board estimate, not the truth: the estimate integrates the flow
deck's body velocity (scale error, a steady drift, slowly wandering bias, noise growing with
height; nothing below the sensor's minimum height) turned into the estimator's frame with a
drifting gyro yaw, and the height from the ToF ranger. So the estimate drifts from the truth as
on the real vehicle. The thrust vector tilts with a_c, which is what the camera on top sees.

Physical error sources besides the sensors' (keys of the scenario's `[vehicle]` table,
docs/scenario.md): the wind (`[wind]`, `sim.physics.wind`, and gusts) pushes with `drag_per_s`
times its speed per unit mass; near the floor the rotors gain thrust (ground effect, off by
default); a touchdown with horizontal speed slides to rest under Coulomb friction.

The step runs in the Rust core (`_cfcore.VehicleCore`, crates/cfcore/src/vehicle.rs, the base
class of `Vehicle`: 500 steps a simulated second made it a fifth of a lockstep trial in Python);
its twin `cfvision.core.twin.vehicle` is the same step in Python, and the two agree to the bit
(tests/sim/test_vehicle_core.py). The simulator imports the core class directly: a class needs
its base when it is defined, not a backend chosen per flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cfvision._cfcore import VehicleCore
from cfvision.core.twin.vehicle import PARAM_KEYS
from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.geometry import Box, Geometry
from cfvision.sim.physics.vehicle_config import G_MPS2, VehicleConfig
from cfvision.sim.wire.setpoint import Setpoint

# Standard normal draws are fetched from the generator in blocks of this many.
_NOISE_BLOCK = 4096


@dataclass(frozen=True)
class TruePose:
    """Ground truth at `t_s`: position and velocity in W, ZYX angles of the body in W (roll
    about body x, pitch positive nose-down, yaw from W's x axis)."""

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    on_ground: bool

    @property
    def position_m(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.z_m)

    @property
    def velocity_mps(self) -> tuple[float, float, float]:
        return (self.vx_mps, self.vy_mps, self.vz_mps)


@dataclass(frozen=True)
class Touchdown:
    t_s: float
    x_m: float
    y_m: float
    z_m: float
    vertical_speed_mps: float
    horizontal_speed_mps: float

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vertical_speed_mps, self.horizontal_speed_mps)


@dataclass
class OnboardEstimate:
    """The on-board state estimate (the firmware's stateEstimate.*), in its own frame E: the
    origin and heading where the estimator was last reset. (The mission's estimate of the
    marker is `mission.states.Estimate`.)"""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    yaw_rad: float = 0.0


def core_params(config: VehicleConfig) -> dict[str, float]:
    """The configuration as the core's `VehicleCore._configure` takes it (flags as 0/1; the
    keys are the twin's PARAM_KEYS, mass_kg the config's property)."""
    return {key: float(getattr(config, key)) for key in PARAM_KEYS}


def core_geometry(geometry: Geometry) -> tuple[Any, list[Any], list[Any]]:
    """The room, obstacles and surfaces as the core's `VehicleCore._set_geometry` takes them."""

    def box(b: Box) -> Any:
        bounds = (b.x_min_m, b.x_max_m, b.y_min_m, b.y_max_m, b.z_min_m, b.z_max_m)
        p = b.placement
        return bounds, None if p.still else (p.dx_m, p.dy_m, p.dz_m, p.dyaw_deg)

    r = geometry.room
    room = (r.back_x_m, r.front_x_m, r.half_width_m, r.height_m)
    return room, [box(b) for b in geometry.obstacles], [box(b) for b in geometry.surfaces]


class Vehicle(VehicleCore):
    """The simulated vehicle. Its true state (x, y, z, vx, vy, vz, yaw, roll, pitch and their
    rates, on_ground, crashed, thrust_n, motor_command, range_m...) and its physics step are
    the core's (`_cfcore.VehicleCore`, crates/cfcore/src/vehicle.rs: the step runs 500 times a
    simulated second; its twin, the same step in Python, is `cfvision.core.twin.vehicle`);
    the configuration, battery, geometry, on-board estimate and touchdowns are kept here."""

    def __init__(
        self,
        config: VehicleConfig,
        geometry: Geometry,
        *,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        dt_s: float,
        rng: np.random.Generator,
        battery: Battery,
    ) -> None:
        c = config
        self.config = config
        self.battery = battery
        self._rng = rng
        self._configure(
            core_params(c), dt_s, round(c.velocity_delay_s / dt_s), round(c.yaw_rate_delay_s / dt_s)
        )
        self.geometry = geometry
        self._push_noise(rng.standard_normal(_NOISE_BLOCK).tolist())
        # True state in W.
        self.x, self.y = x_m, y_m
        self.z = geometry.ground_height_m(x_m, y_m)
        self.yaw = yaw_rad
        self.crash_reason = ""
        self.touchdowns: list[Touchdown] = []
        # Sensors and estimator. The gyro bias is fixed per flight (per seed).
        self._gyro_bias = math.radians(c.gyro_bias_deg_s) * self._draw()
        self._flow_bias_x = c.flow_bias_mps * self._draw()
        self._flow_bias_y = c.flow_bias_mps * self._draw()
        # The steady drift's direction, from a stream of its own: turning the drift on leaves
        # every other noise of the flight as it was.
        heading = np.random.default_rng(rng.spawn(1)[0]).uniform(0.0, 2.0 * math.pi)
        drift_mps = c.flow_drift_m_per_min / 60.0
        self._flow_drift = (drift_mps * math.cos(heading), drift_mps * math.sin(heading))
        self.estimate = OnboardEstimate()
        self.reset_estimator(0.0, 0.0, 0.0)
        self.estimate.z_m = self.height_above_ground_m() + c.range_bias_m
        # Last specific force in the body frame (for acc.* logs).
        self.specific_force_body = (0.0, 0.0, G_MPS2)

    @property
    def geometry(self) -> Geometry:
        return self._geometry

    @geometry.setter
    def geometry(self, geometry: Geometry) -> None:
        self._geometry = geometry
        self._obstacle_names = [b.name for b in geometry.obstacles]
        self._set_geometry(*core_geometry(geometry))

    def reset_estimator(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """kalman.resetEstimation: the estimate restarts at (x, y) with heading `yaw_rad`."""
        est = self.estimate
        est.x_m, est.y_m = x_m, y_m
        est.vx_mps = est.vy_mps = 0.0
        est.yaw_rad = yaw_rad

    def step(
        self,
        setpoint: Setpoint,
        motors_allowed: bool,
        t_s: float,
        *,
        wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Advances by one `dt_s` ending at `t_s`, under `setpoint`."""
        if self._noise_left < self.MAX_DRAWS_PER_STEP:
            # The generator is the vehicle's alone: fetching the next block early gives the
            # same draws in the same order.
            self._push_noise(self._rng.standard_normal(_NOISE_BLOCK).tolist())
        power_w, touchdown, crash = self._step(
            self.estimate, setpoint, motors_allowed, t_s, wind_mps, self.battery.voltage_v
        )
        if touchdown is not None:
            self.touchdowns.append(Touchdown(*touchdown))
        if crash is not None:
            what, index, speed = crash
            if what == "obstacle":
                self.crash_reason = f"hit the {self._obstacle_names[index]}"
            elif what == "ground":
                self.crash_reason = f"hit the ground at {speed:.2f} m/s"
            else:
                self.crash_reason = f"hit the {what}"
        self.battery.step(self.dt_s, power_w)

    def truth(self, t_s: float) -> TruePose:
        return TruePose(
            t_s=t_s,
            x_m=self.x,
            y_m=self.y,
            z_m=self.z,
            vx_mps=self.vx,
            vy_mps=self.vy,
            vz_mps=self.vz,
            roll_rad=self.roll,
            pitch_rad=self.pitch,
            yaw_rad=self.yaw,
            on_ground=self.on_ground,
        )

    @property
    def tumbled(self) -> bool:
        """What the firmware's tumble check sees: tilted past 60 degrees (only after a crash)."""
        return math.cos(self.roll) * math.cos(self.pitch) < 0.5
