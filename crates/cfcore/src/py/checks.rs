//! Argument checks shared by every binding: each takes the argument's name and the raw Python
//! object and returns the Rust value or an error whose message starts with that name.
//!
//! pyo3 (0.30) reports a failed conversion of a typed argument only in a note
//! ("while processing 'kp'"), not in the message, and turns an over-large int into
//! `OverflowError`; so every argument is taken as a plain object and converted here, and the
//! pure-Python twin (`cfvision/core/twin/checks.py`) applies the same rules:
//! - real numbers: int, float, bool or a numpy scalar (anything with `__float__` or
//!   `__index__`), never a str, bytes or numpy array -> `TypeError`; out of the float64 range
//!   -> `ValueError`;
//! - integers: int or a numpy integer, never bool or float -> `TypeError`; out of the stated
//!   range -> `ValueError`;
//! - booleans: bool or numpy.bool_ only;
//! - arrays: float64 numpy arrays of the stated shape, all finite; the longest axis is bounded
//!   (`MAX_POINTS`...) and the copy is reserved fallibly (`MemoryError`, never an abort).

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyOverflowError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyByteArray, PyBytes, PyFloat, PyString};

/// Most points in one (N, 2) array (undistort_points, distort_points): 16 MB in, 16 MB out.
pub(crate) const MAX_POINTS: usize = 1 << 20;
/// Most point pairs for homography_dlt: its design matrix is (2 N, 9) float64 (14 MB).
pub(crate) const MAX_DLT_POINTS: usize = 100_000;
/// Most axes of a PoseKalman: the covariance is (2 n, 2 n) float64 and an update is O(n^3).
pub(crate) const MAX_AXES: i64 = crate::kalman::MAX_AXES as i64;
/// Largest count accepted for max_rejections and n_max (any flight fits in u32 frames).
pub(crate) const MAX_COUNT: i64 = u32::MAX as i64;
/// Longest side of an image given to refine_quad (pixels).
pub(crate) const MAX_IMAGE_SIDE: usize = 1 << 16;
/// Most PoseSolution objects given to select_pose.
pub(crate) const MAX_SOLUTIONS: usize = 1 << 16;

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "an unknown object".into())
}

fn is_text_or_array(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<PyString>()
        || obj.is_instance_of::<PyBytes>()
        || obj.is_instance_of::<PyByteArray>()
        || obj.cast::<PyUntypedArray>().is_ok()
}

/// A real number (see the module doc), possibly non-finite.
pub(crate) fn real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(f.value());
    }
    if is_text_or_array(obj) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a real number, got {}",
            type_name(obj)
        )));
    }
    obj.extract::<f64>().map_err(|err| {
        if err.is_instance_of::<PyOverflowError>(obj.py()) {
            PyValueError::new_err(format!("{name}: out of the float64 range"))
        } else {
            PyTypeError::new_err(format!(
                "{name}: expected a real number, got {}",
                type_name(obj)
            ))
        }
    })
}

/// A finite real number.
pub(crate) fn finite(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    let v = real(name, obj)?;
    if !v.is_finite() {
        return Err(PyValueError::new_err(format!(
            "{name}: must be finite, got {v}"
        )));
    }
    Ok(v)
}

/// A positive finite real number.
pub(crate) fn positive(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    let v = real(name, obj)?;
    if !(v.is_finite() && v > 0.0) {
        return Err(PyValueError::new_err(format!(
            "{name}: must be positive and finite, got {v}"
        )));
    }
    Ok(v)
}

/// An integer in [lo, hi] (see the module doc).
pub(crate) fn integer(name: &str, obj: &Bound<'_, PyAny>, lo: i64, hi: i64) -> PyResult<i64> {
    if obj.is_instance_of::<PyBool>() || obj.is_instance_of::<PyFloat>() || is_text_or_array(obj) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an integer, got {}",
            type_name(obj)
        )));
    }
    let value = obj.extract::<i64>().map_err(|err| {
        if err.is_instance_of::<PyOverflowError>(obj.py()) {
            PyValueError::new_err(format!("{name}: must be an integer in [{lo}, {hi}]"))
        } else {
            PyTypeError::new_err(format!(
                "{name}: expected an integer, got {}",
                type_name(obj)
            ))
        }
    })?;
    if !(lo..=hi).contains(&value) {
        return Err(PyValueError::new_err(format!(
            "{name}: must be an integer in [{lo}, {hi}], got {value}"
        )));
    }
    Ok(value)
}

/// A count in [0, MAX_COUNT] as u32.
pub(crate) fn count(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<u32> {
    let v = integer(name, obj, 0, MAX_COUNT)?;
    u32::try_from(v).map_err(|_| PyValueError::new_err(format!("{name}: out of range, got {v}")))
}

/// A bool or numpy.bool_ (pyo3's own bool conversion accepts exactly these).
pub(crate) fn boolean(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    obj.extract::<bool>().map_err(|_| {
        PyTypeError::new_err(format!("{name}: expected a bool, got {}", type_name(obj)))
    })
}

/// `None` (or the argument left out) is `default`, anything else goes through `convert`.
pub(crate) fn or_default<T>(
    name: &str,
    obj: Option<&Bound<'_, PyAny>>,
    default: T,
    convert: impl Fn(&str, &Bound<'_, PyAny>) -> PyResult<T>,
) -> PyResult<T> {
    match obj {
        Some(o) if !o.is_none() => convert(name, o),
        _ => Ok(default),
    }
}

/// A str.
pub(crate) fn string(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<String> {
    obj.cast::<PyString>()
        .map_err(|_| {
            PyTypeError::new_err(format!("{name}: expected a str, got {}", type_name(obj)))
        })?
        .to_str()
        .map(str::to_owned)
}

/// Exactly `n` items of a list, tuple or 1-D numpy array, each converted by `item`.
fn sequence<T>(
    name: &str,
    obj: &Bound<'_, PyAny>,
    n: usize,
    what: &str,
    item: impl Fn(&str, &Bound<'_, PyAny>) -> PyResult<T>,
) -> PyResult<Vec<T>> {
    let is_seq = obj.is_instance_of::<pyo3::types::PyList>()
        || obj.is_instance_of::<pyo3::types::PyTuple>()
        || obj.cast::<PyUntypedArray>().is_ok_and(|a| a.ndim() == 1);
    if !is_seq {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a list of {n} {what}, got {}",
            type_name(obj)
        )));
    }
    let len = obj.len()?;
    if len != n {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {n} entries (one per axis), got {len}"
        )));
    }
    let mut out = Vec::new();
    out.try_reserve_exact(n)
        .map_err(|_| PyMemoryError::new_err(format!("{name}: cannot allocate {n} entries")))?;
    for (i, v) in obj.try_iter()?.enumerate() {
        out.push(item(&format!("{name}[{i}]"), &v?)?);
    }
    Ok(out)
}

/// Integers in [lo, hi] (a list, tuple or 1-D array) of any length up to `max_len`.
pub(crate) fn integer_list(
    name: &str,
    obj: &Bound<'_, PyAny>,
    max_len: usize,
    lo: i64,
    hi: i64,
) -> PyResult<Vec<i64>> {
    let is_seq = obj.is_instance_of::<pyo3::types::PyList>()
        || obj.is_instance_of::<pyo3::types::PyTuple>()
        || obj.cast::<PyUntypedArray>().is_ok_and(|a| a.ndim() == 1);
    if !is_seq {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a list of integers, got {}",
            type_name(obj)
        )));
    }
    let len = obj.len()?;
    if len > max_len {
        return Err(PyValueError::new_err(format!(
            "{name}: {len} entries, at most {max_len} are accepted"
        )));
    }
    sequence(name, obj, len, "integers", |n, v| integer(n, v, lo, hi))
}

/// `n` real numbers (a list, tuple or 1-D array), possibly non-finite.
pub(crate) fn real_list(name: &str, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<f64>> {
    sequence(name, obj, n, "real numbers", real)
}

/// `n` booleans (a list, tuple or 1-D array).
pub(crate) fn bool_list(name: &str, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<bool>> {
    sequence(name, obj, n, "bools", boolean)
}

/// Reads a float64 numpy array of the given shape (`None` = any length on that axis, at most
/// `max_len`) into a row-major `Vec<f64>`, returning it with its shape. Errors name the
/// argument: `TypeError` for a non-array or wrong dtype, `ValueError` for a wrong shape, a
/// too long axis or a non-finite value, `MemoryError` if the copy cannot be allocated.
pub(crate) fn f64_array_max(
    name: &str,
    obj: &Bound<'_, PyAny>,
    shape: &[Option<usize>],
    max_len: usize,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let arr = obj.cast::<PyArrayDyn<f64>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a float64 numpy array of shape {}, got {}",
            fmt_shape(shape),
            describe(obj)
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
    if let Some((axis, d)) = dims
        .iter()
        .zip(shape)
        .enumerate()
        .find_map(|(i, (d, want))| (want.is_none() && *d > max_len).then_some((i, *d)))
    {
        return Err(PyValueError::new_err(format!(
            "{name}: axis {axis} has {d} entries, at most {max_len} are accepted"
        )));
    }
    let total: usize = dims.iter().product();
    let mut values: Vec<f64> = Vec::new();
    values.try_reserve_exact(total).map_err(|_| {
        PyMemoryError::new_err(format!("{name}: cannot allocate a copy of {total} values"))
    })?;
    let ro = arr.readonly();
    values.extend(ro.as_array().iter().copied());
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: must be finite, element {i} is {}",
            values[i]
        )));
    }
    Ok((values, dims))
}

/// `f64_array_max` for fixed shapes (and axes of any length up to MAX_POINTS).
pub(crate) fn f64_array(
    name: &str,
    obj: &Bound<'_, PyAny>,
    shape: &[Option<usize>],
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    f64_array_max(name, obj, shape, MAX_POINTS)
}

fn describe(obj: &Bound<'_, PyAny>) -> String {
    match obj.cast::<PyUntypedArray>() {
        Ok(a) => {
            let dtype = a
                .dtype()
                .str()
                .map(|s| s.to_string())
                .unwrap_or_else(|_| "?".into());
            format!("dtype {dtype} shape {:?}", a.shape())
        }
        Err(_) => type_name(obj),
    }
}

fn fmt_shape(shape: &[Option<usize>]) -> String {
    let parts: Vec<String> = shape
        .iter()
        .map(|d| d.map_or("N".to_string(), |v| v.to_string()))
        .collect();
    format!("({})", parts.join(", "))
}
