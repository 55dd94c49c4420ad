//! The pyo3 module `cfvision._cfcore`: argument checks, array conversion, error mapping.
//! No math lives here; each submodule binds one core module group.

use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::error::CoreError;

mod control;
mod pose;
mod vision;

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> PyErr {
        PyValueError::new_err(err.to_string())
    }
}

/// Runs `f`, turning a Rust panic into a Python `RuntimeError` so that pyo3's
/// `PanicException` (not an `Exception` subclass) never reaches a caller.
pub(crate) fn guard<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PyRuntimeError::new_err(format!(
                "internal error in cfcore {what}: {msg}"
            )))
        }
    }
}

/// Reads a float64 numpy array of the given shape (`None` = any length on that axis) into a
/// row-major `Vec<f64>`, returning it with its shape. Errors name the argument:
/// `TypeError` for a non-array or wrong dtype, `ValueError` for a wrong shape or a non-finite
/// value.
pub(crate) fn f64_array(
    name: &str,
    obj: &Bound<'_, PyAny>,
    shape: &[Option<usize>],
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let arr = obj.cast::<PyArrayDyn<f64>>().map_err(|_| {
        let got = describe(obj);
        PyTypeError::new_err(format!(
            "{name}: expected a float64 numpy array of shape {}, got {got}",
            fmt_shape(shape)
        ))
    })?;
    let dims = arr.shape().to_vec();
    let shape_ok = dims.len() == shape.len()
        && dims
            .iter()
            .zip(shape)
            .all(|(d, want)| want.is_none_or(|w| w == *d));
    if !shape_ok {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {}, got {:?}",
            fmt_shape(shape),
            dims
        )));
    }
    let ro = arr.readonly();
    let values: Vec<f64> = ro.as_array().iter().copied().collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: must be finite, element {i} is {}",
            values[i]
        )));
    }
    Ok((values, dims))
}

fn describe(obj: &Bound<'_, PyAny>) -> String {
    let dtype = obj
        .getattr("dtype")
        .and_then(|d| d.str())
        .map(|s| s.to_string());
    let shape = obj
        .getattr("shape")
        .and_then(|s| s.str())
        .map(|s| s.to_string());
    match (dtype, shape) {
        (Ok(d), Ok(s)) => format!("dtype {d} shape {s}"),
        _ => obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "an unknown object".into()),
    }
}

fn fmt_shape(shape: &[Option<usize>]) -> String {
    let parts: Vec<String> = shape
        .iter()
        .map(|d| d.map_or("N".to_string(), |v| v.to_string()))
        .collect();
    format!("({})", parts.join(", "))
}

/// Checks a scalar is finite (and positive when asked), naming it on failure.
pub(crate) fn finite_scalar(name: &str, value: f64, positive: bool) -> PyResult<f64> {
    if !value.is_finite() || (positive && value <= 0.0) {
        let need = if positive {
            "positive and finite"
        } else {
            "finite"
        };
        return Err(PyValueError::new_err(format!(
            "{name}: must be {need}, got {value}"
        )));
    }
    Ok(value)
}

#[pymodule]
fn _cfcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("BACKEND", "rust")?;
    pose::register(m)?;
    control::register(m)?;
    vision::register(m)?;
    Ok(())
}
