"""The twin of the core's `VehicleCore` (crates/cfcore/src/vehicle.rs): the simulated vehicle's
physics step in plain Python, the reference the Rust step is held to bit for bit
(tests/sim/test_vehicle_core.py). The model is described in `cfvision.sim.physics.vehicle`."""

from __future__ import annotations

import math
from collections import deque
from types import SimpleNamespace
from typing import Any, Protocol

from cfvision.core.twin.checks import real
from cfvision.frames import wrap_angle

G_MPS2 = 9.81
# A battery voltage at which the motors give their rated thrust, and how thrust falls with it.
_THRUST_REFERENCE_V = 4.2
# The ToF ranger samples every 25 ms; the estimator's height correction gain per sample.
_RANGE_PERIOD_S = 0.025
_RANGE_GAIN = 0.35
# The height the firmware's flow model uses at least (kalman_core/mm_flow.c).
_FLOW_HEIGHT_FLOOR_M = 0.1
# A vehicle whose motors stop spins its yaw down with this time constant.
_SPIN_DOWN_TAU_S = 0.3
# The height integrator contributes at most this vertical speed (the firmware's iLimit).
_Z_INTEGRAL_LIMIT_MPS = 0.5
# ... and integrates only near the setpoint, so a take-off step does not wind it up.
_Z_INTEGRAL_BAND_M = 0.25
# The velocity loop's integral term is capped where the firmware's output is: 1.1 times the
# 20 deg tilt limit over kp 25 deg per m/s (position_controller_pid.c, rpLimitOverhead).
_VEL_INTEGRAL_CAP_MPS = 1.1 * 20.0 / 25.0
THRUST_FULL_SCALE = 65535.0
# Normal draws one step takes at most (flow bias and noise on two axes, one range sample).
MAX_DRAWS_PER_STEP = 5
_DISABLE, _ABS, _VELOCITY = 0, 1, 2
# The parameters `_configure` takes (vehicle.rs Params), every one required.
PARAM_KEYS = (
    "mass_kg", "base_mass_kg", "camera", "camera_power_w", "electronics_power_w",
    "hover_power_w", "max_thrust_n", "max_tilt_deg", "motor_tau_s", "velocity_wn_rad_s",
    "velocity_zeta", "velocity_integral_time_s", "yaw_rate_wn_rad_s", "yaw_rate_zeta",
    "height_gain_per_s", "height_integral_per_s2", "vertical_wn_rad_s", "vertical_zeta",
    "position_gain_per_s", "max_speed_xy_mps", "max_speed_z_mps", "yaw_gain_per_s",
    "max_yaw_rate_deg_s", "attitude_tau_s", "drag_per_s", "flow_scale_error",
    "flow_noise_mps", "flow_bias_mps", "flow_bias_tau_s", "flow_min_height_m",
    "flow_height_from_estimate", "ground_effect", "rotor_radius_m", "rotor_height_m",
    "ground_effect_max_gain", "ground_friction", "range_noise_m", "range_bias_m",
    "body_radius_m", "crash_speed_mps",
)  # fmt: skip

Bounds = tuple[float, float, float, float, float, float]
Placement = tuple[float, float, float, float]
BoxTuple = tuple[Bounds, Placement | None]
Touchdown = tuple[float, float, float, float, float, float]
Crash = tuple[str, int, float]


class _PowerParams(Protocol):
    base_mass_kg: float
    hover_power_w: float
    camera: bool
    camera_power_w: float
    electronics_power_w: float


class _GroundEffectParams(Protocol):
    ground_effect: float
    ground_effect_max_gain: float
    rotor_radius_m: float


def electrical_power_w(config: _PowerParams, thrust_n: float) -> float:
    """Power drawn from the battery at total thrust `thrust_n`: motors (momentum theory,
    power ~ thrust^1.5, scaled from hovering the base mass), electronics, the camera."""
    hover_thrust_base = config.base_mass_kg * G_MPS2
    motors = config.hover_power_w * (max(thrust_n, 0.0) / hover_thrust_base) ** 1.5
    camera = config.camera_power_w if config.camera else 0.0
    return motors + config.electronics_power_w + camera


def ground_effect_gain(config: _GroundEffectParams, rotor_height_m: float) -> float:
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


class _Delay:
    """A fixed transport delay of whole steps."""

    def __init__(self, steps: int, initial: tuple[float, ...]) -> None:
        self._queue: deque[tuple[float, ...]] = deque([initial] * steps)

    def push(self, value: tuple[float, ...]) -> tuple[float, ...]:
        if not self._queue:
            return value
        self._queue.append(value)
        return self._queue.popleft()


def _to_home(p: Placement, x: float, y: float, z: float) -> tuple[float, float, float]:
    dx, dy, dz, dyaw_deg = p
    a = math.radians(dyaw_deg)
    c, s = math.cos(a), math.sin(a)
    px, py = x - dx, y - dy
    return c * px + s * py, -s * px + c * py, z - dz


def _distance_m(box: BoxTuple, x: float, y: float, z: float) -> float:
    (x0, x1, y0, y1, z0, z1), placement = box
    if placement is not None:
        x, y, z = _to_home(placement, x, y, z)
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    dz = max(z0 - z, 0.0, z - z1)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


class VehicleCore:
    """The vehicle's state (attributes as the core's) and its physics step; see the stub."""

    MAX_DRAWS_PER_STEP = MAX_DRAWS_PER_STEP

    def __init__(self, *_args: Any, **_kwargs: Any) -> None:
        self.x = self.y = self.z = 0.0
        self.vx = self.vy = self.vz = 0.0
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self._yaw_acc = 0.0
        self.on_ground = True
        self.crashed = False
        self.t_s = 0.0
        self._ax_c = self._ay_c = 0.0
        self._vi_bx = self._vi_by = 0.0
        self._f_last = (0.0, 0.0, 0.0)
        self.thrust_n = 0.0
        self.motor_command = 0.0
        self._az_c = 0.0
        self._z_integral = 0.0
        self._gyro_bias = 0.0
        self._flow_bias_x = self._flow_bias_y = 0.0
        self._flow_nx = self._flow_ny = 0.0
        self._flow_drift = (0.0, 0.0)
        self._range_timer = 0.0
        self.range_m = 0.0
        self.specific_force_body = (0.0, 0.0, 0.0)
        self.roll = self.pitch = 0.0
        self.roll_rate = self.pitch_rate = 0.0
        self._p: Any = None
        self._dt_s = 0.0
        self._vel_delay = _Delay(0, (0.0, 0.0))
        self._yaw_delay = _Delay(0, (0.0,))
        self._room = (0.0, 0.0, 0.0, 0.0)
        self._obstacles: list[BoxTuple] = []
        self._surfaces: list[BoxTuple] = []
        self._noise: deque[float] = deque()

    @property
    def dt_s(self) -> float:
        return self._dt_s

    def _configure(
        self,
        params: dict[str, float],
        dt_s: float,
        velocity_delay_steps: int,
        yaw_delay_steps: int,
    ) -> None:
        values: dict[str, float] = {}
        for key in PARAM_KEYS:
            if key not in params:
                raise ValueError(f"params: missing the key {key!r}")
            values[key] = real(f"params[{key!r}]", params[key])
        dt = real("dt_s", dt_s)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt_s: must be a positive number of seconds, got {dt}")
        self._p = SimpleNamespace(**values)
        self._dt_s = dt
        self._vel_delay = _Delay(velocity_delay_steps, (0.0, 0.0))
        self._yaw_delay = _Delay(yaw_delay_steps, (0.0,))

    def _set_geometry(
        self,
        room: tuple[float, float, float, float],
        obstacles: list[BoxTuple],
        surfaces: list[BoxTuple],
    ) -> None:
        self._room = room
        self._obstacles = list(obstacles)
        self._surfaces = list(surfaces)

    def _push_noise(self, values: list[float]) -> None:
        self._noise.extend(values)

    @property
    def _noise_left(self) -> int:
        return len(self._noise)

    def _draw(self) -> float:
        if not self._noise:
            raise RuntimeError("VehicleCore: no noise draws left")
        return self._noise.popleft()

    def _ground_height_m(self, x: float, y: float) -> float:
        height = 0.0
        for (x0, x1, y0, y1, _, z1), _placement in self._surfaces:
            if x0 <= x <= x1 and y0 <= y <= y1:
                height = max(height, z1)
        return height

    def _collision(self, x: float, y: float, z: float, radius_m: float) -> Crash | None:
        back, front, half_width, height = self._room
        if x - radius_m < back or x + radius_m > front:
            return ("wall", 0, 0.0)
        if abs(y) + radius_m > half_width:
            return ("wall", 0, 0.0)
        if z + radius_m > height:
            return ("ceiling", 0, 0.0)
        for i, box in enumerate(self._obstacles):
            if _distance_m(box, x, y, z) < radius_m:
                return ("obstacle", i, 0.0)
        return None

    def height_above_ground_m(self) -> float:
        return self.z - self._ground_height_m(self.x, self.y)

    def _step(
        self,
        estimate: Any,
        setpoint: Any,
        motors_allowed: bool,
        t_s: float,
        wind_mps: tuple[float, float, float],
        voltage_v: float,
    ) -> tuple[float, Touchdown | None, Crash | None]:
        if self._p is None:
            raise RuntimeError("VehicleCore: _configure was not called")
        if len(self._noise) < MAX_DRAWS_PER_STEP:
            raise RuntimeError(
                f"VehicleCore: {len(self._noise)} noise draws left, a step may take "
                f"{MAX_DRAWS_PER_STEP}"
            )
        self._touchdown: Touchdown | None = None
        self._crash: Crash | None = None
        c, est, dt = self._p, estimate, self._dt_s
        self.t_s = t_s
        mass = c.mass_kg
        a_max = G_MPS2 * math.tan(math.radians(c.max_tilt_deg))
        motors_on = motors_allowed and not self.crashed

        # Yaw: rate command (absolute yaw through a proportional loop), delayed.
        if setpoint.mode_yaw == _ABS:
            err = wrap_angle(math.radians(setpoint.yaw_deg) - est.yaw_rad)
            r_max = math.radians(c.max_yaw_rate_deg_s)
            r_sp = max(-r_max, min(r_max, c.yaw_gain_per_s * err))
        elif setpoint.mode_yaw == _VELOCITY:
            r_sp = math.radians(setpoint.yaw_rate_deg_s)
        else:
            r_sp = 0.0
        (r_sp,) = self._yaw_delay.push((r_sp,))

        # Horizontal: commanded acceleration in E.
        if setpoint.mode_xy == _ABS:
            vx_sp = c.position_gain_per_s * (setpoint.x_m - est.x_m) + setpoint.vx_mps
            vy_sp = c.position_gain_per_s * (setpoint.y_m - est.y_m) + setpoint.vy_mps
            speed = math.hypot(vx_sp, vy_sp)
            if speed > c.max_speed_xy_mps:
                vx_sp, vy_sp = (
                    vx_sp * c.max_speed_xy_mps / speed,
                    vy_sp * c.max_speed_xy_mps / speed,
                )
        elif setpoint.mode_xy == _VELOCITY:
            vx_sp, vy_sp = setpoint.vx_mps, setpoint.vy_mps
            if setpoint.velocity_body:
                vx_sp, vy_sp = _rotate(est.yaw_rad, vx_sp, vy_sp)
        else:
            vx_sp = vy_sp = 0.0
        vx_sp, vy_sp = self._vel_delay.push((vx_sp, vy_sp))
        if setpoint.mode_xy != _DISABLE:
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
        if setpoint.mode_z in (_ABS, _VELOCITY):
            if setpoint.mode_z == _ABS and motors_on:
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
            f_cap_now = self._max_thrust_now_n(voltage_v) / mass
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
        f_cap = self._max_thrust_now_n(voltage_v) / mass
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
        self._update_estimate(est, dt)
        return electrical_power_w(c, self.thrust_n), self._touchdown, self._crash

    def _max_thrust_now_n(self, voltage_v: float) -> float:
        m = self._p.max_thrust_n
        return min(m, m * 1.2 * voltage_v / _THRUST_REFERENCE_V)

    def _update_estimate(self, est: Any, dt: float) -> None:
        c, n = self._p, self._draw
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
        c = self._p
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
        hit = self._collision(self.x, self.y, self.z, c.body_radius_m)
        if hit is not None and not self.crashed:
            self.crashed = True
            self._crash = hit
            self.vx = self.vy = 0.0
            self.vz = min(self.vz, 0.0)
        ground = self._ground_height_m(self.x, self.y)
        if self.z <= ground:
            self._touch_down(ground)

    def _slide(self, dt: float) -> bool:
        """One step on the floor: a horizontal speed left from the touchdown decays under
        Coulomb friction, mu g (the normal force taken as the weight). False if it slid off
        the surface it stood on (it is in the air again)."""
        speed = math.hypot(self.vx, self.vy)
        if speed > 0.0:
            decel = self._p.ground_friction * G_MPS2
            slowed = max(speed - decel * dt, 0.0)
            # Constant deceleration: the mean speed over the step, or the rest of the way
            # (v^2 / 2a) when it stops within it.
            dist = 0.5 * (speed + slowed) * dt if slowed > 0.0 else speed * speed / (2.0 * decel)
            x, y = self.x + self.vx * dist / speed, self.y + self.vy * dist / speed
            if self._collision(x, y, self.z, self._p.body_radius_m) is not None:
                slowed = 0.0  # it slid into something: it stops there
            else:
                self.x, self.y = x, y
            self.vx, self.vy = self.vx * slowed / speed, self.vy * slowed / speed
        ground = self._ground_height_m(self.x, self.y)
        if ground < self.z - 1e-9:
            self.on_ground = False  # off the edge of a take-off platform
            return False
        self.z = ground
        return True

    def _touch_down(self, ground: float) -> None:
        c = self._p
        down = max(-self.vz, 0.0)
        across = math.hypot(self.vx, self.vy)
        self._touchdown = (self.t_s, self.x, self.y, ground, down, across)
        if down > c.crash_speed_mps and not self.crashed:
            self.crashed = True
            self._crash = ("ground", 0, down)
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
        t_i = self._p.velocity_integral_time_s
        cap = _VEL_INTEGRAL_CAP_MPS * t_i
        self._vi_bx = max(-cap, min(cap, self._vi_bx + bx * dt))
        self._vi_by = max(-cap, min(cap, self._vi_by + by * dt))
        return _rotate(yaw_rad, self._vi_bx / t_i, self._vi_by / t_i)


__all__ = ["VehicleCore", "electrical_power_w", "ground_effect_gain"]
