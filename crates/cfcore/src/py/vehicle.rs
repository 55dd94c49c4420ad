//! Bindings for `vehicle`: `VehicleCore`, the base class of the simulator's
//! `sim.physics.vehicle.Vehicle`, which keeps the configuration, battery, geometry objects and
//! touchdown list in Python and the state and the step here.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::checks::real;
use super::guard;
use crate::vehicle::{
    Crash, Delay, Estimate, Geometry, Hit, Params, Placement, Setpoint, SimBox, VehicleCore,
    MAX_DRAWS_PER_STEP,
};

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVehicleCore>()?;
    Ok(())
}

/// `_cfcore.VehicleCore`: the core's `VehicleCore`, each state field an attribute.
#[pyclass(name = "VehicleCore", subclass, module = "cfvision._cfcore")]
pub(crate) struct PyVehicleCore {
    core: VehicleCore,
}

/// The `#[pymethods]` block: a getter and a setter per listed state field (Python name: type
/// = field, getter and setter names), then the methods given.
macro_rules! vehicle_methods {
    (
        fields { $( $py:ident : $ty:ty = $field:ident, $get:ident, $set:ident; )* }
        methods { $($methods:tt)* }
    ) => {
        #[pymethods]
        impl PyVehicleCore {
            $(
                #[getter($py)]
                fn $get(&self) -> $ty {
                    self.core.$field
                }

                #[setter($py)]
                fn $set(&mut self, value: $ty) {
                    self.core.$field = value;
                }
            )*
            $($methods)*
        }
    };
}

/// Bounds (x_min, x_max, y_min, y_max, z_min, z_max) and an optional placement (dx, dy, dz,
/// dyaw_deg).
type BoxTuple = ((f64, f64, f64, f64, f64, f64), Option<(f64, f64, f64, f64)>);
/// What `_step` reports: power drawn, a touchdown (t, x, y, z, vertical and horizontal
/// speed) and a crash (what: "wall", "ceiling", "obstacle" (its index) or "ground" (speed)).
type StepReport = (
    f64,
    Option<(f64, f64, f64, f64, f64, f64)>,
    Option<(&'static str, usize, f64)>,
);

fn sim_box(b: &BoxTuple) -> SimBox {
    let ((x0, x1, y0, y1, z0, z1), placement) = *b;
    SimBox {
        x_min_m: x0,
        x_max_m: x1,
        y_min_m: y0,
        y_max_m: y1,
        z_min_m: z0,
        z_max_m: z1,
        placement: placement.map(|(dx_m, dy_m, dz_m, dyaw_deg)| Placement {
            dx_m,
            dy_m,
            dz_m,
            dyaw_deg,
        }),
    }
}

fn read_estimate(est: &Bound<'_, PyAny>) -> PyResult<Estimate> {
    let py = est.py();
    Ok(Estimate {
        x_m: est.getattr(intern!(py, "x_m"))?.extract()?,
        y_m: est.getattr(intern!(py, "y_m"))?.extract()?,
        z_m: est.getattr(intern!(py, "z_m"))?.extract()?,
        vx_mps: est.getattr(intern!(py, "vx_mps"))?.extract()?,
        vy_mps: est.getattr(intern!(py, "vy_mps"))?.extract()?,
        vz_mps: est.getattr(intern!(py, "vz_mps"))?.extract()?,
        yaw_rad: est.getattr(intern!(py, "yaw_rad"))?.extract()?,
    })
}

fn write_estimate(est: &Bound<'_, PyAny>, e: &Estimate, before: &Estimate) -> PyResult<()> {
    let py = est.py();
    // Only what changed: a setattr on a dataclass costs more than the comparison.
    let fields = [
        (intern!(py, "x_m"), e.x_m, before.x_m),
        (intern!(py, "y_m"), e.y_m, before.y_m),
        (intern!(py, "z_m"), e.z_m, before.z_m),
        (intern!(py, "vx_mps"), e.vx_mps, before.vx_mps),
        (intern!(py, "vy_mps"), e.vy_mps, before.vy_mps),
        (intern!(py, "vz_mps"), e.vz_mps, before.vz_mps),
        (intern!(py, "yaw_rad"), e.yaw_rad, before.yaw_rad),
    ];
    for (name, now, was) in fields {
        if now.to_bits() != was.to_bits() {
            est.setattr(name, now)?;
        }
    }
    Ok(())
}

fn read_setpoint(sp: &Bound<'_, PyAny>) -> PyResult<Setpoint> {
    let py = sp.py();
    let f = |name: &Bound<'_, pyo3::types::PyString>| -> PyResult<f64> {
        sp.getattr(name)?.extract::<f64>()
    };
    let mode = |name: &Bound<'_, pyo3::types::PyString>| -> PyResult<i64> {
        sp.getattr(name)?.extract::<i64>()
    };
    Ok(Setpoint {
        mode_xy: mode(intern!(py, "mode_xy"))?,
        mode_z: mode(intern!(py, "mode_z"))?,
        mode_yaw: mode(intern!(py, "mode_yaw"))?,
        x_m: f(intern!(py, "x_m"))?,
        y_m: f(intern!(py, "y_m"))?,
        z_m: f(intern!(py, "z_m"))?,
        vx_mps: f(intern!(py, "vx_mps"))?,
        vy_mps: f(intern!(py, "vy_mps"))?,
        vz_mps: f(intern!(py, "vz_mps"))?,
        velocity_body: sp.getattr(intern!(py, "velocity_body"))?.is_truthy()?,
        roll_deg: f(intern!(py, "roll_deg"))?,
        pitch_deg: f(intern!(py, "pitch_deg"))?,
        yaw_deg: f(intern!(py, "yaw_deg"))?,
        yaw_rate_deg_s: f(intern!(py, "yaw_rate_deg_s"))?,
        thrust: f(intern!(py, "thrust"))?,
    })
}

vehicle_methods! {
    fields {
        x: f64 = x, get_x, set_x;
        y: f64 = y, get_y, set_y;
        z: f64 = z, get_z, set_z;
        vx: f64 = vx, get_vx, set_vx;
        vy: f64 = vy, get_vy, set_vy;
        vz: f64 = vz, get_vz, set_vz;
        yaw: f64 = yaw, get_yaw, set_yaw;
        yaw_rate: f64 = yaw_rate, get_yaw_rate, set_yaw_rate;
        _yaw_acc: f64 = yaw_acc, get_yaw_acc, set_yaw_acc;
        on_ground: bool = on_ground, get_on_ground, set_on_ground;
        crashed: bool = crashed, get_crashed, set_crashed;
        t_s: f64 = t_s, get_t_s, set_t_s;
        _ax_c: f64 = ax_c, get_ax_c, set_ax_c;
        _ay_c: f64 = ay_c, get_ay_c, set_ay_c;
        _vi_bx: f64 = vi_bx, get_vi_bx, set_vi_bx;
        _vi_by: f64 = vi_by, get_vi_by, set_vi_by;
        thrust_n: f64 = thrust_n, get_thrust_n, set_thrust_n;
        motor_command: f64 = motor_command, get_motor_command, set_motor_command;
        _az_c: f64 = az_c, get_az_c, set_az_c;
        _z_integral: f64 = z_integral, get_z_integral, set_z_integral;
        _gyro_bias: f64 = gyro_bias, get_gyro_bias, set_gyro_bias;
        _flow_bias_x: f64 = flow_bias_x, get_flow_bias_x, set_flow_bias_x;
        _flow_bias_y: f64 = flow_bias_y, get_flow_bias_y, set_flow_bias_y;
        _flow_nx: f64 = flow_nx, get_flow_nx, set_flow_nx;
        _flow_ny: f64 = flow_ny, get_flow_ny, set_flow_ny;
        _range_timer: f64 = range_timer, get_range_timer, set_range_timer;
        range_m: f64 = range_m, get_range_m, set_range_m;
        roll: f64 = roll, get_roll, set_roll;
        pitch: f64 = pitch, get_pitch, set_pitch;
        roll_rate: f64 = roll_rate, get_roll_rate, set_roll_rate;
        pitch_rate: f64 = pitch_rate, get_pitch_rate, set_pitch_rate;
    }
    methods {
    /// Normal draws one step may take: `_step` refuses with fewer left (top them up first).
    #[classattr]
    const MAX_DRAWS_PER_STEP: usize = MAX_DRAWS_PER_STEP;

    /// A vehicle at rest at the origin; the subclass's `__init__` configures it (the
    /// arguments are the subclass's, ignored here).
    #[new]
    #[pyo3(signature = (*_args, **_kwargs))]
    fn py_new(_args: &Bound<'_, PyTuple>, _kwargs: Option<&Bound<'_, PyDict>>) -> Self {
        PyVehicleCore {
            core: VehicleCore {
                on_ground: true,
                ..Default::default()
            },
        }
    }

    /// Sets the parameters (a mapping holding every `Params` field by name), the step and
    /// the transport delays in steps.
    fn _configure(
        &mut self,
        params: &Bound<'_, PyDict>,
        dt_s: &Bound<'_, PyAny>,
        velocity_delay_steps: usize,
        yaw_delay_steps: usize,
    ) -> PyResult<()> {
        guard("VehicleCore._configure", || {
            let get = |key: &str| -> PyResult<f64> {
                let item = params.get_item(key)?.ok_or_else(|| {
                    PyValueError::new_err(format!("params: missing the key {key:?}"))
                })?;
                real(&format!("params[{key:?}]"), &item)
            };
            let flag = |key: &str| -> PyResult<bool> { Ok(get(key)? != 0.0) };
            self.core.params = Params {
                mass_kg: get("mass_kg")?,
                base_mass_kg: get("base_mass_kg")?,
                camera: flag("camera")?,
                camera_power_w: get("camera_power_w")?,
                electronics_power_w: get("electronics_power_w")?,
                hover_power_w: get("hover_power_w")?,
                max_thrust_n: get("max_thrust_n")?,
                max_tilt_deg: get("max_tilt_deg")?,
                motor_tau_s: get("motor_tau_s")?,
                velocity_wn_rad_s: get("velocity_wn_rad_s")?,
                velocity_zeta: get("velocity_zeta")?,
                velocity_integral_time_s: get("velocity_integral_time_s")?,
                yaw_rate_wn_rad_s: get("yaw_rate_wn_rad_s")?,
                yaw_rate_zeta: get("yaw_rate_zeta")?,
                height_gain_per_s: get("height_gain_per_s")?,
                height_integral_per_s2: get("height_integral_per_s2")?,
                vertical_wn_rad_s: get("vertical_wn_rad_s")?,
                vertical_zeta: get("vertical_zeta")?,
                position_gain_per_s: get("position_gain_per_s")?,
                max_speed_xy_mps: get("max_speed_xy_mps")?,
                max_speed_z_mps: get("max_speed_z_mps")?,
                yaw_gain_per_s: get("yaw_gain_per_s")?,
                max_yaw_rate_deg_s: get("max_yaw_rate_deg_s")?,
                attitude_tau_s: get("attitude_tau_s")?,
                drag_per_s: get("drag_per_s")?,
                flow_scale_error: get("flow_scale_error")?,
                flow_noise_mps: get("flow_noise_mps")?,
                flow_bias_mps: get("flow_bias_mps")?,
                flow_bias_tau_s: get("flow_bias_tau_s")?,
                flow_min_height_m: get("flow_min_height_m")?,
                flow_height_from_estimate: flag("flow_height_from_estimate")?,
                ground_effect: get("ground_effect")?,
                rotor_radius_m: get("rotor_radius_m")?,
                rotor_height_m: get("rotor_height_m")?,
                ground_effect_max_gain: get("ground_effect_max_gain")?,
                ground_friction: get("ground_friction")?,
                range_noise_m: get("range_noise_m")?,
                range_bias_m: get("range_bias_m")?,
                body_radius_m: get("body_radius_m")?,
                crash_speed_mps: get("crash_speed_mps")?,
            };
            let dt = real("dt_s", dt_s)?;
            if !(dt.is_finite() && dt > 0.0) {
                return Err(PyValueError::new_err(format!(
                    "dt_s: must be a positive number of seconds, got {dt}"
                )));
            }
            self.core.dt_s = dt;
            self.core.vel_delay = Delay::new(velocity_delay_steps, [0.0, 0.0]);
            self.core.yaw_delay = Delay::new(yaw_delay_steps, 0.0);
            Ok(())
        })
    }

    /// What the vehicle can touch: the room (back_x, front_x, half_width, height), the
    /// obstacles and the raised surfaces, each ((x_min, x_max, y_min, y_max, z_min, z_max),
    /// placement (dx, dy, dz, dyaw_deg) or None).
    fn _set_geometry(
        &mut self,
        room: (f64, f64, f64, f64),
        obstacles: Vec<BoxTuple>,
        surfaces: Vec<BoxTuple>,
    ) {
        self.core.geometry = Geometry {
            back_x_m: room.0,
            front_x_m: room.1,
            half_width_m: room.2,
            height_m: room.3,
            obstacles: obstacles.iter().map(sim_box).collect(),
            surfaces: surfaces.iter().map(sim_box).collect(),
        };
    }

    /// Standard normal draws for the steps to take, in order.
    fn _push_noise(&mut self, values: Vec<f64>) {
        self.core.noise.extend(values);
    }

    /// Draws not taken yet.
    #[getter]
    fn _noise_left(&self) -> usize {
        self.core.noise.len()
    }

    /// The next draw (the constructor's: biases fixed per flight).
    fn _draw(&mut self) -> PyResult<f64> {
        self.core.noise
            .pop_front()
            .ok_or_else(|| PyRuntimeError::new_err("VehicleCore: no noise draws left"))
    }

    /// One step of `dt_s` ending at `t_s` under `setpoint` (a `Setpoint`), the controllers
    /// acting on `estimate` (an `OnboardEstimate`, updated in place); `voltage_v`: the
    /// battery's terminal voltage. Returns (power W, touchdown or None, crash or None).
    #[pyo3(signature = (estimate, setpoint, motors_allowed, t_s, wind_mps, voltage_v))]
    fn _step(
        slf: &Bound<'_, Self>,
        estimate: &Bound<'_, PyAny>,
        setpoint: &Bound<'_, PyAny>,
        motors_allowed: bool,
        t_s: f64,
        wind_mps: (f64, f64, f64),
        voltage_v: f64,
    ) -> PyResult<StepReport> {
        guard("VehicleCore._step", || {
            // The Python objects are read before the vehicle is borrowed and written after:
            // while it is borrowed no Python code runs, so another thread (the simulator's
            // server reading its state) never finds it borrowed.
            let sp = read_setpoint(setpoint)?;
            let before = read_estimate(estimate)?;
            let mut est = before;
            let (wx, wy, wz) = wind_mps;
            let out = {
                let mut this = slf.try_borrow_mut()?;
                if this.core.dt_s <= 0.0 {
                    return Err(PyRuntimeError::new_err(
                        "VehicleCore: _configure was not called",
                    ));
                }
                if this.core.noise.len() < MAX_DRAWS_PER_STEP {
                    return Err(PyRuntimeError::new_err(format!(
                        "VehicleCore: {} noise draws left, a step may take {MAX_DRAWS_PER_STEP}",
                        this.core.noise.len()
                    )));
                }
                let (core, wind) = (&mut this.core, [wx, wy, wz]);
                core.step(&mut est, &sp, motors_allowed, t_s, wind, voltage_v)
            };
            write_estimate(estimate, &est, &before)?;
            let touchdown = out.touchdown.map(|t| {
                (
                    t.t_s,
                    t.x_m,
                    t.y_m,
                    t.z_m,
                    t.vertical_speed_mps,
                    t.horizontal_speed_mps,
                )
            });
            let crash = out.crash.map(|c| match c {
                Crash::Hit(Hit::Wall) => ("wall", 0, 0.0),
                Crash::Hit(Hit::Ceiling) => ("ceiling", 0, 0.0),
                Crash::Hit(Hit::Obstacle(i)) => ("obstacle", i, 0.0),
                Crash::Ground(speed) => ("ground", 0, speed),
            });
            Ok((out.power_w, touchdown, crash))
        })
    }

    /// Height of the body above the surface below it (m).
    fn height_above_ground_m(&self) -> f64 {
        self.core.height_above_ground_m()
    }

    /// Last force per unit mass (fx, fy, fz) in the estimator's frame, before ground effect.
    #[getter]
    fn _f_last(&self) -> (f64, f64, f64) {
        let [a, b, c] = self.core.f_last;
        (a, b, c)
    }

    #[setter(_f_last)]
    fn set_f_last(&mut self, v: (f64, f64, f64)) {
        self.core.f_last = [v.0, v.1, v.2];
    }

    /// The flow deck's steady drift (m/s, body frame).
    #[getter]
    fn _flow_drift(&self) -> (f64, f64) {
        (self.core.flow_drift[0], self.core.flow_drift[1])
    }

    #[setter(_flow_drift)]
    fn set_flow_drift(&mut self, v: (f64, f64)) {
        self.core.flow_drift = [v.0, v.1];
    }

    /// Last specific force in the body frame (for the acc.* logs).
    #[getter]
    fn specific_force_body(&self) -> (f64, f64, f64) {
        let [a, b, c] = self.core.specific_force_body;
        (a, b, c)
    }

    #[setter]
    fn set_specific_force_body(&mut self, v: (f64, f64, f64)) {
        self.core.specific_force_body = [v.0, v.1, v.2];
    }

    /// The step (s).
    #[getter]
    fn dt_s(&self) -> f64 {
        self.core.dt_s
    }
}
}
