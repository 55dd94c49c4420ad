//! Bindings for the Kalman filter, the PID controller and the per-frame core.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::{f64_array, guard};
use crate::kalman::{self, KalmanConfig};
use crate::pid::{self, AntiWindup, PidConfig};

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<UpdateResult>()?;
    m.add_class::<PoseKalman>()?;
    m.add_class::<Pid>()?;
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

/// A non-negative integer count (u32), named on failure; Python ints only.
fn count(name: &str, value: i64) -> PyResult<u32> {
    u32::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name}: must be an integer >= 0, got {value}")))
}

/// A (n,) numpy bool array.
fn bool_array(name: &str, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<bool>> {
    let arr = obj.cast::<PyArrayDyn<bool>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a bool numpy array of shape ({n},)"
        ))
    })?;
    if arr.shape() != [n] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {n} entries (one per axis), got shape {:?}",
            arr.shape()
        )));
    }
    Ok(arr.readonly().as_array().iter().copied().collect())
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
    #[pyo3(signature = (
        n_axes, accel_noise, meas_noise, angular, gate_nis = 16.0, max_rejections = 3,
        decay_alpha = 0.85, n_max = 25, initial_var = 1.0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_axes: i64,
        accel_noise: Vec<f64>,
        meas_noise: Vec<f64>,
        angular: Vec<bool>,
        gate_nis: f64,
        max_rejections: i64,
        decay_alpha: f64,
        n_max: i64,
        initial_var: f64,
    ) -> PyResult<Self> {
        guard("PoseKalman", || {
            if n_axes < 1 {
                return Err(PyValueError::new_err(format!(
                    "n_axes: must be an integer >= 1, got {n_axes}"
                )));
            }
            if accel_noise.len() as i64 != n_axes {
                return Err(PyValueError::new_err(format!(
                    "accel_noise: expected {n_axes} entries (one per axis), got shape ({},)",
                    accel_noise.len()
                )));
            }
            let config = KalmanConfig {
                accel_noise,
                meas_noise,
                angular,
                gate_nis,
                max_rejections: count("max_rejections", max_rejections)?,
                decay_alpha,
                n_max: count("n_max", n_max)?,
                initial_var,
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
                Some(z) => {
                    let (values, _) = f64_array("z", z, &[Some(n)])?;
                    self.inner.reset(Some(&values))?;
                }
                None => self.inner.reset(None)?,
            }
            Ok(())
        })
    }

    fn predict(&mut self, dt_s: f64) -> PyResult<()> {
        guard("PoseKalman.predict", || Ok(self.inner.predict(dt_s)?))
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
            let mask = mask.map(|m| bool_array("mask", m, n)).transpose()?;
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
        dt_s: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        guard("PoseKalman.predicted_state", || {
            Ok(vector_to_py(py, &self.inner.predicted_state(dt_s)?))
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
    #[pyo3(signature = (
        kp, ki = 0.0, kd = 0.0, beta = 1.0, derivative_tau_s = 0.0,
        output_min = f64::NEG_INFINITY, output_max = f64::INFINITY, rate_limit = f64::INFINITY,
        anti_windup = "clamp", tracking_time_s = 0.0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        kp: f64,
        ki: f64,
        kd: f64,
        beta: f64,
        derivative_tau_s: f64,
        output_min: f64,
        output_max: f64,
        rate_limit: f64,
        anti_windup: &str,
        tracking_time_s: f64,
    ) -> PyResult<Self> {
        guard("Pid", || {
            let config = PidConfig {
                kp,
                ki,
                kd,
                beta,
                derivative_tau_s,
                output_min,
                output_max,
                rate_limit,
                anti_windup: AntiWindup::parse(anti_windup)?,
                tracking_time_s,
            };
            Ok(Self {
                inner: pid::Pid::new(config)?,
            })
        })
    }

    #[pyo3(signature = (setpoint, measurement, t_s, feedforward = 0.0))]
    fn step(
        &mut self,
        setpoint: f64,
        measurement: f64,
        t_s: f64,
        feedforward: f64,
    ) -> PyResult<f64> {
        guard("Pid.step", || {
            Ok(self.inner.step(setpoint, measurement, t_s, feedforward)?)
        })
    }

    fn hold(&mut self, measurement: f64, t_s: f64) -> PyResult<()> {
        guard("Pid.hold", || Ok(self.inner.hold(measurement, t_s)?))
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
