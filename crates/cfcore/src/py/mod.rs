//! The pyo3 module `cfvision._cfcore`: argument checks, array conversion, error mapping.
//! No math lives here; each submodule binds one core module group.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::error::CoreError;

mod checks;
mod control;
mod frame_config;
mod marker_set;
mod pose;
mod render;
mod vehicle;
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

#[pymodule]
fn _cfcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("BACKEND", "rust")?;
    pose::register(m)?;
    control::register(m)?;
    marker_set::register(m)?;
    vision::register(m)?;
    render::register(m)?;
    vehicle::register(m)?;
    Ok(())
}
