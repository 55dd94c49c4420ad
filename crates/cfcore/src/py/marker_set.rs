//! Bindings for `marker_set`: the map placements from arrays, and the solver itself.

use nalgebra::{Matrix3, Vector3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::checks::{f64_array_max, integer_list};
use super::guard;
use super::pose::{camera, PoseSolution};
use crate::marker_set::{self, MarkerPlacement, MarkerView};

/// At most this many markers per map or frame (a wall of markers is tens).
pub(crate) const MAX_MARKERS: usize = 4096;
/// Marker ids are the dictionaries' indices: non-negative, well inside i32.
const MAX_ID: i64 = i32::MAX as i64;

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_marker_set_pose, m)?)?;
    Ok(())
}

pub(crate) fn ids(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<i64>> {
    integer_list(name, obj, MAX_MARKERS, 0, MAX_ID)
}

/// (N, 4, 2) float64 corners.
pub(crate) fn quads(name: &str, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<[[f64; 2]; 4]>> {
    let (v, dims) = f64_array_max(name, obj, &[None, Some(4), Some(2)], MAX_MARKERS)?;
    if dims[0] != n {
        return Err(PyValueError::new_err(format!(
            "{name}: expected one quad per id ({n}), got {}",
            dims[0]
        )));
    }
    Ok(v.chunks_exact(8)
        .map(|c| [[c[0], c[1]], [c[2], c[3]], [c[4], c[5]], [c[6], c[7]]])
        .collect())
}

/// Placements from `ids` (N,), `half_lengths` (N,), `rotations` (N, 3, 3) R_T_O and
/// `translations` (N, 3) t_T_O; each is checked by the core.
pub(crate) fn placements(
    ids_obj: &Bound<'_, PyAny>,
    half_lengths: &Bound<'_, PyAny>,
    rotations: &Bound<'_, PyAny>,
    translations: &Bound<'_, PyAny>,
) -> PyResult<Vec<MarkerPlacement>> {
    let ids = ids("ids", ids_obj)?;
    let n = ids.len();
    let (h, _) = f64_array_max("half_lengths", half_lengths, &[Some(n)], MAX_MARKERS)?;
    let (r, _) = f64_array_max(
        "rotations",
        rotations,
        &[Some(n), Some(3), Some(3)],
        MAX_MARKERS,
    )?;
    let (t, _) = f64_array_max(
        "translations",
        translations,
        &[Some(n), Some(3)],
        MAX_MARKERS,
    )?;
    Ok((0..n)
        .map(|i| MarkerPlacement {
            id: ids[i],
            half_length_m: h[i],
            r_t_o: Matrix3::from_row_slice(&r[9 * i..9 * i + 9]),
            t_t_o: Vector3::new(t[3 * i], t[3 * i + 1], t[3 * i + 2]),
        })
        .collect())
}

/// The pose of the target frame from every observed marker (see the stub).
#[pyfunction]
#[pyo3(signature = (
    ids, corners_px, half_lengths, rotations, translations, camera_matrix, dist_coeffs, *,
    lens_model = None
))]
#[allow(clippy::too_many_arguments)]
fn solve_marker_set_pose(
    ids: &Bound<'_, PyAny>,
    corners_px: &Bound<'_, PyAny>,
    half_lengths: &Bound<'_, PyAny>,
    rotations: &Bound<'_, PyAny>,
    translations: &Bound<'_, PyAny>,
    camera_matrix: &Bound<'_, PyAny>,
    dist_coeffs: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
) -> PyResult<(Vec<PoseSolution>, usize)> {
    guard("solve_marker_set_pose", || {
        let places = placements(ids, half_lengths, rotations, translations)?;
        let corners = quads("corners_px", corners_px, places.len())?;
        let cam = camera(camera_matrix, dist_coeffs, lens_model)?;
        let views: Vec<MarkerView> = places
            .into_iter()
            .zip(corners)
            .map(|(placement, corners_px)| MarkerView {
                placement,
                corners_px,
            })
            .collect();
        let out = marker_set::solve_marker_set_pose(&views, &cam)?;
        Ok((
            out.solutions
                .into_iter()
                .map(PoseSolution::from_core)
                .collect(),
            out.markers_used,
        ))
    })
}
