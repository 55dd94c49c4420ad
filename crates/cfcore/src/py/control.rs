//! Bindings for the Kalman filter, the PID controller and the per-frame core.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::checks::{
    bool_list, boolean, count, f64_array, integer, or_default, real, real_list, string, MAX_AXES,
};
use super::guard;
use super::pose::{matrix3_to_py, quad};
use crate::frame::{self, FrameCoreConfig, LoopGains};
use crate::kalman::{self, KalmanConfig};
use crate::pid::{self, AntiWindup, PidConfig};

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<UpdateResult>()?;
    m.add_class::<PoseKalman>()?;
    m.add_class::<Pid>()?;
    m.add_class::<FrameOutput>()?;
    m.add_class::<FrameCore>()?;
    Ok(())
}

fn vector_to_py<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// nalgebra is column-major, numpy row-major: copy element by element.
fn matrix_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let arr = Array2::from_shape_fn((m.nrows(), m.ncols()), |(r, c)| m[(r, c)]);
    PyArray2::from_owned_array(py, arr)
}

// --- Kalman filter ----------------------------------------------------------------------

#[pyclass(module = "cfvision._cfcore", frozen)]
pub(crate) struct UpdateResult {
    inner: kalman::UpdateOutcome,
}

#[pymethods]
impl UpdateResult {
    #[getter]
    fn accepted(&self) -> bool {
        self.inner.accepted
    }
    #[getter]
    fn forced(&self) -> bool {
        self.inner.forced
    }
    #[getter]
    fn nis(&self) -> f64 {
        self.inner.nis
    }
    fn __repr__(&self) -> String {
        format!(
            "UpdateResult(accepted={}, forced={}, nis={})",
            py_bool(self.inner.accepted),
            py_bool(self.inner.forced),
            self.inner.nis
        )
    }
}

fn py_bool(b: bool) -> &'static str {
    if b {
        "True"
    } else {
        "False"
    }
}

#[pyclass(module = "cfvision._cfcore")]
pub(crate) struct PoseKalman {
    inner: kalman::PoseKalman,
}

#[pymethods]
impl PoseKalman {
    #[new]
    #[pyo3(
        signature = (
            n_axes, accel_noise, meas_noise, angular, gate_nis = None, max_rejections = None,
            decay_alpha = None, n_max = None, initial_var = None
        ),
        text_signature = "(n_axes, accel_noise, meas_noise, angular, gate_nis=16.0, \
                          max_rejections=3, decay_alpha=0.85, n_max=25, initial_var=1.0)"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_axes: &Bound<'_, PyAny>,
        accel_noise: &Bound<'_, PyAny>,
        meas_noise: &Bound<'_, PyAny>,
        angular: &Bound<'_, PyAny>,
        gate_nis: Option<&Bound<'_, PyAny>>,
        max_rejections: Option<&Bound<'_, PyAny>>,
        decay_alpha: Option<&Bound<'_, PyAny>>,
        n_max: Option<&Bound<'_, PyAny>>,
        initial_var: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guard("PoseKalman", || {
            // Bounded before anything is sized by it: the covariance is (2 n, 2 n).
            let n = usize::try_from(integer("n_axes", n_axes, 1, MAX_AXES)?)
                .map_err(|_| pyo3::exceptions::PyValueError::new_err("n_axes: out of range"))?;
            let config = KalmanConfig {
                accel_noise: real_list("accel_noise", accel_noise, n)?,
                meas_noise: real_list("meas_noise", meas_noise, n)?,
                angular: bool_list("angular", angular, n)?,
                gate_nis: or_default("gate_nis", gate_nis, 16.0, real)?,
                max_rejections: or_default("max_rejections", max_rejections, 3, count)?,
                decay_alpha: or_default("decay_alpha", decay_alpha, 0.85, real)?,
                n_max: or_default("n_max", n_max, 25, count)?,
                initial_var: or_default("initial_var", initial_var, 1.0, real)?,
            };
            Ok(Self {
                inner: kalman::PoseKalman::new(config)?,
            })
        })
    }

    #[pyo3(signature = (z = None))]
    fn reset(&mut self, z: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        guard("PoseKalman.reset", || {
            let n = self.inner.n_axes();
            match z {
                Some(z) if !z.is_none() => {
                    let (values, _) = f64_array("z", z, &[Some(n)])?;
                    self.inner.reset(Some(&values))?;
                }
                _ => self.inner.reset(None)?,
            }
            Ok(())
        })
    }

    fn predict(&mut self, dt_s: &Bound<'_, PyAny>) -> PyResult<()> {
        guard("PoseKalman.predict", || {
            Ok(self.inner.predict(real("dt_s", dt_s)?)?)
        })
    }

    #[pyo3(signature = (z, mask = None))]
    fn update(
        &mut self,
        z: &Bound<'_, PyAny>,
        mask: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<UpdateResult> {
        guard("PoseKalman.update", || {
            let n = self.inner.n_axes();
            let (values, _) = f64_array("z", z, &[Some(n)])?;
            let mask = mask
                .filter(|m| !m.is_none())
                .map(|m| bool_list("mask", m, n))
                .transpose()?;
            let inner = self.inner.update(&values, mask.as_deref())?;
            Ok(UpdateResult { inner })
        })
    }

    fn mark_missed(&mut self) {
        self.inner.mark_missed();
    }

    fn predicted_state<'py>(
        &self,
        py: Python<'py>,
        dt_s: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        guard("PoseKalman.predicted_state", || {
            let dt = real("dt_s", dt_s)?;
            Ok(vector_to_py(py, &self.inner.predicted_state(dt)?))
        })
    }

    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.inner.x())
    }
    #[getter(P)]
    fn p<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix_to_py(py, self.inner.p())
    }
    #[getter]
    fn initialized(&self) -> bool {
        self.inner.initialized()
    }
    #[getter]
    fn lost(&self) -> bool {
        self.inner.lost()
    }
    #[getter]
    fn coasting(&self) -> bool {
        self.inner.coasting()
    }
    #[getter]
    fn missed(&self) -> u32 {
        self.inner.missed()
    }
    #[getter]
    fn rejections(&self) -> u32 {
        self.inner.rejections()
    }
    #[getter]
    fn last_nis(&self) -> f64 {
        self.inner.last_nis()
    }
    #[getter]
    fn n_axes(&self) -> usize {
        self.inner.n_axes()
    }
    #[getter]
    fn gates(&self) -> Vec<f64> {
        self.inner.gates().to_vec()
    }
}

// --- PID ---------------------------------------------------------------------------------

#[pyclass(module = "cfvision._cfcore")]
pub(crate) struct Pid {
    inner: pid::Pid,
}

#[pymethods]
impl Pid {
    #[new]
    #[pyo3(
        signature = (
            kp, ki = None, kd = None, beta = None, derivative_tau_s = None, output_min = None,
            output_max = None, rate_limit = None, anti_windup = None, tracking_time_s = None
        ),
        text_signature = "(kp, ki=0.0, kd=0.0, beta=1.0, derivative_tau_s=0.0, \
                          output_min=-inf, output_max=inf, rate_limit=inf, \
                          anti_windup='clamp', tracking_time_s=0.0)"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(
        kp: &Bound<'_, PyAny>,
        ki: Option<&Bound<'_, PyAny>>,
        kd: Option<&Bound<'_, PyAny>>,
        beta: Option<&Bound<'_, PyAny>>,
        derivative_tau_s: Option<&Bound<'_, PyAny>>,
        output_min: Option<&Bound<'_, PyAny>>,
        output_max: Option<&Bound<'_, PyAny>>,
        rate_limit: Option<&Bound<'_, PyAny>>,
        anti_windup: Option<&Bound<'_, PyAny>>,
        tracking_time_s: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guard("Pid", || {
            let anti_windup = or_default("anti_windup", anti_windup, "clamp".into(), string)?;
            let config = PidConfig {
                kp: real("kp", kp)?,
                ki: or_default("ki", ki, 0.0, real)?,
                kd: or_default("kd", kd, 0.0, real)?,
                beta: or_default("beta", beta, 1.0, real)?,
                derivative_tau_s: or_default("derivative_tau_s", derivative_tau_s, 0.0, real)?,
                output_min: or_default("output_min", output_min, f64::NEG_INFINITY, real)?,
                output_max: or_default("output_max", output_max, f64::INFINITY, real)?,
                rate_limit: or_default("rate_limit", rate_limit, f64::INFINITY, real)?,
                anti_windup: AntiWindup::parse(&anti_windup)?,
                tracking_time_s: or_default("tracking_time_s", tracking_time_s, 0.0, real)?,
            };
            Ok(Self {
                inner: pid::Pid::new(config)?,
            })
        })
    }

    #[pyo3(
        signature = (setpoint, measurement, t_s, feedforward = None),
        text_signature = "(self, setpoint, measurement, t_s, feedforward=0.0)"
    )]
    fn step(
        &mut self,
        setpoint: &Bound<'_, PyAny>,
        measurement: &Bound<'_, PyAny>,
        t_s: &Bound<'_, PyAny>,
        feedforward: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        guard("Pid.step", || {
            let r = real("setpoint", setpoint)?;
            let y = real("measurement", measurement)?;
            let t = real("t_s", t_s)?;
            let ff = or_default("feedforward", feedforward, 0.0, real)?;
            Ok(self.inner.step(r, y, t, ff)?)
        })
    }

    fn hold(&mut self, measurement: &Bound<'_, PyAny>, t_s: &Bound<'_, PyAny>) -> PyResult<()> {
        guard("Pid.hold", || {
            let y = real("measurement", measurement)?;
            let t = real("t_s", t_s)?;
            Ok(self.inner.hold(y, t)?)
        })
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    #[getter]
    fn components(&self) -> (f64, f64, f64, f64) {
        let c = self.inner.components();
        (c.p, c.i, c.d, c.ff)
    }
    #[getter]
    fn last_output(&self) -> f64 {
        self.inner.last_output()
    }
    #[getter]
    fn integral(&self) -> f64 {
        self.inner.integral()
    }
    #[getter]
    fn tracking_time_s(&self) -> f64 {
        self.inner.tracking_time_s()
    }
}

// --- the per-frame core ----------------------------------------------------------------------

fn array4(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; 4]> {
    let (v, _) = f64_array(name, obj, &[Some(4)])?;
    Ok([v[0], v[1], v[2], v[3]])
}

fn array3(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let (v, _) = f64_array(name, obj, &[Some(3)])?;
    Ok([v[0], v[1], v[2]])
}

#[pyclass(module = "cfvision._cfcore", frozen)]
pub(crate) struct FrameOutput {
    inner: frame::FrameOutput,
}

#[pymethods]
impl FrameOutput {
    #[getter]
    fn has_measurement(&self) -> bool {
        self.inner.has_measurement
    }
    #[getter]
    fn accepted(&self) -> bool {
        self.inner.accepted
    }
    #[getter]
    fn forced(&self) -> bool {
        self.inner.forced
    }
    #[getter]
    fn nis(&self) -> f64 {
        self.inner.nis
    }
    #[getter]
    fn ambiguous(&self) -> bool {
        self.inner.ambiguous
    }
    #[getter]
    fn reprojection_error_px(&self) -> f64 {
        self.inner.reprojection_error_px
    }
    #[getter]
    fn measured<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.measured)
    }
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.state)
    }
    #[getter]
    fn vx_marker_mps(&self) -> f64 {
        self.inner.vx_marker_mps
    }
    #[getter]
    fn vy_marker_mps(&self) -> f64 {
        self.inner.vy_marker_mps
    }
    #[getter]
    fn vx_body_mps(&self) -> f64 {
        self.inner.vx_body_mps
    }
    #[getter]
    fn vy_body_mps(&self) -> f64 {
        self.inner.vy_body_mps
    }
    #[getter]
    fn yaw_rate_rad_s(&self) -> f64 {
        self.inner.yaw_rate_rad_s
    }
    #[getter]
    fn pid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let p = &self.inner.pid;
        PyArray2::from_owned_array(py, Array2::from_shape_fn((3, 4), |(r, c)| p[r][c]))
    }
    #[getter]
    fn lost(&self) -> bool {
        self.inner.lost
    }
    #[getter]
    fn pose_error(&self) -> &str {
        &self.inner.pose_error
    }
    fn __repr__(&self) -> String {
        let o = &self.inner;
        format!(
            "FrameOutput(has_measurement={}, accepted={}, lost={}, vx_body_mps={:.4}, \
             vy_body_mps={:.4}, yaw_rate_rad_s={:.4})",
            py_bool(o.has_measurement),
            py_bool(o.accepted),
            py_bool(o.lost),
            o.vx_body_mps,
            o.vy_body_mps,
            o.yaw_rate_rad_s
        )
    }
}

#[pyclass(module = "cfvision._cfcore")]
pub(crate) struct FrameCore {
    inner: frame::FrameCore,
}

#[pymethods]
impl FrameCore {
    #[new]
    #[pyo3(signature = (
        *, camera_matrix, dist_coeffs, marker_length_m, standoff_m, mount_pitch_up_rad,
        t_B_C_m, ambiguity_ratio, accel_noise, meas_noise, gate_nis, max_rejections,
        decay_alpha, n_max, initial_var, kp, ki, kd, beta, derivative_tau_s, anti_windup,
        max_speed_mps, max_yaw_rate_rad_s, max_accel_mps2, max_yaw_accel_rad_s2
    ))]
    #[allow(clippy::too_many_arguments, non_snake_case)]
    fn new(
        camera_matrix: &Bound<'_, PyAny>,
        dist_coeffs: &Bound<'_, PyAny>,
        marker_length_m: &Bound<'_, PyAny>,
        standoff_m: &Bound<'_, PyAny>,
        mount_pitch_up_rad: &Bound<'_, PyAny>,
        t_B_C_m: &Bound<'_, PyAny>,
        ambiguity_ratio: &Bound<'_, PyAny>,
        accel_noise: &Bound<'_, PyAny>,
        meas_noise: &Bound<'_, PyAny>,
        gate_nis: &Bound<'_, PyAny>,
        max_rejections: &Bound<'_, PyAny>,
        decay_alpha: &Bound<'_, PyAny>,
        n_max: &Bound<'_, PyAny>,
        initial_var: &Bound<'_, PyAny>,
        kp: &Bound<'_, PyAny>,
        ki: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        beta: &Bound<'_, PyAny>,
        derivative_tau_s: &Bound<'_, PyAny>,
        anti_windup: &Bound<'_, PyAny>,
        max_speed_mps: &Bound<'_, PyAny>,
        max_yaw_rate_rad_s: &Bound<'_, PyAny>,
        max_accel_mps2: &Bound<'_, PyAny>,
        max_yaw_accel_rad_s2: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("FrameCore", || {
            let (k, _) = f64_array("camera_matrix", camera_matrix, &[Some(3), Some(3)])?;
            let (d, _) = f64_array("dist_coeffs", dist_coeffs, &[Some(5)])?;
            let t = array3("t_B_C_m", t_B_C_m)?;
            let (kp, ki, kd) = (array3("kp", kp)?, array3("ki", ki)?, array3("kd", kd)?);
            let beta = array3("beta", beta)?;
            let tau = array3("derivative_tau_s", derivative_tau_s)?;
            let gains = |i: usize| LoopGains {
                kp: kp[i],
                ki: ki[i],
                kd: kd[i],
                beta: beta[i],
                derivative_tau_s: tau[i],
            };
            let config = FrameCoreConfig {
                camera_matrix: Matrix3::from_row_slice(&k),
                dist_coeffs: [d[0], d[1], d[2], d[3], d[4]],
                marker_length_m: real("marker_length_m", marker_length_m)?,
                standoff_m: real("standoff_m", standoff_m)?,
                mount_pitch_up_rad: real("mount_pitch_up_rad", mount_pitch_up_rad)?,
                t_b_c_m: Vector3::new(t[0], t[1], t[2]),
                ambiguity_ratio: real("ambiguity_ratio", ambiguity_ratio)?,
                accel_noise: array4("accel_noise", accel_noise)?,
                meas_noise: array4("meas_noise", meas_noise)?,
                gate_nis: real("gate_nis", gate_nis)?,
                max_rejections: count("max_rejections", max_rejections)?,
                decay_alpha: real("decay_alpha", decay_alpha)?,
                n_max: count("n_max", n_max)?,
                initial_var: real("initial_var", initial_var)?,
                gains: [gains(0), gains(1), gains(2)],
                anti_windup: AntiWindup::parse(&string("anti_windup", anti_windup)?)?,
                max_speed_mps: real("max_speed_mps", max_speed_mps)?,
                max_yaw_rate_rad_s: real("max_yaw_rate_rad_s", max_yaw_rate_rad_s)?,
                max_accel_mps2: real("max_accel_mps2", max_accel_mps2)?,
                max_yaw_accel_rad_s2: real("max_yaw_accel_rad_s2", max_yaw_accel_rad_s2)?,
            };
            Ok(Self {
                inner: frame::FrameCore::new(config)?,
            })
        })
    }

    #[pyo3(
        signature = (corners_px, t_capture_s, t_now_s, enable_forward = None),
        text_signature = "(self, corners_px, t_capture_s, t_now_s, enable_forward=True)"
    )]
    fn process(
        &mut self,
        corners_px: Option<&Bound<'_, PyAny>>,
        t_capture_s: &Bound<'_, PyAny>,
        t_now_s: &Bound<'_, PyAny>,
        enable_forward: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<FrameOutput> {
        guard("FrameCore.process", || {
            let corners = corners_px.map(|c| quad("corners_px", c)).transpose()?;
            let t_capture_s = real("t_capture_s", t_capture_s)?;
            let t_now_s = real("t_now_s", t_now_s)?;
            let enable_forward = or_default("enable_forward", enable_forward, true, boolean)?;
            // A few microseconds of work: the GIL is kept. Releasing it would let any other
            // runnable Python thread (capture, link, log writer) hold the control loop up for
            // a switch interval (5 ms) on the way back.
            let out = self
                .inner
                .process(corners.as_ref(), t_capture_s, t_now_s, enable_forward)?;
            Ok(FrameOutput { inner: out })
        })
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The constructor's keyword arguments, so that `FrameCore(**core.config)` is a copy.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.config();
        let d = PyDict::new(py);
        let per_loop = |f: fn(&LoopGains) -> f64| -> Vec<f64> { c.gains.iter().map(f).collect() };
        d.set_item("camera_matrix", matrix3_to_py(py, &c.camera_matrix))?;
        d.set_item("dist_coeffs", PyArray1::from_slice(py, &c.dist_coeffs))?;
        d.set_item("marker_length_m", c.marker_length_m)?;
        d.set_item("standoff_m", c.standoff_m)?;
        d.set_item("mount_pitch_up_rad", c.mount_pitch_up_rad)?;
        d.set_item("t_B_C_m", PyArray1::from_slice(py, c.t_b_c_m.as_slice()))?;
        d.set_item("ambiguity_ratio", c.ambiguity_ratio)?;
        d.set_item("accel_noise", PyArray1::from_slice(py, &c.accel_noise))?;
        d.set_item("meas_noise", PyArray1::from_slice(py, &c.meas_noise))?;
        d.set_item("gate_nis", c.gate_nis)?;
        d.set_item("max_rejections", c.max_rejections)?;
        d.set_item("decay_alpha", c.decay_alpha)?;
        d.set_item("n_max", c.n_max)?;
        d.set_item("initial_var", c.initial_var)?;
        d.set_item("kp", PyArray1::from_vec(py, per_loop(|g| g.kp)))?;
        d.set_item("ki", PyArray1::from_vec(py, per_loop(|g| g.ki)))?;
        d.set_item("kd", PyArray1::from_vec(py, per_loop(|g| g.kd)))?;
        d.set_item("beta", PyArray1::from_vec(py, per_loop(|g| g.beta)))?;
        d.set_item(
            "derivative_tau_s",
            PyArray1::from_vec(py, per_loop(|g| g.derivative_tau_s)),
        )?;
        d.set_item("anti_windup", c.anti_windup.name())?;
        d.set_item("max_speed_mps", c.max_speed_mps)?;
        d.set_item("max_yaw_rate_rad_s", c.max_yaw_rate_rad_s)?;
        d.set_item("max_accel_mps2", c.max_accel_mps2)?;
        d.set_item("max_yaw_accel_rad_s2", c.max_yaw_accel_rad_s2)?;
        Ok(d)
    }
}
