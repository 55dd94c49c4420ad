"""The simulated vehicle's configuration: body, closed-loop responses, sensors, physical error
sources and crash limits (the scenario's `[vehicle]` table, docs/scenario.md). The vehicle
model that uses it is `sim.physics.vehicle`."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from cfvision.config_fields import check_ranged, documented, is_ranged, ranged

G_MPS2 = 9.81
# The true-or-false keys of VehicleConfig.
_BOOL_KEYS = ("camera", "flow_height_from_estimate")


@dataclass(frozen=True)
class VehicleConfig:
    """Body, closed-loop responses, sensors and crash limits. Every field is a scenario key of
    the `[vehicle]` table (docs/scenario.md)."""

    base_mass_kg: float = documented(0.0286, "Crazyflie 2.0 (27 g) with the flow deck v2 (1.6 g)")
    camera: bool = documented(
        True, "the thesis's camera and video transmitter on board and powered"
    )
    camera_mass_kg: float = documented(0.004, "its mass")
    camera_power_w: float = documented(
        0.74, "its power draw (gives the thesis's 28 % shorter hover)"
    )
    electronics_power_w: float = documented(0.4, "everything but motors and camera")
    hover_power_w: float = documented(
        7.02,
        "motor power hovering the base mass; scales with thrust^1.5 (gives the thesis's 400 s "
        "hover)",
    )
    max_thrust_n: float = documented(
        0.48, "total thrust cap with battery compensation; falls with a low battery"
    )
    max_tilt_deg: float = documented(
        20.0, "tilt limit of velocity/position control: at most g tan(20°) = 3.6 m/s²"
    )
    motor_tau_s: float = documented(0.065, "motor spin-down time constant when the motors are cut")
    velocity_wn_rad_s: float = documented(5.8, "horizontal velocity loop: natural frequency")
    velocity_zeta: float = documented(
        0.53, "damping (with the integral below: 14-16 % overshoot, t63 0.29 s)"
    )
    velocity_delay_s: float = documented(0.025, "its on-board loop delay")
    velocity_integral_time_s: float = ranged(
        25.0,
        0.0,
        1000.0,
        "its integral time kp/ki (the firmware's velocity PID, 25 / 1 deg per m/s, "
        "platform_defaults_cf2.h): a steady push (wind) is worked off over tens of seconds; "
        "0: no integral",
    )
    yaw_rate_wn_rad_s: float = documented(10.7, "yaw-rate loop: natural frequency")
    yaw_rate_zeta: float = documented(0.7, "damping")
    yaw_rate_delay_s: float = documented(0.06, "its delay")
    # Height: the firmware's z position PI (kp 2, ki 0.5) over a fast vertical velocity loop;
    # together they give the fitted z step (t63 about 0.47 s, 9 % overshoot).
    height_gain_per_s: float = documented(2.0, "height: position gain (firmware z kp)")
    height_integral_per_s2: float = documented(0.5, "height: integral gain (firmware z ki)")
    vertical_wn_rad_s: float = documented(15.0, "vertical velocity loop: natural frequency")
    vertical_zeta: float = documented(
        0.7, "damping; with the gains above the z step has t63 0.47 s and 9 % overshoot"
    )
    position_gain_per_s: float = documented(
        2.0, "x/y position gain (position setpoints, high-level commander)"
    )
    max_speed_xy_mps: float = documented(
        1.1, "x/y speed limit under position control (firmware 1.0 x 1.1)"
    )
    max_speed_z_mps: float = documented(1.1, "vertical speed limit")
    yaw_gain_per_s: float = documented(6.0, "absolute-yaw gain")
    max_yaw_rate_deg_s: float = documented(360.0, "yaw-rate limit under absolute yaw")
    attitude_tau_s: float = documented(
        0.05, "how fast roll/pitch follow attitude setpoints (legacy, z-distance, level-out)"
    )
    drag_per_s: float = documented(
        1.0, "force per unit mass and wind speed, for the `[wind]` table and gusts"
    )
    # Flow deck velocity scale error: 1 + this times the true speed. On carpet against motion
    # capture it was -12 % to +4 % (bitcraze/positioning_dataset); a plain floor reads far less.
    flow_scale_error: float = documented(
        0.0,
        "flow deck velocity scale error, in (-0.9, 1): it reads (1 + this) times the true speed. "
        "Realistic: a few per cent (-12 % to +4 % on carpet against motion capture); -0.3 reads 70"
        " %; a plain floor reads 10-40 %",
    )
    flow_noise_mps: float = documented(
        0.01, "velocity estimate noise at 0.5 m height, growing with height"
    )
    # The wandering bias (Ornstein-Uhlenbeck, standard deviation and correlation time): at the
    # defaults about 0.14 m RMS of horizontal drift per minute of hover.
    flow_bias_mps: float = documented(
        0.0025,
        "slowly wandering velocity bias (standard deviation; Ornstein-Uhlenbeck): at the defaults "
        "about 0.14 m RMS of horizontal drift per minute of hover",
    )
    flow_bias_tau_s: float = documented(20.0, "correlation time of that bias")
    # -- physical error sources (ranged fields: documented and checked from their metadata) --
    flow_drift_m_per_min: float = ranged(
        0.0,
        0.0,
        10.0,
        "steady flow-deck drift: a constant velocity bias of this size in a direction of the"
        " sensor frame drawn per flight, so a hovering vehicle's estimate leaves the truth at"
        " this rate (0.06-0.17 m/min in good flights on carpet, 0.8 m/min in a bad one)",
    )
    flow_min_height_m: float = ranged(
        0.02,
        0.0,
        1.0,
        "below this height the flow sensor gives no velocity (the estimate holds still)",
    )
    # The firmware turns the flow's pixel rate into a velocity with the estimated height,
    # floored at 0.1 m (crazyflie-firmware kalman_core/mm_flow.c): a ToF bias becomes a scale
    # error, and below 0.1 m the speed reads high. Off: the flow reads the true speed.
    flow_height_from_estimate: bool = documented(
        False,
        "the flow's pixel rate is turned into a velocity with the estimated height, floored at 0.1"
        " m, as the firmware does (`kalman_core/mm_flow.c`): a ToF bias becomes a velocity scale "
        "error (`range_bias_m` 0.01 at 0.3 m: +3 %) and below 0.1 m the speed reads high (0.1 / "
        "height). The simulated estimate takes the flow's speed as it comes (no Kalman blending "
        "with the accelerometer), so near the floor this is harsher than on the vehicle: the "
        "velocity loop's gain grows by 0.1 / height. Off: the flow reads the true speed (times "
        "`flow_scale_error`)",
    )
    ground_effect: float = ranged(
        0.0,
        0.0,
        30.0,
        "scale k of the ground effect T/T_inf = 1 / (1 - k (R / 4 z)^2), z the rotor height;"
        " 0: off, 1: Cheeseman and Bennett's single-rotor model, about 20: gym-pybullet-drones'"
        " Crazyflie figures",
    )
    rotor_radius_m: float = ranged(0.023, 0.005, 0.2, "rotor radius R of the ground effect")
    rotor_height_m: float = ranged(
        0.02, 0.0, 0.2, "rotor plane above the floor when the vehicle stands on it"
    )
    ground_effect_max_gain: float = ranged(
        1.3, 1.0, 3.0, "cap of the ground-effect thrust gain (the model diverges at z = R / 4)"
    )
    ground_friction: float = ranged(
        0.5,
        0.0,
        math.inf,
        "friction coefficient of a touchdown with horizontal speed: it slides v^2 / (2 mu g)"
        " before it rests; inf stops it dead",
        lo_open=True,
    )
    gyro_bias_deg_s: float = documented(0.02, "spread of the per-flight gyro bias (yaw drift)")
    range_noise_m: float = documented(0.005, "ToF ranger noise")
    range_bias_m: float = documented(0.01, "ToF ranger bias")
    body_radius_m: float = documented(0.05, "collision radius")
    hard_landing_mps: float = documented(0.5, "touchdown speed reported as a hard landing")
    # Touchdown speed that counts as a crash. The firmware defines none; 2.5 m/s is a free
    # fall from about 32 cm. A 27 g Crazyflie takes the drops cflib's own examples end with
    # (a stop setpoint at 0.1-0.2 m, positioning/initial_position.py), not a motor cut at
    # hover height (0.5 m and up).
    crash_speed_mps: float = documented(
        2.5,
        "touchdown speed that counts as a crash (a free fall from about 32 cm: the 0.1-0.2 m drops"
        " that cflib's examples end with are not, a motor cut at hover height is)",
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if is_ranged(f):
                try:
                    object.__setattr__(self, f.name, check_ranged(f"vehicle.{f.name}", f, value))
                except TypeError as exc:
                    raise ValueError(str(exc)) from None
                continue
            if f.name in _BOOL_KEYS:
                if not isinstance(value, bool):
                    raise ValueError(f"vehicle.{f.name}: must be true or false, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"vehicle.{f.name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"vehicle.{f.name}: must be finite, got {value}")
            may_be_zero = f.name.endswith(("_delay_s", "_noise_m", "_noise_mps", "_bias_mps"))
            may_be_zero |= f.name in ("range_bias_m", "gyro_bias_deg_s", "drag_per_s")
            may_be_zero |= f.name.endswith("power_w") or f.name == "camera_mass_kg"
            if f.name == "flow_scale_error":
                if not -0.9 < value < 1.0:
                    raise ValueError(f"vehicle.flow_scale_error: must be in (-0.9, 1), got {value}")
            elif f.name == "range_bias_m":
                continue
            elif value < 0.0 or (value == 0.0 and not may_be_zero):
                raise ValueError(f"vehicle.{f.name}: must be positive, got {value}")
        if self.max_thrust_n <= self.mass_kg * G_MPS2:
            raise ValueError(
                f"vehicle.max_thrust_n: {self.max_thrust_n} N cannot lift "
                f"{self.mass_kg * 1000:.1f} g"
            )
        if self.max_tilt_deg >= 60.0:
            raise ValueError(f"vehicle.max_tilt_deg: must be below 60, got {self.max_tilt_deg}")

    @classmethod
    def from_mapping(cls, data: dict[str, Any]) -> VehicleConfig:
        names = {f.name for f in fields(cls)}
        for key in data:
            if key not in names:
                raise ValueError(f"vehicle.{key}: unknown key; one of {sorted(names)}")
        return cls(**data)

    @property
    def mass_kg(self) -> float:
        return self.base_mass_kg + (self.camera_mass_kg if self.camera else 0.0)
