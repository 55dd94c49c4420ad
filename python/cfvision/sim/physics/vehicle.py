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
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from cfvision.frames import wrap_angle
from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.geometry import Geometry
from cfvision.sim.physics.vehicle_config import G_MPS2, VehicleConfig
from cfvision.sim.wire.setpoint import THRUST_FULL_SCALE, Mode, Setpoint

# A battery voltage at which the motors give their rated thrust, and how thrust falls with it.
_THRUST_REFERENCE_V = 4.2
# The ToF ranger samples every 25 ms; the estimator's height correction gain per sample.
_RANGE_PERIOD_S = 0.025
_RANGE_GAIN = 0.35
# The height the firmware's flow model uses at least (kalman_core/mm_flow.c).
_FLOW_HEIGHT_FLOOR_M = 0.1
# A vehicle whose motors stop spins its yaw down with this time constant.
_SPIN_DOWN_TAU_S = 0.3
_NOISE_BLOCK = 4096
# The height integrator contributes at most this vertical speed (the firmware's iLimit).
_Z_INTEGRAL_LIMIT_MPS = 0.5
# ... and integrates only near the setpoint, so a take-off step does not wind it up.
_Z_INTEGRAL_BAND_M = 0.25
# The velocity loop's integral term is capped where the firmware's output is: 1.1 times the
# 20 deg tilt limit over kp 25 deg per m/s (position_controller_pid.c, rpLimitOverhead).
_VEL_INTEGRAL_CAP_MPS = 1.1 * 20.0 / 25.0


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


class _Noise:
    """Standard normal draws, fetched from the generator in blocks (it is called ~10 times a
    step)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        # As Python floats: indexing a list is several times cheaper than a numpy array.
        self._block: list[float] = rng.standard_normal(_NOISE_BLOCK).tolist()
        self._i = 0

    def __call__(self) -> float:
        if self._i >= _NOISE_BLOCK:
            self._block = self._rng.standard_normal(_NOISE_BLOCK).tolist()
            self._i = 0
        value = self._block[self._i]
        self._i += 1
        return value


class _Delay:
    """A fixed transport delay of whole steps."""

    def __init__(self, steps: int, initial: tuple[float, ...]) -> None:
        self._queue: deque[tuple[float, ...]] = deque([initial] * steps)

    def push(self, value: tuple[float, ...]) -> tuple[float, ...]:
        if not self._queue:
            return value
        self._queue.append(value)
        return self._queue.popleft()


def electrical_power_w(config: VehicleConfig, thrust_n: float) -> float:
    """Power drawn from the battery at total thrust `thrust_n`: motors (momentum theory,
    power ~ thrust^1.5, scaled from hovering the base mass), electronics, the camera."""
    hover_thrust_base = config.base_mass_kg * G_MPS2
    motors = config.hover_power_w * (max(thrust_n, 0.0) / hover_thrust_base) ** 1.5
    camera = config.camera_power_w if config.camera else 0.0
    return motors + config.electronics_power_w + camera


def ground_effect_gain(config: VehicleConfig, rotor_height_m: float) -> float:
    """Thrust in ground effect over thrust far from it, with the rotors `rotor_height_m` above
    the surface below: Cheeseman and Bennett (1955), T/T_inf = 1 / (1 - k (R / 4z)^2), scaled
    by k = `config.ground_effect` and capped (it diverges at z = R/4)."""
    k = config.ground_effect
    if k == 0.0:
        return 1.0
    cap = config.ground_effect_max_gain
    ratio = k * (config.rotor_radius_m / (4.0 * max(rotor_height_m, 1e-6))) ** 2
    if ratio >= 1.0 - 1.0 / cap:
        return cap
    return 1.0 / (1.0 - ratio)


def _rotate(angle_rad: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * x - s * y, s * x + c * y)


class Vehicle:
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
        self.config = config
        self.geometry = geometry
        self.battery = battery
        self.dt_s = dt_s
        self._noise = _Noise(rng)
        c = config
        # True state in W.
        self.x, self.y = x_m, y_m
        self.z = geometry.ground_height_m(x_m, y_m)
        self.vx = self.vy = self.vz = 0.0
        self.yaw = yaw_rad
        self.yaw_rate = 0.0
        self._yaw_acc = 0.0
        self.on_ground = True
        self.crashed = False
        self.crash_reason = ""
        self.touchdowns: list[Touchdown] = []
        self.t_s = 0.0
        # Controller state: commanded horizontal acceleration in E, vertical specific force.
        self._ax_c = self._ay_c = 0.0
        # The velocity loop's integral of the body-frame error, in m (the firmware's pidVX/VY).
        self._vi_bx = self._vi_by = 0.0
        self._f_last = (0.0, 0.0, 0.0)
        self.thrust_n = 0.0
        self.motor_command = 0.0  # 0..65535, as stabilizer.thrust logs it
        self._vel_delay = _Delay(round(c.velocity_delay_s / dt_s), (0.0, 0.0))
        self._yaw_delay = _Delay(round(c.yaw_rate_delay_s / dt_s), (0.0,))
        self._az_c = 0.0  # commanded vertical acceleration
        self._z_integral = 0.0
        # Sensors and estimator. The gyro bias is fixed per flight (per seed).
        self._gyro_bias = math.radians(c.gyro_bias_deg_s) * self._noise()
        self._flow_bias_x = c.flow_bias_mps * self._noise()
        self._flow_bias_y = c.flow_bias_mps * self._noise()
        self._flow_nx = self._flow_ny = 0.0
        # The steady drift's direction, from a stream of its own: turning the drift on leaves
        # every other noise of the flight as it was.
        heading = np.random.default_rng(rng.spawn(1)[0]).uniform(0.0, 2.0 * math.pi)
        drift_mps = c.flow_drift_m_per_min / 60.0
        self._flow_drift = (drift_mps * math.cos(heading), drift_mps * math.sin(heading))
        self._range_timer = 0.0
        self.range_m = 0.0
        self.estimate = OnboardEstimate()
        self.reset_estimator(0.0, 0.0, 0.0)
        self.estimate.z_m = self.height_above_ground_m() + c.range_bias_m
        # Last specific force in the body frame (for acc.* logs) and body rates (gyro.*).
        self.specific_force_body = (0.0, 0.0, G_MPS2)
        self.roll = self.pitch = 0.0
        self.roll_rate = self.pitch_rate = 0.0

    # -- estimator ----------------------------------------------------------------------------

    def reset_estimator(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """kalman.resetEstimation: the estimate restarts at (x, y) with heading `yaw_rad`."""
        est = self.estimate
        est.x_m, est.y_m = x_m, y_m
        est.vx_mps = est.vy_mps = 0.0
        est.yaw_rad = yaw_rad

    def height_above_ground_m(self) -> float:
        return self.z - self.geometry.ground_height_m(self.x, self.y)

    def _update_estimate(self, dt: float) -> None:
        c, est, n = self.config, self.estimate, self._noise
        est.yaw_rad = wrap_angle(est.yaw_rad + (self.yaw_rate + self._gyro_bias) * dt)
        height = self.height_above_ground_m()
        # Flow bias wanders (Ornstein-Uhlenbeck); the noise is short-correlated and grows with
        # height, as the flow deck's does.
        a = dt / c.flow_bias_tau_s
        kb = c.flow_bias_mps * math.sqrt(2.0 * a)
        self._flow_bias_x += -a * self._flow_bias_x + kb * n()
        self._flow_bias_y += -a * self._flow_bias_y + kb * n()
        an = dt / 0.05
        sigma = c.flow_noise_mps * max(height, 0.1) / 0.5
        self._flow_nx += -an * self._flow_nx + sigma * math.sqrt(2.0 * an) * n()
        self._flow_ny += -an * self._flow_ny + sigma * math.sqrt(2.0 * an) * n()
        if self.on_ground or height < c.flow_min_height_m:
            bx = by = 0.0
        else:
            vbx, vby = _rotate(-self.yaw, self.vx, self.vy)
            scale = 1.0 + c.flow_scale_error
            if c.flow_height_from_estimate:
                scale *= max(est.z_m, _FLOW_HEIGHT_FLOOR_M) / max(height, 1e-3)
            bx = vbx * scale + self._flow_drift[0] + self._flow_bias_x + self._flow_nx
            by = vby * scale + self._flow_drift[1] + self._flow_bias_y + self._flow_ny
        est.vx_mps, est.vy_mps = _rotate(est.yaw_rad, bx, by)
        est.x_m += est.vx_mps * dt
        est.y_m += est.vy_mps * dt
        # Height: predict with the vertical velocity, correct with each ToF sample.
        est.vz_mps = self.vz
        est.z_m += est.vz_mps * dt
        self._range_timer += dt
        if self._range_timer >= _RANGE_PERIOD_S:
            self._range_timer -= _RANGE_PERIOD_S
            tilt_cos = max(math.cos(self.roll) * math.cos(self.pitch), 0.2)
            self.range_m = max(height / tilt_cos + c.range_bias_m + c.range_noise_m * n(), 0.0)
            est.z_m += _RANGE_GAIN * (self.range_m * tilt_cos - est.z_m)

    # -- controller and physics ---------------------------------------------------------------

    def max_thrust_now_n(self) -> float:
        return min(
            self.config.max_thrust_n,
            self.config.max_thrust_n * 1.2 * self.battery.voltage_v / _THRUST_REFERENCE_V,
        )

    def step(
        self,
        setpoint: Setpoint,
        motors_allowed: bool,
        t_s: float,
        *,
        wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Advances by one `dt_s` ending at `t_s`, under `setpoint`."""
        c, est, dt = self.config, self.estimate, self.dt_s
        self.t_s = t_s
        mass = c.mass_kg
        a_max = G_MPS2 * math.tan(math.radians(c.max_tilt_deg))
        motors_on = motors_allowed and not self.crashed

        # Yaw: rate command (absolute yaw through a proportional loop), delayed.
        if setpoint.mode_yaw == Mode.ABS:
            err = wrap_angle(math.radians(setpoint.yaw_deg) - est.yaw_rad)
            r_max = math.radians(c.max_yaw_rate_deg_s)
            r_sp = max(-r_max, min(r_max, c.yaw_gain_per_s * err))
        elif setpoint.mode_yaw == Mode.VELOCITY:
            r_sp = math.radians(setpoint.yaw_rate_deg_s)
        else:
            r_sp = 0.0
        (r_sp,) = self._yaw_delay.push((r_sp,))

        # Horizontal: commanded acceleration in E.
        if setpoint.mode_xy == Mode.ABS:
            vx_sp = c.position_gain_per_s * (setpoint.x_m - est.x_m) + setpoint.vx_mps
            vy_sp = c.position_gain_per_s * (setpoint.y_m - est.y_m) + setpoint.vy_mps
            speed = math.hypot(vx_sp, vy_sp)
            if speed > c.max_speed_xy_mps:
                vx_sp, vy_sp = (
                    vx_sp * c.max_speed_xy_mps / speed,
                    vy_sp * c.max_speed_xy_mps / speed,
                )
        elif setpoint.mode_xy == Mode.VELOCITY:
            vx_sp, vy_sp = setpoint.vx_mps, setpoint.vy_mps
            if setpoint.velocity_body:
                vx_sp, vy_sp = _rotate(est.yaw_rad, vx_sp, vy_sp)
        else:
            vx_sp = vy_sp = 0.0
        vx_sp, vy_sp = self._vel_delay.push((vx_sp, vy_sp))
        if setpoint.mode_xy != Mode.DISABLE:
            wn, zeta = c.velocity_wn_rad_s, c.velocity_zeta
            ex, ey = vx_sp - est.vx_mps, vy_sp - est.vy_mps
            if c.velocity_integral_time_s > 0.0 and motors_on and not self.on_ground:
                ix, iy = self._velocity_integral(ex, ey, est.yaw_rad, dt)
                ex, ey = ex + ix, ey + iy
            self._ax_c += (wn * wn * ex - 2.0 * zeta * wn * self._ax_c) * dt
            self._ay_c += (wn * wn * ey - 2.0 * zeta * wn * self._ay_c) * dt
        else:
            self._vi_bx = self._vi_by = 0.0
            # Attitude mode (legacy, z-distance, level-out): tilt toward the asked angles.
            fwd = G_MPS2 * math.tan(
                math.radians(max(-c.max_tilt_deg, min(c.max_tilt_deg, -setpoint.pitch_deg)))
            )
            left = -G_MPS2 * math.tan(
                math.radians(max(-c.max_tilt_deg, min(c.max_tilt_deg, setpoint.roll_deg)))
            )
            tx, ty = _rotate(est.yaw_rad, fwd, left)
            k = min(dt / c.attitude_tau_s, 1.0)
            self._ax_c += (tx - self._ax_c) * k
            self._ay_c += (ty - self._ay_c) * k
        a_c = math.hypot(self._ax_c, self._ay_c)
        if a_c > a_max:
            self._ax_c, self._ay_c = self._ax_c * a_max / a_c, self._ay_c * a_max / a_c

        # Vertical specific force.
        if setpoint.mode_z in (Mode.ABS, Mode.VELOCITY):
            if setpoint.mode_z == Mode.ABS and motors_on:
                err = setpoint.z_m - est.z_m
                vz_sp = (
                    c.height_gain_per_s * err
                    + c.height_integral_per_s2 * self._z_integral
                    + setpoint.vz_mps
                )
                # Integrate only in the air, near the setpoint and below the speed limit (no
                # wind-up on the floor or during a long climb).
                if (
                    not self.on_ground
                    and abs(vz_sp) < c.max_speed_z_mps
                    and abs(err) < _Z_INTEGRAL_BAND_M
                ):
                    self._z_integral += err * dt
                    limit = _Z_INTEGRAL_LIMIT_MPS / max(c.height_integral_per_s2, 1e-9)
                    self._z_integral = max(-limit, min(limit, self._z_integral))
            else:
                self._z_integral = 0.0
                vz_sp = setpoint.vz_mps
            vz_sp = max(-c.max_speed_z_mps, min(c.max_speed_z_mps, vz_sp))
            wn, zeta = c.vertical_wn_rad_s, c.vertical_zeta
            self._az_c += (wn * wn * (vz_sp - est.vz_mps) - 2.0 * zeta * wn * self._az_c) * dt
            f_cap_now = self.max_thrust_now_n() / mass
            self._az_c = max(-G_MPS2, min(f_cap_now - G_MPS2, self._az_c))
            f_z = G_MPS2 + self._az_c
            f_x, f_y = self._ax_c, self._ay_c
        else:
            thrust = c.max_thrust_n * setpoint.thrust / THRUST_FULL_SCALE
            f_total = thrust / mass
            tilt = math.atan2(math.hypot(self._ax_c, self._ay_c), G_MPS2)
            f_z = f_total * math.cos(tilt)
            scale = f_total * math.sin(tilt) / max(math.hypot(self._ax_c, self._ay_c), 1e-9)
            f_x, f_y = self._ax_c * scale, self._ay_c * scale
        f_z = max(f_z, 0.0)
        # Saturation: vertical first, the rest of the thrust for tilting.
        f_cap = self.max_thrust_now_n() / mass
        if f_z > f_cap:
            f_z, f_x, f_y = f_cap, 0.0, 0.0
        else:
            room = math.sqrt(f_cap * f_cap - f_z * f_z)
            f_h = math.hypot(f_x, f_y)
            if f_h > room:
                f_x, f_y = f_x * room / f_h, f_y * room / f_h
        if not motors_on:
            # The motors spin down with their time constant rather than stopping dead (a
            # broken vehicle stops at once).
            decay = 0.0 if self.crashed else math.exp(-dt / c.motor_tau_s)
            f_x, f_y, f_z = (decay * f for f in self._f_last)
            if f_z < 1e-3 * G_MPS2:
                f_x = f_y = f_z = 0.0
        self._f_last = (f_x, f_y, f_z)
        self.thrust_n = mass * math.sqrt(f_x * f_x + f_y * f_y + f_z * f_z)
        self.motor_command = THRUST_FULL_SCALE * self.thrust_n / c.max_thrust_n
        # Near the floor the same motor thrust lifts more (the motors and their power as
        # commanded; the air gives the gain).
        gain = ground_effect_gain(c, self.height_above_ground_m() + c.rotor_height_m)
        f_x, f_y, f_z = f_x * gain, f_y * gain, f_z * gain

        # The body tilts with its yaw estimate; in W the force turns by (yaw - yaw_est).
        fwx, fwy = _rotate(self.yaw - est.yaw_rad, f_x, f_y)
        self._integrate(dt, fwx, fwy, f_z, r_sp, motors_on, wind_mps)
        self._update_estimate(dt)
        self.battery.step(dt, self._power_w())

    def _integrate(
        self,
        dt: float,
        fwx: float,
        fwy: float,
        f_z: float,
        r_sp: float,
        motors_on: bool,
        wind: tuple[float, float, float],
    ) -> None:
        c = self.config
        # Yaw rate loop.
        if motors_on and not self.on_ground:
            wn, zeta = c.yaw_rate_wn_rad_s, c.yaw_rate_zeta
            measured = self.yaw_rate + self._gyro_bias
            self._yaw_acc += (wn * wn * (r_sp - measured) - 2.0 * zeta * wn * self._yaw_acc) * dt
            self.yaw_rate += self._yaw_acc * dt
        elif self.on_ground:
            self.yaw_rate = self._yaw_acc = 0.0
        else:
            self.yaw_rate -= self.yaw_rate * dt / _SPIN_DOWN_TAU_S
            self._yaw_acc = 0.0
        self.yaw = wrap_angle(self.yaw + self.yaw_rate * dt)

        # Attitude from the thrust direction, in the body's yaw frame.
        fbx, fby = _rotate(-self.yaw, fwx, fwy)
        prev_roll, prev_pitch = self.roll, self.pitch
        if self.crashed and self.on_ground:
            self.roll, self.pitch = math.pi / 2.0, 0.0  # lying on its side
        elif self.on_ground or (fbx == 0.0 and fby == 0.0 and f_z == 0.0):
            self.roll = self.pitch = 0.0 if self.on_ground else self.roll
        else:
            self.pitch = math.atan2(fbx, f_z)
            self.roll = math.atan2(-fby, math.hypot(fbx, f_z))
        self.roll_rate = (self.roll - prev_roll) / dt
        self.pitch_rate = (self.pitch - prev_pitch) / dt
        self.specific_force_body = (fbx, fby, f_z) if not self.on_ground else (0.0, 0.0, G_MPS2)

        if self.on_ground:
            if f_z > G_MPS2 and not self.crashed:
                self.on_ground = False  # lift-off
            else:
                self.vz = 0.0
                self._ax_c = self._ay_c = 0.0
                self._vi_bx = self._vi_by = 0.0
                self._az_c = min(self._az_c, 0.0)  # the floor holds it up: no wind-up
                if self._slide(dt):
                    return
        # The fitted responses already contain the vehicle's own drag in still air; wind adds
        # the force of air moving past it, drag_per_s * wind per unit mass.
        drag = c.drag_per_s
        ax = fwx + drag * wind[0]
        ay = fwy + drag * wind[1]
        az = f_z - G_MPS2 + drag * wind[2]
        self.vx += ax * dt
        self.vy += ay * dt
        self.vz += az * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.z += self.vz * dt
        hit = self.geometry.collision(self.x, self.y, self.z, c.body_radius_m)
        if hit is not None and not self.crashed:
            self.crash(f"hit the {hit}")
            self.vx = self.vy = 0.0
            self.vz = min(self.vz, 0.0)
        ground = self.geometry.ground_height_m(self.x, self.y)
        if self.z <= ground:
            self._touch_down(ground)

    def _slide(self, dt: float) -> bool:
        """One step on the floor: a horizontal speed left from the touchdown decays under
        Coulomb friction, mu g (the normal force taken as the weight). False if it slid off
        the surface it stood on (it is in the air again)."""
        speed = math.hypot(self.vx, self.vy)
        if speed > 0.0:
            decel = self.config.ground_friction * G_MPS2
            slowed = max(speed - decel * dt, 0.0)
            # Constant deceleration: the mean speed over the step, or the rest of the way
            # (v^2 / 2a) when it stops within it.
            dist = 0.5 * (speed + slowed) * dt if slowed > 0.0 else speed * speed / (2.0 * decel)
            x, y = self.x + self.vx * dist / speed, self.y + self.vy * dist / speed
            if self.geometry.collision(x, y, self.z, self.config.body_radius_m) is not None:
                slowed = 0.0  # it slid into something: it stops there
            else:
                self.x, self.y = x, y
            self.vx, self.vy = self.vx * slowed / speed, self.vy * slowed / speed
        ground = self.geometry.ground_height_m(self.x, self.y)
        if ground < self.z - 1e-9:
            self.on_ground = False  # off the edge of a take-off platform
            return False
        self.z = ground
        return True

    def _touch_down(self, ground: float) -> None:
        c = self.config
        down = max(-self.vz, 0.0)
        across = math.hypot(self.vx, self.vy)
        self.touchdowns.append(Touchdown(self.t_s, self.x, self.y, ground, down, across))
        if down > c.crash_speed_mps and not self.crashed:
            self.crash(f"hit the ground at {down:.2f} m/s")
        self.z = ground
        self.vz = 0.0
        if self.crashed or math.isinf(c.ground_friction):
            self.vx = self.vy = 0.0  # a broken vehicle tumbles to a stop where it fell
        self._ax_c = self._ay_c = 0.0
        self._vi_bx = self._vi_by = 0.0
        self._az_c = min(self._az_c, 0.0)
        self.on_ground = True

    def _velocity_integral(
        self, ex: float, ey: float, yaw_rad: float, dt: float
    ) -> tuple[float, float]:
        """The integral term in E, as a velocity error (I / T_i). The firmware integrates the
        body-frame velocity error (position_controller_pid.c); its output is capped with the
        tilt limit, which this cap on the term mirrors (kp * term <= 1.1 * 20 deg)."""
        bx, by = _rotate(-yaw_rad, ex, ey)
        t_i = self.config.velocity_integral_time_s
        cap = _VEL_INTEGRAL_CAP_MPS * t_i
        self._vi_bx = max(-cap, min(cap, self._vi_bx + bx * dt))
        self._vi_by = max(-cap, min(cap, self._vi_by + by * dt))
        return _rotate(yaw_rad, self._vi_bx / t_i, self._vi_by / t_i)

    def crash(self, reason: str) -> None:
        self.crashed = True
        self.crash_reason = reason

    def _power_w(self) -> float:
        return electrical_power_w(self.config, self.thrust_n)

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
