//! Bindings for the Kalman filter, the PID controller and the per-frame core.

use pyo3::prelude::*;

pub(super) fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
