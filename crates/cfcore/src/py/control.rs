//! Bindings for the Kalman filter, the PID controller and the per-frame core.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use super::checks::{
    bool_list, boolean, count, f64_array, integer, or_default, real, real_list, string, MAX_AXES,
};
use super::frame_config::frame_core_config;
use super::guard;
use super::marker_set::{ids as id_list, placements, quads};
use super::pose::quad;
use crate::frame;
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

/// Plain data: pyo3 writes the attribute getters.
#[pyclass(module = "cfvision._cfcore", frozen, get_all)]
pub(crate) struct UpdateResult {
    accepted: bool,
    forced: bool,
    nis: f64,
}

impl From<kalman::UpdateOutcome> for UpdateResult {
    fn from(o: kalman::UpdateOutcome) -> Self {
        let kalman::UpdateOutcome {
            accepted,
            forced,
            nis,
        } = o;
        Self {
            accepted,
            forced,
            nis,
        }
    }
}

#[pymethods]
impl UpdateResult {
    fn __repr__(&self) -> String {
        format!(
            "UpdateResult(accepted={}, forced={}, nis={})",
            py_bool(self.accepted),
            py_bool(self.forced),
            self.nis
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
            Ok(self.inner.update(&values, mask.as_deref())?.into())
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
        signature = (setpoint, measurement, t_s, feedforward = None, *, integrate = None),
        text_signature = "(self, setpoint, measurement, t_s, feedforward=0.0, *, integrate=True)"
    )]
    fn step(
        &mut self,
        setpoint: &Bound<'_, PyAny>,
        measurement: &Bound<'_, PyAny>,
        t_s: &Bound<'_, PyAny>,
        feedforward: Option<&Bound<'_, PyAny>>,
        integrate: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        guard("Pid.step", || {
            let r = real("setpoint", setpoint)?;
            let y = real("measurement", measurement)?;
            let t = real("t_s", t_s)?;
            let ff = or_default("feedforward", feedforward, 0.0, real)?;
            let integrate = or_default("integrate", integrate, true, boolean)?;
            Ok(self.inner.step_integrating(r, y, t, ff, integrate)?)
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

/// The result of one frame: the scalars are plain data (pyo3 writes their getters); the
/// arrays are copied out as numpy arrays on each read.
#[pyclass(module = "cfvision._cfcore", frozen)]
pub(crate) struct FrameOutput {
    #[pyo3(get)]
    has_measurement: bool,
    #[pyo3(get)]
    accepted: bool,
    #[pyo3(get)]
    forced: bool,
    #[pyo3(get)]
    nis: f64,
    #[pyo3(get)]
    ambiguous: bool,
    #[pyo3(get)]
    reprojection_error_px: f64,
    #[pyo3(get)]
    markers_used: u32,
    measured: [f64; 4],
    state: [f64; 8],
    #[pyo3(get)]
    vx_marker_mps: f64,
    #[pyo3(get)]
    vy_marker_mps: f64,
    #[pyo3(get)]
    vx_body_mps: f64,
    #[pyo3(get)]
    vy_body_mps: f64,
    #[pyo3(get)]
    yaw_rate_rad_s: f64,
    pid: [[f64; 4]; 3],
    #[pyo3(get)]
    lost: bool,
    #[pyo3(get)]
    pose_error: String,
}

impl From<frame::FrameOutput> for FrameOutput {
    fn from(o: frame::FrameOutput) -> Self {
        // Destructured, so that a new field of the core's output cannot be forgotten here.
        let frame::FrameOutput {
            has_measurement,
            accepted,
            forced,
            nis,
            ambiguous,
            reprojection_error_px,
            markers_used,
            measured,
            state,
            vx_marker_mps,
            vy_marker_mps,
            vx_body_mps,
            vy_body_mps,
            yaw_rate_rad_s,
            pid,
            lost,
            pose_error,
        } = o;
        Self {
            has_measurement,
            accepted,
            forced,
            nis,
            ambiguous,
            reprojection_error_px,
            markers_used,
            measured,
            state,
            vx_marker_mps,
            vy_marker_mps,
            vx_body_mps,
            vy_body_mps,
            yaw_rate_rad_s,
            pid,
            lost,
            pose_error,
        }
    }
}

#[pymethods]
impl FrameOutput {
    #[getter]
    fn measured<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.measured)
    }
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.state)
    }
    #[getter]
    fn pid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let p = &self.pid;
        PyArray2::from_owned_array(py, Array2::from_shape_fn((3, 4), |(r, c)| p[r][c]))
    }
    fn __repr__(&self) -> String {
        format!(
            "FrameOutput(has_measurement={}, accepted={}, lost={}, vx_body_mps={:.4}, \
             vy_body_mps={:.4}, yaw_rate_rad_s={:.4})",
            py_bool(self.has_measurement),
            py_bool(self.accepted),
            py_bool(self.lost),
            self.vx_body_mps,
            self.vy_body_mps,
            self.yaw_rate_rad_s
        )
    }
}

#[pyclass(module = "cfvision._cfcore")]
pub(crate) struct FrameCore {
    inner: frame::FrameCore,
    /// The `FrameCoreConfig` it was built from, handed back by `config`.
    config: Py<PyAny>,
}

#[pymethods]
impl FrameCore {
    #[new]
    #[pyo3(signature = (config, *, camera_matrix, dist_coeffs, marker_length_m, lens_model = None))]
    fn new(
        config: &Bound<'_, PyAny>,
        camera_matrix: &Bound<'_, PyAny>,
        dist_coeffs: &Bound<'_, PyAny>,
        marker_length_m: &Bound<'_, PyAny>,
        lens_model: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        guard("FrameCore", || {
            let core_config = frame_core_config(
                config,
                camera_matrix,
                dist_coeffs,
                lens_model,
                marker_length_m,
            )?;
            Ok(Self {
                inner: frame::FrameCore::new(core_config)?,
                config: config.clone().unbind(),
            })
        })
    }

    #[pyo3(
        signature = (corners_px, t_capture_s, t_now_s, enable_forward = None, *, servo = None),
        text_signature = "(self, corners_px, t_capture_s, t_now_s, enable_forward=True, *, servo=True)"
    )]
    fn process(
        &mut self,
        corners_px: Option<&Bound<'_, PyAny>>,
        t_capture_s: &Bound<'_, PyAny>,
        t_now_s: &Bound<'_, PyAny>,
        enable_forward: Option<&Bound<'_, PyAny>>,
        servo: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<FrameOutput> {
        guard("FrameCore.process", || {
            let corners = corners_px.map(|c| quad("corners_px", c)).transpose()?;
            let t_capture_s = real("t_capture_s", t_capture_s)?;
            let t_now_s = real("t_now_s", t_now_s)?;
            let loops = frame::Loops::from_flags(
                or_default("servo", servo, true, boolean)?,
                or_default("enable_forward", enable_forward, true, boolean)?,
            );
            // A few microseconds of work: the GIL is kept. Releasing it would let any other
            // runnable Python thread (capture, link, log writer) hold the control loop up for
            // a switch interval (5 ms) on the way back.
            let out = self
                .inner
                .process(corners.as_ref(), t_capture_s, t_now_s, loops)?;
            Ok(out.into())
        })
    }

    #[pyo3(
        signature = (ids, corners_px, t_capture_s, t_now_s, enable_forward = None, *, servo = None),
        text_signature = "(self, ids, corners_px, t_capture_s, t_now_s, enable_forward=True, *, servo=True)"
    )]
    fn process_markers(
        &mut self,
        ids: &Bound<'_, PyAny>,
        corners_px: &Bound<'_, PyAny>,
        t_capture_s: &Bound<'_, PyAny>,
        t_now_s: &Bound<'_, PyAny>,
        enable_forward: Option<&Bound<'_, PyAny>>,
        servo: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<FrameOutput> {
        guard("FrameCore.process_markers", || {
            let ids = id_list("ids", ids)?;
            let corners = quads("corners_px", corners_px, ids.len())?;
            let t_capture_s = real("t_capture_s", t_capture_s)?;
            let t_now_s = real("t_now_s", t_now_s)?;
            let loops = frame::Loops::from_flags(
                or_default("servo", servo, true, boolean)?,
                or_default("enable_forward", enable_forward, true, boolean)?,
            );
            let out = self
                .inner
                .process_markers(&ids, &corners, t_capture_s, t_now_s, loops)?;
            Ok(out.into())
        })
    }

    fn set_marker_map(
        &mut self,
        ids: &Bound<'_, PyAny>,
        half_lengths: &Bound<'_, PyAny>,
        rotations: &Bound<'_, PyAny>,
        translations: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        guard("FrameCore.set_marker_map", || {
            let places = placements(ids, half_lengths, rotations, translations)?;
            Ok(self.inner.set_marker_map(places)?)
        })
    }

    fn set_standoff(&mut self, standoff_m: &Bound<'_, PyAny>) -> PyResult<()> {
        guard("FrameCore.set_standoff", || {
            let v = real("standoff_m", standoff_m)?;
            Ok(self.inner.set_standoff(v)?)
        })
    }

    /// The forward setpoint in use (the configuration's until set_standoff).
    #[getter]
    fn standoff_m(&self) -> f64 {
        self.inner.standoff_m()
    }

    /// The map's ids, in the order they were given.
    #[getter]
    fn marker_ids(&self) -> Vec<i64> {
        self.inner.marker_map().iter().map(|p| p.id).collect()
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The configuration it was built from.
    #[getter]
    fn config(&self, py: Python<'_>) -> Py<PyAny> {
        self.config.clone_ref(py)
    }
}
