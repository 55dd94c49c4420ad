//! Bindings for the renderer's per-pixel kernels (`render`).

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::checks::{f64_array, finite, integer, real_list, MAX_IMAGE_SIDE};
use super::guard;
use crate::render::{self, BowedSheet, PlaneDraw, Room, Texture, MAX_SUPERSAMPLE};

/// Most pixels of a frame `trace_room` draws (a 256 MB float32 image): bounded before the
/// allocation, so a huge size is a ValueError, never an abort.
const MAX_FRAME_PIXELS: usize = 1 << 26;

/// A float32, C-contiguous array of `ndim` axes whose last axis (with `channels`) has that
/// many entries, each side at most `MAX_IMAGE_SIDE`; returns it and its (height, width).
fn f32_array<'py>(
    py: Python<'py>,
    name: &str,
    obj: &Bound<'py, PyAny>,
    channels: Option<usize>,
) -> PyResult<(Bound<'py, PyArrayDyn<f32>>, usize, usize)> {
    let want = match channels {
        Some(c) => format!("(H, W, {c})"),
        None => "(H, W)".to_string(),
    };
    let untyped = obj.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!("{name}: expected a float32 numpy array {want}"))
    })?;
    if !untyped.dtype().is_equiv_to(&numpy::dtype::<f32>(py)) {
        let dtype = untyped
            .dtype()
            .str()
            .map(|s| s.to_string())
            .unwrap_or_else(|_| "?".into());
        return Err(PyTypeError::new_err(format!(
            "{name}: expected dtype float32, got {dtype}"
        )));
    }
    let shape = untyped.shape().to_vec();
    let ok = match channels {
        Some(c) => shape.len() == 3 && shape[2] == c,
        None => shape.len() == 2,
    };
    if !ok || shape[0] == 0 || shape[1] == 0 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {want}, got {shape:?}"
        )));
    }
    if shape[0] > MAX_IMAGE_SIDE || shape[1] > MAX_IMAGE_SIDE {
        return Err(PyValueError::new_err(format!(
            "{name}: a side of {shape:?} is above the limit of {MAX_IMAGE_SIDE}"
        )));
    }
    if !untyped.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{name}: must be C-contiguous (use numpy.ascontiguousarray)"
        )));
    }
    let arr = obj
        .cast::<PyArrayDyn<f32>>()
        .map_err(|_| PyTypeError::new_err(format!("{name}: expected dtype float32")))?;
    Ok((arr.clone(), shape[0], shape[1]))
}

fn borrowed<'py>(
    name: &str,
    arr: &Bound<'py, PyArrayDyn<f32>>,
) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    arr.try_readonly()
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

fn matrix3(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[[f64; 3]; 3]> {
    let (v, _) = f64_array(name, obj, &[Some(3), Some(3)])?;
    Ok([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]])
}

fn finite_list<const N: usize>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; N]> {
    let v = real_list(name, obj, N)?;
    let mut out = [0.0; N];
    for (i, (o, x)) in out.iter_mut().zip(v).enumerate() {
        if !x.is_finite() {
            return Err(PyValueError::new_err(format!(
                "{name}[{i}]: must be finite, got {x}"
            )));
        }
        *o = x;
    }
    Ok(out)
}

/// The room's radiance at every pixel of an image of `out_size`: traced on the grid of `rays`
/// and scaled up linearly; see `render::trace_room`.
#[pyfunction]
#[pyo3(text_signature = "(rays, R_W_C, p_W_C, atlas, room, face_rows, out_size)")]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn trace_room<'py>(
    py: Python<'py>,
    rays: &Bound<'py, PyAny>,
    R_W_C: &Bound<'py, PyAny>,
    p_W_C: &Bound<'py, PyAny>,
    atlas: &Bound<'py, PyAny>,
    room: &Bound<'py, PyAny>,
    face_rows: &Bound<'py, PyAny>,
    out_size: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    guard("trace_room", || {
        let (rays_arr, rh, rw) = f32_array(py, "rays", rays, Some(2))?;
        let (atlas_arr, ah, aw) = f32_array(py, "atlas", atlas, None)?;
        let r = matrix3("R_W_C", R_W_C)?;
        let (p, _) = f64_array("p_W_C", p_W_C, &[Some(3)])?;
        let [back_x_m, front_x_m, half_width_m, height_m, wall_texel_m, floor_texel_m] =
            finite_list::<6>("room", room)?;
        if !(back_x_m < front_x_m && half_width_m > 0.0 && height_m > 0.0) {
            return Err(PyValueError::new_err(
                "room: expected back_x < front_x and a positive half width and height",
            ));
        }
        if !(wall_texel_m > 0.0 && floor_texel_m > 0.0) {
            return Err(PyValueError::new_err("room: texel sizes must be positive"));
        }
        let rows = finite_list::<6>("face_rows", face_rows)?;
        let size = real_list("out_size", out_size, 2)?;
        let side = |i: usize| -> PyResult<usize> {
            let s = size[i];
            if s.fract() != 0.0 || !(1.0..=MAX_IMAGE_SIDE as f64).contains(&s) {
                return Err(PyValueError::new_err(format!(
                    "out_size[{i}]: expected a whole number of pixels in 1..={MAX_IMAGE_SIDE}, got {s}"
                )));
            }
            Ok(s as usize)
        };
        let (ow, oh) = (side(0)?, side(1)?);
        if ow * oh > MAX_FRAME_PIXELS {
            return Err(PyValueError::new_err(format!(
                "out_size: {ow} x {oh} is above the limit of {MAX_FRAME_PIXELS} pixels"
            )));
        }
        let room = Room {
            back_x_m,
            front_x_m,
            half_width_m,
            height_m,
            wall_texel_m,
            floor_texel_m,
            rows,
        };
        let rays_ro = borrowed("rays", &rays_arr)?;
        let atlas_ro = borrowed("atlas", &atlas_arr)?;
        let rays_s = rays_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("rays: {e}")))?;
        let atlas_s = atlas_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("atlas: {e}")))?;
        let out = py.detach(|| -> crate::CoreResult<Vec<f32>> {
            let tex = Texture::new(atlas_s, aw, ah, 1)?;
            let coarse = render::trace_room(rays_s, (rw, rh), &r, [p[0], p[1], p[2]], &room, &tex)?;
            if (rw, rh) == (ow, oh) {
                return Ok(coarse);
            }
            render::resize_linear(&coarse, (rw, rh), 1, (ow, oh))
        })?;
        let arr = Array2::from_shape_vec((oh, ow), out)
            .map_err(|e| PyValueError::new_err(format!("out_size: {e}")))?;
        Ok(arr.into_pyarray(py))
    })
}

/// Composites a plane's premultiplied texture into `image` (in place) over `box`; see
/// `render::blend_plane`.
#[pyfunction]
#[pyo3(
    signature = (image, rays, box_px, homography, texture, supersample, v_max=None),
    text_signature = "(image, rays, box_px, homography, texture, supersample, v_max=None)"
)]
#[allow(clippy::too_many_arguments)]
fn blend_plane<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    rays: &Bound<'py, PyAny>,
    box_px: &Bound<'py, PyAny>,
    homography: &Bound<'py, PyAny>,
    texture: &Bound<'py, PyAny>,
    supersample: &Bound<'py, PyAny>,
    v_max: Option<&Bound<'py, PyAny>>,
) -> PyResult<()> {
    guard("blend_plane", || {
        let (image_arr, ih, iw) = f32_array(py, "image", image, None)?;
        let (rays_arr, rh, rw) = f32_array(py, "rays", rays, Some(2))?;
        if (rh, rw) != (ih, iw) {
            return Err(PyValueError::new_err(format!(
                "rays: expected one ray per pixel of the {iw} x {ih} image, got {rw} x {rh}"
            )));
        }
        let (tex_arr, th, tw) = f32_array(py, "texture", texture, Some(2))?;
        let pixel_box = pixel_box_of(box_px)?;
        let homography = matrix3("homography", homography)?;
        let n = integer("supersample", supersample, 1, MAX_SUPERSAMPLE as i64)? as usize;
        let v_max = match v_max {
            Some(v) if !v.is_none() => Some(finite("v_max", v)? as f32),
            _ => None,
        };
        let draw = PlaneDraw {
            pixel_box,
            homography,
            supersample: n,
            v_max,
        };
        let rays_ro = borrowed("rays", &rays_arr)?;
        let tex_ro = borrowed("texture", &tex_arr)?;
        // Taken last: an image that is also one of the inputs is refused, not raced.
        let mut image_rw = image_arr
            .try_readwrite()
            .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
        let rays_s = rays_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("rays: {e}")))?;
        let tex_s = tex_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("texture: {e}")))?;
        let image_s = image_rw
            .as_slice_mut()
            .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
        py.detach(|| {
            let tex = Texture::new(tex_s, tw, th, 2)?;
            render::blend_plane(image_s, (iw, ih), rays_s, &draw, &tex)
        })?;
        Ok(())
    })
}

/// Texture coordinates of the rays of `box_px` on a bowed sheet; see `render::bowed_plane_uv`.
#[pyfunction]
#[pyo3(text_signature = "(rays, box_px, R_O_C, p_O_C, sag_m, half_width_m, steps, homography)")]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn bowed_plane_uv<'py>(
    py: Python<'py>,
    rays: &Bound<'py, PyAny>,
    box_px: &Bound<'py, PyAny>,
    R_O_C: &Bound<'py, PyAny>,
    p_O_C: &Bound<'py, PyAny>,
    sag_m: &Bound<'py, PyAny>,
    half_width_m: &Bound<'py, PyAny>,
    steps: &Bound<'py, PyAny>,
    homography: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    guard("bowed_plane_uv", || {
        let (rays_arr, rh, rw) = f32_array(py, "rays", rays, Some(2))?;
        let pixel_box = pixel_box_of(box_px)?;
        let r_o_c = matrix3("R_O_C", R_O_C)?;
        let (p, _) = f64_array("p_O_C", p_O_C, &[Some(3)])?;
        let sheet = BowedSheet {
            r_o_c,
            p_o: [p[0], p[1], p[2]],
            sag_m: finite("sag_m", sag_m)?,
            half_m: finite("half_width_m", half_width_m)?,
            steps: integer("steps", steps, 0, MAX_SAG_STEPS)? as usize,
        };
        let h = matrix3("homography", homography)?;
        let rays_ro = borrowed("rays", &rays_arr)?;
        let rays_s = rays_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("rays: {e}")))?;
        let out = py.detach(|| render::bowed_plane_uv(rays_s, (rw, rh), pixel_box, &sheet, &h))?;
        let [x0, y0, x1, y1] = pixel_box;
        let arr = numpy::ndarray::Array3::from_shape_vec((y1 - y0, x1 - x0, 2), out)
            .map_err(|e| PyValueError::new_err(format!("box_px: {e}")))?;
        Ok(arr.into_dyn().into_pyarray(py))
    })
}

/// Most fixed-point steps `bowed_plane_uv` takes (each gains the bow's slope over the ray's
/// incidence: a handful converge).
const MAX_SAG_STEPS: i64 = 64;

/// A pixel box (x0, y0, x1, y1) of whole pixel indices.
fn pixel_box_of(box_px: &Bound<'_, PyAny>) -> PyResult<[usize; 4]> {
    let b = real_list("box_px", box_px, 4)?;
    let mut pixel_box = [0usize; 4];
    for (i, (o, v)) in pixel_box.iter_mut().zip(&b).enumerate() {
        if v.fract() != 0.0 || !(0.0..=MAX_IMAGE_SIDE as f64).contains(v) {
            return Err(PyValueError::new_err(format!(
                "box_px[{i}]: expected a pixel index in 0..={MAX_IMAGE_SIDE}, got {v}"
            )));
        }
        *o = *v as usize;
    }
    Ok(pixel_box)
}

/// The 8-bit frame of `radiance`; see `render::quantize_frame`.
#[pyfunction]
#[pyo3(
    signature = (radiance, gain, noise=None, noise_sigma=None),
    text_signature = "(radiance, gain, noise=None, noise_sigma=0.0)"
)]
fn quantize_frame<'py>(
    py: Python<'py>,
    radiance: &Bound<'py, PyAny>,
    gain: &Bound<'py, PyAny>,
    noise: Option<&Bound<'py, PyAny>>,
    noise_sigma: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    guard("quantize_frame", || {
        let (rad_arr, h, w) = f32_array(py, "radiance", radiance, None)?;
        let gain = finite("gain", gain)? as f32;
        let sigma = match noise_sigma {
            Some(v) if !v.is_none() => finite("noise_sigma", v)? as f32,
            _ => 0.0,
        };
        let noise_arr = match noise {
            Some(v) if !v.is_none() => {
                let (arr, nh, nw) = f32_array(py, "noise", v, None)?;
                if (nh, nw) != (h, w) {
                    return Err(PyValueError::new_err(format!(
                        "noise: expected shape ({h}, {w}), got ({nh}, {nw})"
                    )));
                }
                Some(arr)
            }
            _ => None,
        };
        let rad_ro = borrowed("radiance", &rad_arr)?;
        let rad_s = rad_ro
            .as_slice()
            .map_err(|e| PyValueError::new_err(format!("radiance: {e}")))?;
        let noise_ro = match &noise_arr {
            Some(a) => Some(borrowed("noise", a)?),
            None => None,
        };
        let noise_s = match &noise_ro {
            Some(ro) => Some((
                ro.as_slice()
                    .map_err(|e| PyValueError::new_err(format!("noise: {e}")))?,
                sigma,
            )),
            None => None,
        };
        let out = py.detach(|| render::quantize_frame(rad_s, gain, noise_s))?;
        let arr = Array2::from_shape_vec((h, w), out)
            .map_err(|e| PyValueError::new_err(format!("radiance: {e}")))?;
        Ok(arr.into_pyarray(py))
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(trace_room, m)?)?;
    m.add_function(wrap_pyfunction!(blend_plane, m)?)?;
    m.add_function(wrap_pyfunction!(quantize_frame, m)?)?;
    m.add_function(wrap_pyfunction!(bowed_plane_uv, m)?)?;
    Ok(())
}
