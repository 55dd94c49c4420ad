//! Bindings for geometry, homography and pose: argument checks, row-major numpy <->
//! column-major nalgebra copies, error mapping. The math is in `geometry`, `homography`, `pose`.

use nalgebra::{Matrix3, Vector3};
use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyMemoryError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::checks::{
    f64_array, f64_array_max, finite, or_default, positive, real, string, MAX_DLT_POINTS,
    MAX_POINTS, MAX_SOLUTIONS,
};
use super::guard;
use crate::geometry::{self, CameraModel, LensDistortion};
use crate::homography;
use crate::pose::{self, DEFAULT_AMBIGUITY_RATIO};

const _: () = assert!(
    DEFAULT_AMBIGUITY_RATIO == 0.6,
    "update select_pose's signature"
);

/// Point arrays at least this long are processed with the GIL released.
const DETACH_MIN_POINTS: usize = 256;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PoseSolution>()?;
    m.add_function(wrap_pyfunction!(wrap_angle, m)?)?;
    m.add_function(wrap_pyfunction!(matrix_from_rodrigues, m)?)?;
    m.add_function(wrap_pyfunction!(rodrigues_from_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(euler_zyx_from_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(matrix_from_euler_zyx, m)?)?;
    m.add_function(wrap_pyfunction!(undistort_points, m)?)?;
    m.add_function(wrap_pyfunction!(distort_points, m)?)?;
    m.add_function(wrap_pyfunction!(homography_dlt, m)?)?;
    m.add_function(wrap_pyfunction!(solve_square_pose, m)?)?;
    m.add_function(wrap_pyfunction!(pose_from_homography, m)?)?;
    m.add_function(wrap_pyfunction!(select_pose, m)?)?;
    Ok(())
}

// --- conversions ------------------------------------------------------------------------

/// A (3, 3) float64 array (row-major) as a matrix.
pub(crate) fn matrix3(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Matrix3<f64>> {
    let (v, _) = f64_array(name, obj, &[Some(3), Some(3)])?;
    Ok(Matrix3::from_row_slice(&v))
}

/// A (3,) float64 array as a vector.
pub(crate) fn vector3(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vector3<f64>> {
    let (v, _) = f64_array(name, obj, &[Some(3)])?;
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// An (N, 2) float64 array as points, N <= max_len.
pub(crate) fn points(
    name: &str,
    obj: &Bound<'_, PyAny>,
    max_len: usize,
) -> PyResult<Vec<[f64; 2]>> {
    let (v, _) = f64_array_max(name, obj, &[None, Some(2)], max_len)?;
    let mut out = Vec::new();
    out.try_reserve_exact(v.len() / 2).map_err(|_| {
        PyMemoryError::new_err(format!("{name}: cannot allocate {} points", v.len() / 2))
    })?;
    out.extend(v.chunks_exact(2).map(|c| [c[0], c[1]]));
    Ok(out)
}

/// A (4, 2) float64 array as a quad.
pub(crate) fn quad(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[[f64; 2]; 4]> {
    let (v, _) = f64_array(name, obj, &[Some(4), Some(2)])?;
    Ok([[v[0], v[1]], [v[2], v[3]], [v[4], v[5]], [v[6], v[7]]])
}

/// The lens model from `dist_coeffs` (N,) and the optional `lens_model` name (None: the count
/// decides, 4 or 5 Brown, 8 rational; see `LensDistortion::from_coeffs`).
pub(crate) fn lens(
    dist_coeffs: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<LensDistortion> {
    let (d, _) = f64_array("dist_coeffs", dist_coeffs, &[None])?;
    let model = match lens_model {
        Some(m) if !m.is_none() => Some(string("lens_model", m)?),
        _ => None,
    };
    Ok(LensDistortion::from_coeffs(&d, model.as_deref())?)
}

/// The camera model from `camera_matrix` (3, 3), `dist_coeffs` and `lens_model` (`lens`).
pub(crate) fn camera(
    camera_matrix: &Bound<'_, PyAny>,
    dist_coeffs: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<CameraModel> {
    let k = matrix3("camera_matrix", camera_matrix)?;
    Ok(CameraModel::with_lens(&k, lens(dist_coeffs, lens_model)?)?)
}

pub(crate) fn matrix3_to_py<'py>(py: Python<'py>, m: &Matrix3<f64>) -> Bound<'py, PyArray2<f64>> {
    PyArray2::from_owned_array(py, Array2::from_shape_fn((3, 3), |(r, c)| m[(r, c)]))
}

fn vector3_to_py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

fn points_to_py<'py>(py: Python<'py>, pts: &[[f64; 2]]) -> Bound<'py, PyArray2<f64>> {
    PyArray2::from_owned_array(
        py,
        Array2::from_shape_fn((pts.len(), 2), |(r, c)| pts[r][c]),
    )
}

// --- geometry ---------------------------------------------------------------------------

/// Wraps an angle to [-pi, pi).
#[pyfunction]
fn wrap_angle(angle_rad: &Bound<'_, PyAny>) -> PyResult<f64> {
    guard("wrap_angle", || {
        Ok(geometry::wrap_angle(finite("angle_rad", angle_rad)?))
    })
}

/// (3,) rotation vector -> (3, 3) rotation matrix.
#[pyfunction]
fn matrix_from_rodrigues<'py>(
    py: Python<'py>,
    rvec: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("matrix_from_rodrigues", || {
        let r = vector3("rvec", rvec)?;
        if !(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).is_finite() {
            // sin and cos of an infinite angle are NaN: refused, as by the twin.
            return Err(PyValueError::new_err(
                "rvec: the rotation matrix overflows the float64 range (angle too large)",
            ));
        }
        Ok(matrix3_to_py(py, &geometry::matrix_from_rodrigues(&r)))
    })
}

/// (3, 3) rotation matrix -> (3,) rotation vector (angle in [0, pi]).
#[pyfunction]
fn rodrigues_from_matrix<'py>(
    py: Python<'py>,
    rotation: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    guard("rodrigues_from_matrix", || {
        let r = matrix3("rotation", rotation)?;
        Ok(vector3_to_py(py, &geometry::rodrigues_from_matrix(&r)?))
    })
}

/// (3, 3) rotation -> (yaw, pitch, roll), thesis eqs. 3.17-3.19.
#[pyfunction]
fn euler_zyx_from_matrix(rotation: &Bound<'_, PyAny>) -> PyResult<(f64, f64, f64)> {
    guard("euler_zyx_from_matrix", || {
        let r = matrix3("rotation", rotation)?;
        let e = geometry::euler_zyx_from_matrix(&r)?;
        Ok((e.yaw_rad, e.pitch_rad, e.roll_rad))
    })
}

/// R = Rz(yaw) Ry(pitch) Rx(roll).
#[pyfunction]
fn matrix_from_euler_zyx<'py>(
    py: Python<'py>,
    yaw_rad: &Bound<'py, PyAny>,
    pitch_rad: &Bound<'py, PyAny>,
    roll_rad: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("matrix_from_euler_zyx", || {
        let yaw = finite("yaw_rad", yaw_rad)?;
        let pitch = finite("pitch_rad", pitch_rad)?;
        let roll = finite("roll_rad", roll_rad)?;
        Ok(matrix3_to_py(
            py,
            &geometry::matrix_from_euler_zyx(yaw, pitch, roll),
        ))
    })
}

/// (N, 2) distorted pixels -> (N, 2) normalised undistorted points.
#[pyfunction]
#[pyo3(signature = (points_px, camera_matrix, dist_coeffs, *, lens_model = None))]
fn undistort_points<'py>(
    py: Python<'py>,
    points_px: &Bound<'py, PyAny>,
    camera_matrix: &Bound<'py, PyAny>,
    dist_coeffs: &Bound<'py, PyAny>,
    lens_model: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("undistort_points", || {
        let pts = points("points_px", points_px, MAX_POINTS)?;
        let cam = camera(camera_matrix, dist_coeffs, lens_model)?;
        let out = if pts.len() >= DETACH_MIN_POINTS {
            py.detach(|| geometry::undistort_points("points_px", &pts, &cam))?
        } else {
            geometry::undistort_points("points_px", &pts, &cam)?
        };
        Ok(points_to_py(py, &out))
    })
}

/// (N, 2) normalised undistorted points -> (N, 2) distorted pixels.
#[pyfunction]
#[pyo3(signature = (points_norm, camera_matrix, dist_coeffs, *, lens_model = None))]
fn distort_points<'py>(
    py: Python<'py>,
    points_norm: &Bound<'py, PyAny>,
    camera_matrix: &Bound<'py, PyAny>,
    dist_coeffs: &Bound<'py, PyAny>,
    lens_model: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("distort_points", || {
        let pts = points("points_norm", points_norm, MAX_POINTS)?;
        let cam = camera(camera_matrix, dist_coeffs, lens_model)?;
        let out = if pts.len() >= DETACH_MIN_POINTS {
            py.detach(|| geometry::distort_points(&pts, &cam))
        } else {
            geometry::distort_points(&pts, &cam)
        };
        crate::error::ensure_finite_result("points_norm", "distorted points", out.as_flattened())?;
        Ok(points_to_py(py, &out))
    })
}

// --- homography and pose ----------------------------------------------------------------

/// Normalised DLT, dst ~ H src, H[2, 2] = 1.
#[pyfunction]
fn homography_dlt<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    dst: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    guard("homography_dlt", || {
        let s = points("src", src, MAX_DLT_POINTS)?;
        let d = points("dst", dst, MAX_DLT_POINTS)?;
        let h = if s.len() >= DETACH_MIN_POINTS {
            py.detach(|| homography::homography_dlt(&s, &d))?
        } else {
            homography::homography_dlt(&s, &d)?
        };
        Ok(matrix3_to_py(py, &h))
    })
}

/// One planar pose of the marker in the camera frame (x right, y down, z forward).
#[pyclass(module = "cfvision._cfcore", name = "PoseSolution", frozen)]
pub(crate) struct PoseSolution {
    pub(crate) inner: pose::PoseSolution,
}

impl PoseSolution {
    pub(crate) fn from_core(inner: pose::PoseSolution) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl PoseSolution {
    #[new]
    #[pyo3(signature = (rvec, tvec, rotation, reprojection_error_px))]
    fn new(
        rvec: &Bound<'_, PyAny>,
        tvec: &Bound<'_, PyAny>,
        rotation: &Bound<'_, PyAny>,
        reprojection_error_px: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        guard("PoseSolution", || {
            let reprojection_error_px = real("reprojection_error_px", reprojection_error_px)?;
            let rvec = vector3("rvec", rvec)?;
            let tvec = vector3("tvec", tvec)?;
            let rotation = matrix3("rotation", rotation)?;
            geometry::check_rotation("rotation", &rotation)?;
            if reprojection_error_px.is_nan() || reprojection_error_px < 0.0 {
                return Err(PyValueError::new_err(format!(
                    "reprojection_error_px: must be >= 0 (or inf), got {reprojection_error_px}"
                )));
            }
            Ok(Self::from_core(pose::PoseSolution {
                rotation,
                tvec,
                rvec,
                reprojection_error_px,
            }))
        })
    }
    #[getter]
    fn rvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3_to_py(py, &self.inner.rvec)
    }
    #[getter]
    fn tvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector3_to_py(py, &self.inner.tvec)
    }
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix3_to_py(py, &self.inner.rotation)
    }
    #[getter]
    fn reprojection_error_px(&self) -> f64 {
        self.inner.reprojection_error_px
    }
    fn __repr__(&self) -> String {
        let (r, t) = (&self.inner.rvec, &self.inner.tvec);
        format!(
            "PoseSolution(rvec=[{}, {}, {}], tvec=[{}, {}, {}], reprojection_error_px={})",
            r[0], r[1], r[2], t[0], t[1], t[2], self.inner.reprojection_error_px
        )
    }
}

/// IPPE for a square marker: both solutions, best first.
#[pyfunction]
#[pyo3(signature = (corners_px, camera_matrix, dist_coeffs, marker_length_m, *, lens_model = None))]
fn solve_square_pose(
    corners_px: &Bound<'_, PyAny>,
    camera_matrix: &Bound<'_, PyAny>,
    dist_coeffs: &Bound<'_, PyAny>,
    marker_length_m: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<PoseSolution>> {
    guard("solve_square_pose", || {
        let corners = quad("corners_px", corners_px)?;
        let cam = camera(camera_matrix, dist_coeffs, lens_model)?;
        let length = positive("marker_length_m", marker_length_m)?;
        let sols = pose::solve_square_pose(&corners, &cam, length)?;
        Ok(sols.into_iter().map(PoseSolution::from_core).collect())
    })
}

/// H = K^-1 H~ = [r1 r2 t], orthonormalised.
#[pyfunction]
#[pyo3(signature = (corners_px, camera_matrix, dist_coeffs, marker_length_m, *, lens_model = None))]
fn pose_from_homography(
    corners_px: &Bound<'_, PyAny>,
    camera_matrix: &Bound<'_, PyAny>,
    dist_coeffs: &Bound<'_, PyAny>,
    marker_length_m: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<PoseSolution> {
    guard("pose_from_homography", || {
        let corners = quad("corners_px", corners_px)?;
        let cam = camera(camera_matrix, dist_coeffs, lens_model)?;
        let length = positive("marker_length_m", marker_length_m)?;
        let sol = pose::pose_from_homography(&corners, &cam, length)?;
        Ok(PoseSolution::from_core(sol))
    })
}

/// Resolves the planar ambiguity: (index of the chosen solution, ambiguous).
#[pyfunction]
// The literal keeps the default visible in the text signature (checked against the core).
#[pyo3(
    signature = (solutions, reference_rotation=None, ratio_threshold=None),
    text_signature = "(solutions, reference_rotation=None, ratio_threshold=0.6)"
)]
fn select_pose(
    solutions: &Bound<'_, PyAny>,
    reference_rotation: Option<&Bound<'_, PyAny>>,
    ratio_threshold: Option<&Bound<'_, PyAny>>,
) -> PyResult<(usize, bool)> {
    guard("select_pose", || {
        let iter = solutions
            .try_iter()
            .map_err(|_| PyTypeError::new_err("solutions: expected a list of PoseSolution"))?;
        let mut sols = Vec::new();
        for (i, item) in iter.enumerate() {
            if i >= MAX_SOLUTIONS {
                return Err(PyValueError::new_err(format!(
                    "solutions: at most {MAX_SOLUTIONS} are accepted"
                )));
            }
            let item = item?;
            let sol = item.cast::<PoseSolution>().map_err(|_| {
                let got = item
                    .get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_else(|_| "an unknown object".into());
                PyTypeError::new_err(format!(
                    "solutions: element {i} is not a cfvision._cfcore.PoseSolution, got {got}"
                ))
            })?;
            sols.push(sol.get().inner);
        }
        let reference = reference_rotation
            .filter(|r| !r.is_none())
            .map(|r| matrix3("reference_rotation", r))
            .transpose()?;
        let threshold = or_default(
            "ratio_threshold",
            ratio_threshold,
            DEFAULT_AMBIGUITY_RATIO,
            finite,
        )?;
        let choice = pose::select_pose(&sols, reference.as_ref(), threshold)?;
        Ok((choice.index, choice.ambiguous))
    })
}
