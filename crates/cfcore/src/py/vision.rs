//! Bindings for quad refinement.

use nalgebra::Matrix3;
use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::checks::{boolean, f64_array, or_default, positive, MAX_IMAGE_SIDE};
use super::guard;
use crate::geometry::{CameraModel, LensDistortion};
use crate::refine::{self, sampling, GrayImage, RefineConfig, RefineOutput};

/// The outcome of `refine_quad`.
#[pyclass(name = "RefineResult", module = "cfvision._cfcore", frozen)]
pub struct PyRefineResult {
    inner: RefineOutput,
}

#[pymethods]
impl PyRefineResult {
    /// (4, 2) refined corners, same order as given (the rough ones when not ok).
    #[getter]
    fn corners<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = self.inner.corners.as_flattened().to_vec();
        let arr = Array2::from_shape_vec((4, 2), flat)
            .map_err(|e| PyValueError::new_err(format!("corners: {e}")))?;
        Ok(arr.into_pyarray(py))
    }

    #[getter]
    fn ok(&self) -> bool {
        self.inner.ok()
    }

    /// (4,) RMS distance of each edge's inlier points from its fitted line, pixels.
    #[getter]
    fn edge_rms_px<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.inner.edge_rms_px.to_vec()).into_pyarray(py)
    }

    /// (4,) number of inlier points of each edge's final line fit.
    #[getter]
    fn edge_points<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let counts: Vec<i64> = self
            .inner
            .edge_points
            .iter()
            .map(|&n| i64::try_from(n).unwrap_or(i64::MAX))
            .collect();
        Array1::from(counts).into_pyarray(py)
    }

    /// Either "lines" (straight whole edges) or "curves" (curved edges near each corner, for a
    /// corner beyond or close to the lens model's fold).
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }

    /// "ok", or why the refinement was refused.
    #[getter]
    fn reason(&self) -> String {
        self.inner.status.describe()
    }

    fn __repr__(&self) -> String {
        format!(
            "RefineResult(ok={}, method={:?}, reason={:?}, edge_rms_px={:?})",
            self.inner.ok(),
            self.inner.method.name(),
            self.inner.status.describe(),
            self.inner.edge_rms_px
        )
    }
}

fn lens_from_args(
    camera_matrix: Option<&Bound<'_, PyAny>>,
    dist_coeffs: Option<&Bound<'_, PyAny>>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<CameraModel>> {
    match (camera_matrix, dist_coeffs) {
        (None, None) => {
            if lens_model.is_some_and(|m| !m.is_none()) {
                return Err(PyValueError::new_err(
                    "lens_model: given without camera_matrix and dist_coeffs",
                ));
            }
            Ok(None)
        }
        (Some(k), d) => {
            let (kv, _) = f64_array("camera_matrix", k, &[Some(3), Some(3)])?;
            let km = Matrix3::from_row_slice(&kv);
            let lens = match d {
                Some(d) => super::pose::lens(d, lens_model)?,
                None => LensDistortion::Brown5([0.0; 5]),
            };
            Ok(Some(CameraModel::with_lens(&km, lens)?))
        }
        (None, Some(_)) => Err(PyValueError::new_err(
            "dist_coeffs: given without camera_matrix",
        )),
    }
}

/// The (H, W) uint8, C-contiguous image argument (refine_quad, sample_quad).
fn gray_array<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let untyped = image
        .cast::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err("image: expected a 2-D uint8 numpy array (H, W)"))?;
    // The dtype's name only for the message: str() of a dtype is a call into Python.
    let dtype = || {
        untyped
            .dtype()
            .str()
            .map(|s| s.to_string())
            .unwrap_or_else(|_| "?".into())
    };
    if !untyped.dtype().is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(PyTypeError::new_err(format!(
            "image: expected dtype uint8, got {}",
            dtype()
        )));
    }
    if untyped.ndim() != 2 {
        return Err(PyValueError::new_err(format!(
            "image: expected a 2-D (H, W) grey image, got shape {:?}",
            untyped.shape()
        )));
    }
    if let Some(side) = untyped.shape().iter().find(|&&d| d > MAX_IMAGE_SIDE) {
        return Err(PyValueError::new_err(format!(
            "image: a side of {side} px is above the limit of {MAX_IMAGE_SIDE} px"
        )));
    }
    if !untyped.is_c_contiguous() {
        return Err(PyValueError::new_err(
            "image: must be C-contiguous (use numpy.ascontiguousarray)",
        ));
    }
    let arr = image
        .cast::<PyArray2<u8>>()
        .map_err(|_| PyTypeError::new_err(format!("image: expected uint8, got {}", dtype())))?;
    Ok(arr.clone())
}

/// Sub-pixel corners of a dark-bordered quad from rough corners; see `refine::refine_quad`.
#[pyfunction]
#[pyo3(
    signature = (image, corners_px, camera_matrix=None, dist_coeffs=None, search_px=None, curved=None, *, lens_model=None),
    text_signature = "(image, corners_px, camera_matrix=None, dist_coeffs=None, search_px=2.0, curved=False, *, lens_model=None)"
)]
#[allow(clippy::too_many_arguments)]
fn refine_quad(
    py: Python<'_>,
    image: &Bound<'_, PyAny>,
    corners_px: &Bound<'_, PyAny>,
    camera_matrix: Option<&Bound<'_, PyAny>>,
    dist_coeffs: Option<&Bound<'_, PyAny>>,
    search_px: Option<&Bound<'_, PyAny>>,
    curved: Option<&Bound<'_, PyAny>>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyRefineResult> {
    guard("refine_quad", || {
        let arr = gray_array(py, image)?;
        let (cv, _) = f64_array("corners_px", corners_px, &[Some(4), Some(2)])?;
        let mut rough = [[0.0; 2]; 4];
        for (i, c) in rough.iter_mut().enumerate() {
            *c = [cv[2 * i], cv[2 * i + 1]];
        }
        let lens = lens_from_args(camera_matrix, dist_coeffs, lens_model)?;
        let curved = or_default("curved", curved, false, boolean)?;
        if curved && lens.is_some() {
            return Err(PyValueError::new_err(
                "curved: the curved-edge refinement takes no camera_matrix (it fits the image)",
            ));
        }
        let config = RefineConfig {
            search_px: or_default("search_px", search_px, 2.0, positive)?,
        };
        let ro = arr.readonly();
        let shape = ro.shape().to_vec();
        let data = ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
        let (height, width) = (shape[0], shape[1]);
        // The image is borrowed, not copied; the GIL is released while the edges are fitted.
        let out = py.detach(|| {
            let gray = GrayImage::new(data, width, height, width)?;
            if curved {
                refine::refine_quad_curved(&gray, &rough, &config)
            } else {
                refine::refine_quad(&gray, &rough, lens.as_ref(), &config)
            }
        })?;
        Ok(PyRefineResult { inner: out })
    })
}

/// Grey levels at unit-square points mapped onto a quad; see `refine::sampling::sample_quad`.
#[pyfunction]
#[pyo3(text_signature = "(image, corners_px, points_uv)")]
fn sample_quad<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    corners_px: &Bound<'py, PyAny>,
    points_uv: &Bound<'py, PyAny>,
) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
    guard("sample_quad", || {
        let arr = gray_array(py, image)?;
        let (cv, _) = f64_array("corners_px", corners_px, &[Some(4), Some(2)])?;
        let mut corners = [[0.0; 2]; 4];
        for (i, c) in corners.iter_mut().enumerate() {
            *c = [cv[2 * i], cv[2 * i + 1]];
        }
        let (uv, _) = f64_array("points_uv", points_uv, &[None, Some(2)])?;
        let points: Vec<[f64; 2]> = uv.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let ro = arr.readonly();
        let shape = ro.shape().to_vec();
        let data = ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
        let gray = GrayImage::new(data, shape[1], shape[0], shape[1])?;
        let mut out = Vec::new();
        if !sampling::sample_quad(&gray, &corners, &points, &mut out) {
            return Ok(None);
        }
        Ok(Some(Array1::from(out).into_pyarray(py)))
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRefineResult>()?;
    m.add_function(wrap_pyfunction!(refine_quad, m)?)?;
    m.add_function(wrap_pyfunction!(sample_quad, m)?)?;
    Ok(())
}
