//! One physics step of the simulated Crazyflie under its on-board controllers: the closed-loop
//! responses fitted to the firmware's PID cascade, the flow-deck estimate the controllers act
//! on, ground contact and collisions (the model is `cfvision.sim.physics.vehicle`'s docstring,
//! which owns the description; this is its step, moved here because it runs 500 times a
//! simulated second).
//!
//! The arithmetic is Python's, operation for operation, so that a flight is the same to the
//! bit as the Python step it replaced gave: floats in the order Python evaluates them (no
//! reordering or fused multiply-add), `max`/`min` as Python's builtins pick (the first
//! argument on a tie or a NaN), `hypot` as CPython computes it (`py_hypot`, not libm's, which
//! differs in the last bit on about 0.2 % of inputs), `%` as Python's float modulo, and `**` as
//! libm's `pow`. The battery (state of charge and sag) stays in Python: the step takes its
//! terminal voltage and returns the electrical power drawn.

pub const G_MPS2: f64 = 9.81;
/// A battery voltage at which the motors give their rated thrust, and how thrust falls with it.
const THRUST_REFERENCE_V: f64 = 4.2;
/// The ToF ranger samples every 25 ms; the estimator's height correction gain per sample.
const RANGE_PERIOD_S: f64 = 0.025;
const RANGE_GAIN: f64 = 0.35;
/// The height the firmware's flow model uses at least (kalman_core/mm_flow.c).
const FLOW_HEIGHT_FLOOR_M: f64 = 0.1;
/// A vehicle whose motors stop spins its yaw down with this time constant.
const SPIN_DOWN_TAU_S: f64 = 0.3;
/// The height integrator contributes at most this vertical speed (the firmware's iLimit)...
const Z_INTEGRAL_LIMIT_MPS: f64 = 0.5;
/// ... and integrates only near the setpoint, so a take-off step does not wind it up.
const Z_INTEGRAL_BAND_M: f64 = 0.25;
/// The velocity loop's integral term is capped where the firmware's output is: 1.1 times the
/// 20 deg tilt limit over kp 25 deg per m/s (position_controller_pid.c, rpLimitOverhead).
const VEL_INTEGRAL_CAP_MPS: f64 = 1.1 * 20.0 / 25.0;
/// The raw motor command at full thrust (stabilizer.thrust's scale).
pub const THRUST_FULL_SCALE: f64 = 65535.0;
/// Normal draws one step takes at most (flow bias and noise on two axes, one range sample).
pub const MAX_DRAWS_PER_STEP: usize = 5;

/// The setpoint modes of the firmware's `setpoint_t` (`sim.wire.setpoint.Mode`).
pub const MODE_DISABLE: i64 = 0;
pub const MODE_ABS: i64 = 1;
pub const MODE_VELOCITY: i64 = 2;

/// `VehicleConfig`'s values the step reads (mass_kg: base plus the camera's).
#[derive(Debug, Clone, Copy, Default)]
pub struct Params {
    pub mass_kg: f64,
    pub base_mass_kg: f64,
    pub camera: bool,
    pub camera_power_w: f64,
    pub electronics_power_w: f64,
    pub hover_power_w: f64,
    pub max_thrust_n: f64,
    pub max_tilt_deg: f64,
    pub motor_tau_s: f64,
    pub velocity_wn_rad_s: f64,
    pub velocity_zeta: f64,
    pub velocity_integral_time_s: f64,
    pub yaw_rate_wn_rad_s: f64,
    pub yaw_rate_zeta: f64,
    pub height_gain_per_s: f64,
    pub height_integral_per_s2: f64,
    pub vertical_wn_rad_s: f64,
    pub vertical_zeta: f64,
    pub position_gain_per_s: f64,
    pub max_speed_xy_mps: f64,
    pub max_speed_z_mps: f64,
    pub yaw_gain_per_s: f64,
    pub max_yaw_rate_deg_s: f64,
    pub attitude_tau_s: f64,
    pub drag_per_s: f64,
    pub flow_scale_error: f64,
    pub flow_noise_mps: f64,
    pub flow_bias_mps: f64,
    pub flow_bias_tau_s: f64,
    pub flow_min_height_m: f64,
    pub flow_height_from_estimate: bool,
    pub ground_effect: f64,
    pub rotor_radius_m: f64,
    pub rotor_height_m: f64,
    pub ground_effect_max_gain: f64,
    pub ground_friction: f64,
    pub range_noise_m: f64,
    pub range_bias_m: f64,
    pub body_radius_m: f64,
    pub crash_speed_mps: f64,
}

/// What the controller is asked for (`sim.wire.setpoint.Setpoint`; modes as `MODE_*`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Setpoint {
    pub mode_xy: i64,
    pub mode_z: i64,
    pub mode_yaw: i64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub vz_mps: f64,
    pub velocity_body: bool,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    pub yaw_rate_deg_s: f64,
    pub thrust: f64,
}

/// The on-board estimate in its own frame E (`sim.physics.vehicle.OnboardEstimate`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub vz_mps: f64,
    pub yaw_rad: f64,
}

/// A moved stand's displacement (`sim.stand.StandOffset`, not STILL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub dx_m: f64,
    pub dy_m: f64,
    pub dz_m: f64,
    pub dyaw_deg: f64,
}

impl Placement {
    /// A point in W, in the stand's home frame (`StandOffset.to_home`).
    fn to_home(self, x: f64, y: f64, z: f64) -> (f64, f64, f64) {
        let a = radians(self.dyaw_deg);
        let (c, s) = (a.cos(), a.sin());
        let (px, py) = (x - self.dx_m, y - self.dy_m);
        (c * px + s * py, -s * px + c * py, z - self.dz_m)
    }
}

/// `sim.physics.geometry.Box`: bounds in W, or in a moved stand's home frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBox {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
    pub z_min_m: f64,
    pub z_max_m: f64,
    pub placement: Option<Placement>,
}

impl SimBox {
    fn distance_m(&self, x: f64, y: f64, z: f64) -> f64 {
        let (x, y, z) = match &self.placement {
            Some(p) => p.to_home(x, y, z),
            None => (x, y, z),
        };
        let dx = py_max(py_max(self.x_min_m - x, 0.0), x - self.x_max_m);
        let dy = py_max(py_max(self.y_min_m - y, 0.0), y - self.y_max_m);
        let dz = py_max(py_max(self.z_min_m - z, 0.0), z - self.z_max_m);
        (dx * dx + dy * dy + dz * dz).sqrt()
    }

    fn covers(&self, x: f64, y: f64) -> bool {
        self.x_min_m <= x && x <= self.x_max_m && self.y_min_m <= y && y <= self.y_max_m
    }
}

/// What the vehicle can touch (`sim.physics.geometry.Geometry`): the room, obstacles (by index
/// into the caller's names) and raised surfaces.
#[derive(Debug, Clone, Default)]
pub struct Geometry {
    pub back_x_m: f64,
    pub front_x_m: f64,
    pub half_width_m: f64,
    pub height_m: f64,
    pub obstacles: Vec<SimBox>,
    pub surfaces: Vec<SimBox>,
}

/// What a sphere hit (`Geometry.collision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hit {
    Wall,
    Ceiling,
    Obstacle(usize),
}

impl Geometry {
    pub fn ground_height_m(&self, x: f64, y: f64) -> f64 {
        let mut height = 0.0;
        for s in &self.surfaces {
            if s.covers(x, y) {
                height = py_max(height, s.z_max_m);
            }
        }
        height
    }

    pub fn collision(&self, x: f64, y: f64, z: f64, radius_m: f64) -> Option<Hit> {
        if x - radius_m < self.back_x_m || x + radius_m > self.front_x_m {
            return Some(Hit::Wall);
        }
        if y.abs() + radius_m > self.half_width_m {
            return Some(Hit::Wall);
        }
        if z + radius_m > self.height_m {
            return Some(Hit::Ceiling);
        }
        self.obstacles
            .iter()
            .position(|b| b.distance_m(x, y, z) < radius_m)
            .map(Hit::Obstacle)
    }
}

/// Why a step crashed the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Crash {
    Hit(Hit),
    /// Came down faster than the crash speed (m/s).
    Ground(f64),
}

/// A touchdown: time, where (W), vertical and horizontal speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub vertical_speed_mps: f64,
    pub horizontal_speed_mps: f64,
}

/// What a step reports besides the state it moved.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOut {
    /// Electrical power drawn over the step (for the battery).
    pub power_w: f64,
    pub touchdown: Option<Touchdown>,
    pub crash: Option<Crash>,
}

/// A fixed transport delay of whole steps (an empty queue passes values straight through).
#[derive(Debug, Clone, Default)]
pub struct Delay<T: Copy> {
    queue: std::collections::VecDeque<T>,
}

impl<T: Copy> Delay<T> {
    pub fn new(steps: usize, initial: T) -> Self {
        Delay {
            queue: std::iter::repeat_n(initial, steps).collect(),
        }
    }

    fn push(&mut self, value: T) -> T {
        match self.queue.pop_front() {
            None => value,
            Some(out) => {
                self.queue.push_back(value);
                out
            }
        }
    }
}

/// The simulated vehicle: its true state (W), its controllers' and sensors' internal state, its
/// parameters and what it can touch (`_cfcore.VehicleCore` in Python, the base of
/// `sim.physics.vehicle.Vehicle`).
#[derive(Debug, Clone, Default)]
pub struct VehicleCore {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub vx: f64,
    pub vy: f64,
    pub vz: f64,
    pub yaw: f64,
    pub yaw_rate: f64,
    pub yaw_acc: f64,
    pub on_ground: bool,
    pub crashed: bool,
    pub t_s: f64,
    /// Commanded horizontal acceleration in E, and the velocity loop's body-frame integral.
    pub ax_c: f64,
    pub ay_c: f64,
    pub vi_bx: f64,
    pub vi_by: f64,
    pub f_last: [f64; 3],
    pub thrust_n: f64,
    pub motor_command: f64,
    pub vel_delay: Delay<[f64; 2]>,
    pub yaw_delay: Delay<f64>,
    pub az_c: f64,
    pub z_integral: f64,
    pub gyro_bias: f64,
    pub flow_bias_x: f64,
    pub flow_bias_y: f64,
    pub flow_nx: f64,
    pub flow_ny: f64,
    pub flow_drift: [f64; 2],
    pub range_timer: f64,
    pub range_m: f64,
    pub specific_force_body: [f64; 3],
    pub roll: f64,
    pub pitch: f64,
    pub roll_rate: f64,
    pub pitch_rate: f64,
    pub params: Params,
    pub geometry: Geometry,
    pub dt_s: f64,
    /// Standard normal draws not yet taken (the caller tops them up, `noise_left`).
    pub noise: std::collections::VecDeque<f64>,
}

/// Python's `max(a, b)`: `a` unless `b` is greater (so `a` on a tie or a NaN comparison).
#[inline]
pub fn py_max(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

/// Python's `min(a, b)`.
#[inline]
pub fn py_min(a: f64, b: f64) -> f64 {
    if b < a {
        b
    } else {
        a
    }
}

/// `math.radians`: times the double nearest pi / 180, as CPython multiplies.
#[inline]
fn radians(deg: f64) -> f64 {
    deg * (std::f64::consts::PI / 180.0)
}

/// Python's float `%`: the remainder with the divisor's sign.
#[inline]
fn py_mod(a: f64, b: f64) -> f64 {
    let m = a % b;
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) {
            m + b
        } else {
            m
        }
    } else {
        0.0_f64.copysign(b)
    }
}

/// `frames.wrap_angle` as Python computes it: to [-pi, pi). Not `geometry::wrap_angle`, which
/// returns an angle already in range unchanged; Python's `(a + pi) % (2 pi) - pi` rounds it.
#[inline]
pub fn py_wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    py_mod(a + PI, 2.0 * PI) - PI
}

/// CPython 3.11's `math.hypot(x, y)` (mathmodule.c `vector_norm`: scaled by a power of two,
/// squares split exactly by Veltkamp's method, compensated sums, one correction of the root).
pub fn py_hypot(x: f64, y: f64) -> f64 {
    const T27: f64 = 134_217_729.0; // 2^27 + 1
    let (x, y) = (x.abs(), y.abs());
    if x.is_infinite() || y.is_infinite() {
        return f64::INFINITY;
    }
    if x.is_nan() || y.is_nan() {
        return f64::NAN;
    }
    let max = py_max(py_max(0.0, x), y);
    if max == 0.0 {
        return max;
    }
    let max_e = frexp_exponent(max);
    if max_e < -1023 {
        // Subnormals: scaled up into the normal range first, as CPython does.
        return f64::MIN_POSITIVE * py_hypot(x / f64::MIN_POSITIVE, y / f64::MIN_POSITIVE);
    }
    let scale = ldexp_one(-max_e);
    let (mut csum, mut frac1, mut frac2, mut frac3) = (1.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for v in [x, y] {
        let v = v * scale;
        let t = v * T27;
        let hi = t - (t - v);
        let lo = v - hi;
        let sq = hi * hi;
        let old = csum;
        csum += sq;
        frac1 += (old - csum) + sq;
        let cross = 2.0 * hi * lo;
        let old = csum;
        csum += cross;
        frac2 += (old - csum) + cross;
        frac3 += lo * lo;
    }
    let h = (csum - 1.0 + (frac1 + frac2 + frac3)).sqrt();
    let t = h * T27;
    let hi = t - (t - h);
    let lo = h - hi;
    let sq = -hi * hi;
    let old = csum;
    csum += sq;
    frac1 += (old - csum) + sq;
    let cross = -2.0 * hi * lo;
    let old = csum;
    csum += cross;
    frac2 += (old - csum) + cross;
    let lo2 = -lo * lo;
    let old = csum;
    csum += lo2;
    frac3 += (old - csum) + lo2;
    let r = csum - 1.0 + (frac1 + frac2 + frac3);
    (h + r / (2.0 * h)) / scale
}

/// The exponent e of C's `frexp` (v = m 2^e with 0.5 <= m < 1) of a positive finite v.
fn frexp_exponent(v: f64) -> i32 {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    if biased == 0 {
        // Subnormal: the exponent of its leading bit.
        let mant = bits & ((1u64 << 52) - 1);
        return -1010 - mant.leading_zeros() as i32;
    }
    biased - 1022
}

/// 2^e (C's `ldexp(1.0, e)`) for e in [-1074, 1023].
fn ldexp_one(e: i32) -> f64 {
    if e >= -1022 {
        f64::from_bits(((e + 1023) as u64) << 52)
    } else {
        f64::from_bits(1u64 << (e + 1074))
    }
}

/// libm's `pow`, as Python's `**` calls it (the exponent kept opaque so that the compiler
/// does not turn `x ** 2` into `x * x`, which rounds differently).
#[inline]
fn py_pow(x: f64, y: f64) -> f64 {
    x.powf(std::hint::black_box(y))
}

#[inline]
fn rotate(angle_rad: f64, x: f64, y: f64) -> (f64, f64) {
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    (c * x - s * y, s * x + c * y)
}

/// Power drawn from the battery at total thrust `thrust_n` (`vehicle.electrical_power_w`).
pub fn electrical_power_w(p: &Params, thrust_n: f64) -> f64 {
    let hover_thrust_base = p.base_mass_kg * G_MPS2;
    let motors = p.hover_power_w * py_pow(py_max(thrust_n, 0.0) / hover_thrust_base, 1.5);
    let camera = if p.camera { p.camera_power_w } else { 0.0 };
    motors + p.electronics_power_w + camera
}

/// Thrust in ground effect over thrust far from it (`vehicle.ground_effect_gain`).
pub fn ground_effect_gain(p: &Params, rotor_height_m: f64) -> f64 {
    let k = p.ground_effect;
    if k == 0.0 {
        return 1.0;
    }
    let cap = p.ground_effect_max_gain;
    let ratio = k * py_pow(p.rotor_radius_m / (4.0 * py_max(rotor_height_m, 1e-6)), 2.0);
    if ratio >= 1.0 - 1.0 / cap {
        return cap;
    }
    1.0 / (1.0 - ratio)
}

impl VehicleCore {
    pub fn height_above_ground_m(&self) -> f64 {
        self.z - self.geometry.ground_height_m(self.x, self.y)
    }

    fn max_thrust_now_n(&self, voltage_v: f64) -> f64 {
        let m = self.params.max_thrust_n;
        py_min(m, m * 1.2 * voltage_v / THRUST_REFERENCE_V)
    }

    /// The next standard normal draw (0 if the caller let them run out: it must not).
    fn draw(&mut self) -> f64 {
        self.noise.pop_front().unwrap_or(0.0)
    }

    /// Advances by one `dt_s` ending at `t_s` under `sp`, the controllers acting on `est`;
    /// `voltage_v` is the battery's terminal voltage now. Takes at most MAX_DRAWS_PER_STEP
    /// noise draws.
    pub fn step(
        &mut self,
        est: &mut Estimate,
        sp: &Setpoint,
        motors_allowed: bool,
        t_s: f64,
        wind: [f64; 3],
        voltage_v: f64,
    ) -> StepOut {
        let p = self.params;
        let dt = self.dt_s;
        let mut out = StepOut::default();
        self.t_s = t_s;
        let mass = p.mass_kg;
        let a_max = G_MPS2 * radians(p.max_tilt_deg).tan();
        let motors_on = motors_allowed && !self.crashed;

        // Yaw: rate command (absolute yaw through a proportional loop), delayed.
        let r_sp = if sp.mode_yaw == MODE_ABS {
            let err = py_wrap_angle(radians(sp.yaw_deg) - est.yaw_rad);
            let r_max = radians(p.max_yaw_rate_deg_s);
            py_max(-r_max, py_min(r_max, p.yaw_gain_per_s * err))
        } else if sp.mode_yaw == MODE_VELOCITY {
            radians(sp.yaw_rate_deg_s)
        } else {
            0.0
        };
        let r_sp = self.yaw_delay.push(r_sp);

        // Horizontal: commanded acceleration in E.
        let (vx_sp, vy_sp) = if sp.mode_xy == MODE_ABS {
            let vx = p.position_gain_per_s * (sp.x_m - est.x_m) + sp.vx_mps;
            let vy = p.position_gain_per_s * (sp.y_m - est.y_m) + sp.vy_mps;
            let speed = py_hypot(vx, vy);
            if speed > p.max_speed_xy_mps {
                (
                    vx * p.max_speed_xy_mps / speed,
                    vy * p.max_speed_xy_mps / speed,
                )
            } else {
                (vx, vy)
            }
        } else if sp.mode_xy == MODE_VELOCITY {
            if sp.velocity_body {
                rotate(est.yaw_rad, sp.vx_mps, sp.vy_mps)
            } else {
                (sp.vx_mps, sp.vy_mps)
            }
        } else {
            (0.0, 0.0)
        };
        let [vx_sp, vy_sp] = self.vel_delay.push([vx_sp, vy_sp]);
        if sp.mode_xy != MODE_DISABLE {
            let (wn, zeta) = (p.velocity_wn_rad_s, p.velocity_zeta);
            let (mut ex, mut ey) = (vx_sp - est.vx_mps, vy_sp - est.vy_mps);
            if p.velocity_integral_time_s > 0.0 && motors_on && !self.on_ground {
                let (ix, iy) = self.velocity_integral(ex, ey, est.yaw_rad);
                (ex, ey) = (ex + ix, ey + iy);
            }
            self.ax_c += (wn * wn * ex - 2.0 * zeta * wn * self.ax_c) * dt;
            self.ay_c += (wn * wn * ey - 2.0 * zeta * wn * self.ay_c) * dt;
        } else {
            self.vi_bx = 0.0;
            self.vi_by = 0.0;
            // Attitude mode (legacy, z-distance, level-out): tilt toward the asked angles.
            let tilt = p.max_tilt_deg;
            let fwd = G_MPS2 * radians(py_max(-tilt, py_min(tilt, -sp.pitch_deg))).tan();
            let left = -G_MPS2 * radians(py_max(-tilt, py_min(tilt, sp.roll_deg))).tan();
            let (tx, ty) = rotate(est.yaw_rad, fwd, left);
            let k = py_min(dt / p.attitude_tau_s, 1.0);
            self.ax_c += (tx - self.ax_c) * k;
            self.ay_c += (ty - self.ay_c) * k;
        }
        let a_c = py_hypot(self.ax_c, self.ay_c);
        if a_c > a_max {
            (self.ax_c, self.ay_c) = (self.ax_c * a_max / a_c, self.ay_c * a_max / a_c);
        }

        // Vertical specific force.
        let (mut f_x, mut f_y, mut f_z);
        if sp.mode_z == MODE_ABS || sp.mode_z == MODE_VELOCITY {
            let mut vz_sp;
            if sp.mode_z == MODE_ABS && motors_on {
                let err = sp.z_m - est.z_m;
                vz_sp = p.height_gain_per_s * err
                    + p.height_integral_per_s2 * self.z_integral
                    + sp.vz_mps;
                // Integrate only in the air, near the setpoint and below the speed limit (no
                // wind-up on the floor or during a long climb).
                if !self.on_ground
                    && vz_sp.abs() < p.max_speed_z_mps
                    && err.abs() < Z_INTEGRAL_BAND_M
                {
                    self.z_integral += err * dt;
                    let limit = Z_INTEGRAL_LIMIT_MPS / py_max(p.height_integral_per_s2, 1e-9);
                    self.z_integral = py_max(-limit, py_min(limit, self.z_integral));
                }
            } else {
                self.z_integral = 0.0;
                vz_sp = sp.vz_mps;
            }
            vz_sp = py_max(-p.max_speed_z_mps, py_min(p.max_speed_z_mps, vz_sp));
            let (wn, zeta) = (p.vertical_wn_rad_s, p.vertical_zeta);
            self.az_c += (wn * wn * (vz_sp - est.vz_mps) - 2.0 * zeta * wn * self.az_c) * dt;
            let f_cap_now = self.max_thrust_now_n(voltage_v) / mass;
            self.az_c = py_max(-G_MPS2, py_min(f_cap_now - G_MPS2, self.az_c));
            f_z = G_MPS2 + self.az_c;
            (f_x, f_y) = (self.ax_c, self.ay_c);
        } else {
            let thrust = p.max_thrust_n * sp.thrust / THRUST_FULL_SCALE;
            let f_total = thrust / mass;
            let tilt = py_hypot(self.ax_c, self.ay_c).atan2(G_MPS2);
            f_z = f_total * tilt.cos();
            let scale = f_total * tilt.sin() / py_max(py_hypot(self.ax_c, self.ay_c), 1e-9);
            (f_x, f_y) = (self.ax_c * scale, self.ay_c * scale);
        }
        f_z = py_max(f_z, 0.0);
        // Saturation: vertical first, the rest of the thrust for tilting.
        let f_cap = self.max_thrust_now_n(voltage_v) / mass;
        if f_z > f_cap {
            (f_z, f_x, f_y) = (f_cap, 0.0, 0.0);
        } else {
            let room = (f_cap * f_cap - f_z * f_z).sqrt();
            let f_h = py_hypot(f_x, f_y);
            if f_h > room {
                (f_x, f_y) = (f_x * room / f_h, f_y * room / f_h);
            }
        }
        if !motors_on {
            // The motors spin down with their time constant rather than stopping dead (a
            // broken vehicle stops at once).
            let decay = if self.crashed {
                0.0
            } else {
                (-dt / p.motor_tau_s).exp()
            };
            let [lx, ly, lz] = self.f_last;
            (f_x, f_y, f_z) = (decay * lx, decay * ly, decay * lz);
            if f_z < 1e-3 * G_MPS2 {
                (f_x, f_y, f_z) = (0.0, 0.0, 0.0);
            }
        }
        self.f_last = [f_x, f_y, f_z];
        self.thrust_n = mass * (f_x * f_x + f_y * f_y + f_z * f_z).sqrt();
        self.motor_command = THRUST_FULL_SCALE * self.thrust_n / p.max_thrust_n;
        // Near the floor the same motor thrust lifts more (the motors and their power as
        // commanded; the air gives the gain).
        let gain = ground_effect_gain(&p, self.height_above_ground_m() + p.rotor_height_m);
        (f_x, f_y, f_z) = (f_x * gain, f_y * gain, f_z * gain);

        // The body tilts with its yaw estimate; in W the force turns by (yaw - yaw_est).
        let (fwx, fwy) = rotate(self.yaw - est.yaw_rad, f_x, f_y);
        self.integrate([fwx, fwy, f_z], r_sp, motors_on, wind, &mut out);
        self.update_estimate(est);
        out.power_w = electrical_power_w(&p, self.thrust_n);
        out
    }

    /// The integral term in E, as a velocity error (I / T_i), of the body-frame integral the
    /// firmware keeps (position_controller_pid.c), capped as its output is.
    fn velocity_integral(&mut self, ex: f64, ey: f64, yaw_rad: f64) -> (f64, f64) {
        let (bx, by) = rotate(-yaw_rad, ex, ey);
        let t_i = self.params.velocity_integral_time_s;
        let cap = VEL_INTEGRAL_CAP_MPS * t_i;
        self.vi_bx = py_max(-cap, py_min(cap, self.vi_bx + bx * self.dt_s));
        self.vi_by = py_max(-cap, py_min(cap, self.vi_by + by * self.dt_s));
        rotate(yaw_rad, self.vi_bx / t_i, self.vi_by / t_i)
    }

    /// The yaw loop, the attitude, and the motion under force `f` (W, per unit mass).
    fn integrate(
        &mut self,
        f: [f64; 3],
        r_sp: f64,
        motors_on: bool,
        wind: [f64; 3],
        out: &mut StepOut,
    ) {
        let p = self.params;
        let dt = self.dt_s;
        let [fwx, fwy, f_z] = f;
        // Yaw rate loop.
        if motors_on && !self.on_ground {
            let (wn, zeta) = (p.yaw_rate_wn_rad_s, p.yaw_rate_zeta);
            let measured = self.yaw_rate + self.gyro_bias;
            self.yaw_acc += (wn * wn * (r_sp - measured) - 2.0 * zeta * wn * self.yaw_acc) * dt;
            self.yaw_rate += self.yaw_acc * dt;
        } else if self.on_ground {
            self.yaw_rate = 0.0;
            self.yaw_acc = 0.0;
        } else {
            self.yaw_rate -= self.yaw_rate * dt / SPIN_DOWN_TAU_S;
            self.yaw_acc = 0.0;
        }
        self.yaw = py_wrap_angle(self.yaw + self.yaw_rate * dt);

        // Attitude from the thrust direction, in the body's yaw frame.
        let (fbx, fby) = rotate(-self.yaw, fwx, fwy);
        let (prev_roll, prev_pitch) = (self.roll, self.pitch);
        if self.crashed && self.on_ground {
            (self.roll, self.pitch) = (std::f64::consts::PI / 2.0, 0.0); // lying on its side
        } else if self.on_ground || (fbx == 0.0 && fby == 0.0 && f_z == 0.0) {
            // In the air with no thrust both keep the roll (as the Python step's chained
            // assignment left them).
            let v = if self.on_ground { 0.0 } else { self.roll };
            (self.roll, self.pitch) = (v, v);
        } else {
            self.pitch = fbx.atan2(f_z);
            self.roll = (-fby).atan2(py_hypot(fbx, f_z));
        }
        self.roll_rate = (self.roll - prev_roll) / dt;
        self.pitch_rate = (self.pitch - prev_pitch) / dt;
        self.specific_force_body = if !self.on_ground {
            [fbx, fby, f_z]
        } else {
            [0.0, 0.0, G_MPS2]
        };

        if self.on_ground {
            if f_z > G_MPS2 && !self.crashed {
                self.on_ground = false; // lift-off
            } else {
                self.vz = 0.0;
                (self.ax_c, self.ay_c) = (0.0, 0.0);
                (self.vi_bx, self.vi_by) = (0.0, 0.0);
                self.az_c = py_min(self.az_c, 0.0); // the floor holds it up: no wind-up
                if self.slide() {
                    return;
                }
            }
        }
        // The fitted responses already contain the vehicle's own drag in still air; wind adds
        // the force of air moving past it, drag_per_s * wind per unit mass.
        let drag = p.drag_per_s;
        let ax = fwx + drag * wind[0];
        let ay = fwy + drag * wind[1];
        let az = f_z - G_MPS2 + drag * wind[2];
        self.vx += ax * dt;
        self.vy += ay * dt;
        self.vz += az * dt;
        self.x += self.vx * dt;
        self.y += self.vy * dt;
        self.z += self.vz * dt;
        let hit = self
            .geometry
            .collision(self.x, self.y, self.z, p.body_radius_m);
        if let Some(h) = hit {
            if !self.crashed {
                self.crashed = true;
                out.crash = Some(Crash::Hit(h));
                (self.vx, self.vy) = (0.0, 0.0);
                self.vz = py_min(self.vz, 0.0);
            }
        }
        let ground = self.geometry.ground_height_m(self.x, self.y);
        if self.z <= ground {
            self.touch_down(ground, out);
        }
    }

    /// One step on the floor: a horizontal speed left from the touchdown decays under
    /// Coulomb friction, mu g. False if it slid off the surface it stood on.
    fn slide(&mut self) -> bool {
        let p = self.params;
        let dt = self.dt_s;
        let speed = py_hypot(self.vx, self.vy);
        if speed > 0.0 {
            let decel = p.ground_friction * G_MPS2;
            let mut slowed = py_max(speed - decel * dt, 0.0);
            // Constant deceleration: the mean speed over the step, or the rest of the way
            // (v^2 / 2a) when it stops within it.
            let dist = if slowed > 0.0 {
                0.5 * (speed + slowed) * dt
            } else {
                speed * speed / (2.0 * decel)
            };
            let (x, y) = (
                self.x + self.vx * dist / speed,
                self.y + self.vy * dist / speed,
            );
            if self
                .geometry
                .collision(x, y, self.z, p.body_radius_m)
                .is_some()
            {
                slowed = 0.0; // it slid into something: it stops there
            } else {
                (self.x, self.y) = (x, y);
            }
            (self.vx, self.vy) = (self.vx * slowed / speed, self.vy * slowed / speed);
        }
        let ground = self.geometry.ground_height_m(self.x, self.y);
        if ground < self.z - 1e-9 {
            self.on_ground = false; // off the edge of a take-off platform
            return false;
        }
        self.z = ground;
        true
    }

    fn touch_down(&mut self, ground: f64, out: &mut StepOut) {
        let down = py_max(-self.vz, 0.0);
        let across = py_hypot(self.vx, self.vy);
        out.touchdown = Some(Touchdown {
            t_s: self.t_s,
            x_m: self.x,
            y_m: self.y,
            z_m: ground,
            vertical_speed_mps: down,
            horizontal_speed_mps: across,
        });
        if down > self.params.crash_speed_mps && !self.crashed {
            self.crashed = true;
            out.crash = Some(Crash::Ground(down));
        }
        self.z = ground;
        self.vz = 0.0;
        if self.crashed || self.params.ground_friction.is_infinite() {
            (self.vx, self.vy) = (0.0, 0.0); // a broken vehicle tumbles to a stop where it fell
        }
        (self.ax_c, self.ay_c) = (0.0, 0.0);
        (self.vi_bx, self.vi_by) = (0.0, 0.0);
        self.az_c = py_min(self.az_c, 0.0);
        self.on_ground = true;
    }

    /// The flow deck's velocity and the ToF ranger's height, into the on-board estimate.
    fn update_estimate(&mut self, est: &mut Estimate) {
        let p = self.params;
        let dt = self.dt_s;
        est.yaw_rad = py_wrap_angle(est.yaw_rad + (self.yaw_rate + self.gyro_bias) * dt);
        let height = self.height_above_ground_m();
        // Flow bias wanders (Ornstein-Uhlenbeck); the noise is short-correlated and grows
        // with height, as the flow deck's does.
        let a = dt / p.flow_bias_tau_s;
        let kb = p.flow_bias_mps * (2.0 * a).sqrt();
        let n = self.draw();
        self.flow_bias_x += -a * self.flow_bias_x + kb * n;
        let n = self.draw();
        self.flow_bias_y += -a * self.flow_bias_y + kb * n;
        let an = dt / 0.05;
        let sigma = p.flow_noise_mps * py_max(height, 0.1) / 0.5;
        let n = self.draw();
        self.flow_nx += -an * self.flow_nx + sigma * (2.0 * an).sqrt() * n;
        let n = self.draw();
        self.flow_ny += -an * self.flow_ny + sigma * (2.0 * an).sqrt() * n;
        let (bx, by) = if self.on_ground || height < p.flow_min_height_m {
            (0.0, 0.0)
        } else {
            let (vbx, vby) = rotate(-self.yaw, self.vx, self.vy);
            let mut scale = 1.0 + p.flow_scale_error;
            if p.flow_height_from_estimate {
                scale *= py_max(est.z_m, FLOW_HEIGHT_FLOOR_M) / py_max(height, 1e-3);
            }
            (
                vbx * scale + self.flow_drift[0] + self.flow_bias_x + self.flow_nx,
                vby * scale + self.flow_drift[1] + self.flow_bias_y + self.flow_ny,
            )
        };
        (est.vx_mps, est.vy_mps) = rotate(est.yaw_rad, bx, by);
        est.x_m += est.vx_mps * dt;
        est.y_m += est.vy_mps * dt;
        // Height: predict with the vertical velocity, correct with each ToF sample.
        est.vz_mps = self.vz;
        est.z_m += est.vz_mps * dt;
        self.range_timer += dt;
        if self.range_timer >= RANGE_PERIOD_S {
            self.range_timer -= RANGE_PERIOD_S;
            let tilt_cos = py_max(self.roll.cos() * self.pitch.cos(), 0.2);
            let n = self.draw();
            self.range_m = py_max(
                height / tilt_cos + p.range_bias_m + p.range_noise_m * n,
                0.0,
            );
            est.z_m += RANGE_GAIN * (self.range_m * tilt_cos - est.z_m);
        }
    }
}

#[cfg(test)]
mod tests;
