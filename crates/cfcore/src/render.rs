//! Per-pixel kernels of the simulated camera's renderer (`cfvision.sim.camera.surfaces`):
//! the room traced on a coarse ray grid and scaled up, and a textured plane (the stand's board
//! or post) composited through its homography, supersampled n x n.
//!
//! The Python renderer drew these with OpenCV; the kernels here follow the sampling rules of
//! the OpenCV calls they replace, so the twin (`cfvision/core/twin/render.py`, which still
//! calls OpenCV) and this module draw the same frames to float rounding:
//! - `resize` with linear interpolation: destination pixel d reads source (d + 0.5) / scale -
//!   0.5, clamped to the edge pixels;
//! - `resize` with area interpolation by an integer factor: the mean of each n x n block;
//! - `remap` with linear interpolation of a one-channel texture: exact bilinear weights, edge
//!   pixels repeated; of a two-channel texture: coordinates rounded to 1/32 texel (OpenCV's
//!   fixed-point maps), taps outside the texture read 0;
//! - `perspectiveTransform`: in double precision, 0 where |w| <= FLT_EPSILON.
//!
//! Nothing here panics on any input: coordinates that are huge or not finite read as outside
//! the texture (or as its edge, for the room).

use crate::error::{CoreError, CoreResult};

mod plane_avx2;
mod room_avx2;
mod sheet_avx2;

/// Texture coordinate given to plane samples that miss (behind the camera, beyond the
/// plane's drawn rectangle): far outside any texture, as the Python renderer has it.
pub const MISS: f32 = -1.0e4;
/// Subdivisions of a texel that a two-channel lookup rounds its coordinates to.
const TAB_SIZE: f32 = 32.0;
/// Largest supersampling factor `blend_plane` accepts.
pub const MAX_SUPERSAMPLE: usize = 8;

/// A row-major float texture of `channels` interleaved channels.
#[derive(Debug, Clone, Copy)]
pub struct Texture<'a> {
    pub data: &'a [f32],
    pub width: usize,
    pub height: usize,
    pub channels: usize,
}

impl<'a> Texture<'a> {
    pub fn new(data: &'a [f32], width: usize, height: usize, channels: usize) -> CoreResult<Self> {
        if width == 0 || height == 0 || channels == 0 {
            return Err(bad("texture", "empty".into()));
        }
        let len = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels));
        if len != Some(data.len()) {
            return Err(bad(
                "texture",
                format!("{} values for {width} x {height} x {channels}", data.len()),
            ));
        }
        Ok(Self {
            data,
            width,
            height,
            channels,
        })
    }
}

/// The room box (metres, world frame: x forward, y left, z up, floor at z = 0) and its
/// texture atlas: texel sizes and the atlas row where each face's texture starts.
#[derive(Debug, Clone, Copy)]
pub struct Room {
    pub back_x_m: f64,
    pub front_x_m: f64,
    pub half_width_m: f64,
    pub height_m: f64,
    pub wall_texel_m: f64,
    pub floor_texel_m: f64,
    /// Atlas rows of the faces: back, front, left, right, floor, ceiling.
    pub rows: [f64; 6],
}

/// How far inside the room's walls a camera outside it is put (m).
const INSIDE_M: f64 = 1e-3;

fn bad(name: &'static str, reason: String) -> CoreError {
    CoreError::InvalidArgument { name, reason }
}

/// `rays` holds one (x, y) pair per point of a `size` grid.
fn check_ray_grid(rays: &[f32], (w, h): (usize, usize)) -> CoreResult<()> {
    if rays.len() != w * h * 2 {
        return Err(bad(
            "rays",
            format!("{} values for a {w} x {h} grid of (x, y)", rays.len()),
        ));
    }
    Ok(())
}

/// Whether every value is finite: a branch per block of values, not per value (the kernels
/// check a frame's rays on every call, and a per-value exit keeps the loop from vectorising).
fn all_finite(values: &[f32]) -> bool {
    values
        .chunks(256)
        .all(|block| block.iter().fold(true, |ok, v| ok & v.is_finite()))
}

/// The pixel box (x0, y0, x1, y1) is not empty and inside an image of `size`.
fn check_box([x0, y0, x1, y1]: [usize; 4], (w, h): (usize, usize)) -> CoreResult<()> {
    if x0 >= x1 || y0 >= y1 || x1 > w || y1 > h {
        return Err(bad(
            "box_px",
            format!("({x0}, {y0}, {x1}, {y1}) is empty or not inside the {w} x {h} image"),
        ));
    }
    Ok(())
}

/// Bilinear lookup in a one-channel texture, edge texels repeated (for bilinear weights that
/// is the coordinate clamped to the texel centres).
#[inline]
fn sample_replicate(tex: &Texture<'_>, u: f32, v: f32) -> f32 {
    let axis = |c: f32, n: usize| -> (usize, usize, f32) {
        if c.is_nan() {
            return (0, 0, 0.0);
        }
        let c = c.clamp(0.0, (n - 1) as f32);
        let i0 = c as usize; // c >= 0: truncation is the floor
        (i0, (i0 + 1).min(n - 1), c - i0 as f32)
    };
    let (x0, x1, fx) = axis(u, tex.width);
    let (y0, y1, fy) = axis(v, tex.height);
    let w = tex.width;
    let d = tex.data;
    let top = d[y0 * w + x0] * (1.0 - fx) + d[y0 * w + x1] * fx;
    let bottom = d[y1 * w + x0] * (1.0 - fx) + d[y1 * w + x1] * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Bilinear lookup of a two-channel texture at 1/32-texel coordinates; outside reads 0.
/// A texture coordinate in 1/32 texels, rounded to nearest (ties to even, as OpenCV's
/// conversion); None far outside any texture (or not a number), where no tap can be inside.
#[inline(always)]
fn fixed(c: f32) -> Option<i64> {
    let s = c * TAB_SIZE;
    if s.is_nan() || s.abs() >= FIXED_LIMIT {
        return None;
    }
    // Round half to even by adding and removing 1.5 * 2^23 (exact for |s| < 2^22): the
    // library call `round_ties_even` becomes without SSE4.1 would cost more than the lookup.
    Some(((s + ROUND_MAGIC) - ROUND_MAGIC) as i64)
}

/// 1.5 * 2^23: adding it leaves a float32 with no fraction bits below 1.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// Largest |coordinate * 32| `fixed` converts (2^22): 131072 texels, beyond any texture.
const FIXED_LIMIT: f32 = 4_194_304.0;

#[inline(always)]
fn sample_constant2(tex: &Texture<'_>, u: f32, v: f32) -> [f32; 2] {
    match (fixed(u), fixed(v)) {
        (Some(xs), Some(ys)) => lookup_fixed2(tex, xs, ys),
        _ => [0.0, 0.0],
    }
}

/// The bilinear lookup of `sample_constant2` at coordinates already in 1/32 texels.
#[inline(always)]
fn lookup_fixed2(tex: &Texture<'_>, xs: i64, ys: i64) -> [f32; 2] {
    let (ix, iy) = (xs >> 5, ys >> 5);
    let fx = (xs & 31) as f32 / TAB_SIZE;
    let fy = (ys & 31) as f32 / TAB_SIZE;
    let (w, h) = (tex.width as i64, tex.height as i64);
    if ix >= w || iy >= h || ix + 1 < 0 || iy + 1 < 0 {
        return [0.0, 0.0];
    }
    let weights = [
        (1.0 - fy) * (1.0 - fx),
        (1.0 - fy) * fx,
        fy * (1.0 - fx),
        fy * fx,
    ];
    if ix >= 0 && iy >= 0 && ix + 1 < w && iy + 1 < h {
        // All four taps inside (most samples): one row pair, no per-tap test.
        let k = ((iy * w + ix) as usize) * 2;
        let row = (w as usize) * 2;
        let d = tex.data;
        let (a, b) = (&d[k..k + 4], &d[k + row..k + row + 4]);
        return [
            a[0] * weights[0] + a[2] * weights[1] + b[0] * weights[2] + b[2] * weights[3],
            a[1] * weights[0] + a[3] * weights[1] + b[1] * weights[2] + b[3] * weights[3],
        ];
    }
    edge_lookup2(tex, ix, iy, weights)
}

/// The taps of a lookup straddling the texture's edge: those outside read 0.
#[cold]
fn edge_lookup2(tex: &Texture<'_>, ix: i64, iy: i64, weights: [f32; 4]) -> [f32; 2] {
    let (w, h) = (tex.width as i64, tex.height as i64);
    let taps = [(ix, iy), (ix + 1, iy), (ix, iy + 1), (ix + 1, iy + 1)];
    let mut out = [0.0f32; 2];
    for (&(x, y), &wt) in taps.iter().zip(&weights) {
        if x >= 0 && y >= 0 && x < w && y < h {
            let k = ((y * w + x) as usize) * 2;
            out[0] += tex.data[k] * wt;
            out[1] += tex.data[k + 1] * wt;
        }
    }
    out
}

/// Source tap pairs and weights of a linear resize along one axis (`src` to `dst` samples).
fn linear_taps(src: usize, dst: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| {
            let c = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = c.floor();
            let mut f = c - s;
            if s < 0.0 {
                s = 0.0;
                f = 0.0;
            }
            let mut i0 = s as usize;
            if i0 >= src - 1 {
                i0 = src - 1;
                f = 0.0;
            }
            (i0, (i0 + 1).min(src - 1), f)
        })
        .collect()
}

/// Linear resize of a row-major image of `channels` interleaved channels from (sw, sh) to
/// (dw, dh): rows first, then columns, as OpenCV does it.
pub fn resize_linear(
    src: &[f32],
    (sw, sh): (usize, usize),
    channels: usize,
    (dw, dh): (usize, usize),
) -> CoreResult<Vec<f32>> {
    if sw == 0 || sh == 0 || dw == 0 || dh == 0 || src.len() != sw * sh * channels {
        return Err(bad(
            "resize",
            format!(
                "{} values for {sw} x {sh} x {channels} -> {dw} x {dh}",
                src.len()
            ),
        ));
    }
    let xt = linear_taps(sw, dw);
    let yt = linear_taps(sh, dh);
    // Each source row resized horizontally once, then rows blended.
    let row_len = dw * channels;
    let mut rows = vec![0.0f32; sh * row_len];
    for (s, r) in src
        .chunks_exact(sw * channels)
        .zip(rows.chunks_exact_mut(row_len))
    {
        if channels == 1 {
            for (o, &(i0, i1, f)) in r.iter_mut().zip(&xt) {
                *o = s[i0] * (1.0 - f) + s[i1] * f;
            }
            continue;
        }
        for (px, &(i0, i1, f)) in r.chunks_exact_mut(channels).zip(&xt) {
            let (a, b) = (&s[i0 * channels..], &s[i1 * channels..]);
            for ((o, &va), &vb) in px.iter_mut().zip(a).zip(b) {
                *o = va * (1.0 - f) + vb * f;
            }
        }
    }
    let mut out = vec![0.0f32; dh * row_len];
    for (o_row, &(j0, j1, f)) in out.chunks_exact_mut(row_len).zip(&yt) {
        let r0 = &rows[j0 * row_len..(j0 + 1) * row_len];
        let r1 = &rows[j1 * row_len..(j1 + 1) * row_len];
        let g = 1.0 - f;
        for ((o, &a), &b) in o_row.iter_mut().zip(r0).zip(r1) {
            *o = a * g + b * f;
        }
    }
    Ok(out)
}

/// The room's radiance on a grid of normalised rays (`rays`: row-major (x, y) pairs of a
/// `size` grid), seen from `p_W_C` (clamped into the room) turned by `r_w_c` (a rotation).
pub fn trace_room(
    rays: &[f32],
    size: (usize, usize),
    r_w_c: &[[f64; 3]; 3],
    p_w_c: [f64; 3],
    room: &Room,
    atlas: &Texture<'_>,
) -> CoreResult<Vec<f32>> {
    let (w, h) = size;
    check_ray_grid(rays, size)?;
    if atlas.channels != 1 {
        return Err(bad("atlas", "one channel expected".into()));
    }
    let r = r_w_c;
    crate::geometry::check_rotation("R_W_C", &nalgebra::Matrix3::from_fn(|i, j| r[i][j]))?;
    if !p_w_c.iter().all(|v| v.is_finite()) {
        return Err(bad("p_W_C", "must be finite".into()));
    }
    // A camera that left the room (a vehicle flown away) sees it from the nearest point
    // inside, a millimetre off the walls: from on a wall a ray would leave it at once.
    let inside =
        |v: f64, lo: f64, hi: f64| v.clamp(lo + INSIDE_M, (hi - INSIDE_M).max(lo + INSIDE_M));
    let px = inside(p_w_c[0], room.back_x_m, room.front_x_m);
    let py = inside(p_w_c[1], -room.half_width_m, room.half_width_m);
    let pz = inside(p_w_c[2], 0.0, room.height_m);
    let exit = |pos: f64, lo: f64, hi: f64, d: f32| -> f32 {
        // Distance along the ray to the face it leaves through on this axis (inf: parallel).
        let t = if d < 0.0 { lo - pos } else { hi - pos } as f32 / d;
        if t.is_finite() && t > 0.0 {
            t
        } else {
            f32::INFINITY
        }
    };
    let per_wall = (1.0 / room.wall_texel_m) as f32;
    let per_floor = (1.0 / room.floor_texel_m) as f32;
    let (back, half, top) = (
        room.back_x_m as f32,
        room.half_width_m as f32,
        room.height_m as f32,
    );
    let [row_back, row_front, row_left, row_right, row_floor, row_ceiling] =
        room.rows.map(|v| v as f32);
    if !all_finite(rays) {
        return Err(bad("rays", "not finite".into()));
    }
    let mut out = Vec::with_capacity(w * h);
    let mut scalar_from = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        let view = room_avx2::RoomView {
            r: *r,
            p: [px as f32, py as f32, pz as f32],
            near: [
                [(room.back_x_m - px) as f32, (room.front_x_m - px) as f32],
                [
                    (-room.half_width_m - py) as f32,
                    (room.half_width_m - py) as f32,
                ],
                [(0.0 - pz) as f32, (room.height_m - pz) as f32],
            ],
            per_wall,
            per_floor,
            back,
            half,
            top,
            rows: [
                row_back,
                row_front,
                row_left,
                row_right,
                row_floor,
                row_ceiling,
            ],
        };
        scalar_from = rays.len() / 8 * 8;
        // SAFETY: AVX2 is there; the atlas is one channel of width * height (`Texture::new`).
        unsafe { room_avx2::trace(&rays[..scalar_from], &view, atlas, &mut out) };
    }
    for ray in rays[scalar_from..].chunks_exact(2) {
        let (x, y) = (f64::from(ray[0]), f64::from(ray[1]));
        let dx = (r[0][0] * x + r[0][1] * y + r[0][2]) as f32;
        let dy = (r[1][0] * x + r[1][1] * y + r[1][2]) as f32;
        let dz = (r[2][0] * x + r[2][1] * y + r[2][2]) as f32;
        let tx = exit(px, room.back_x_m, room.front_x_m, dx);
        let ty = exit(py, -room.half_width_m, room.half_width_m, dy);
        let tz = exit(pz, 0.0, room.height_m, dz);
        let t = tx.min(ty).min(tz);
        let hx = px as f32 + t * dx;
        let hy = py as f32 + t * dy;
        let hz = pz as f32 + t * dz;
        let v_wall = (top - hz) * per_wall - 0.5;
        let (u, v) = if t == tx {
            let row = if dx < 0.0 { row_back } else { row_front };
            ((hy + half) * per_wall - 0.5, v_wall + row)
        } else if t == ty {
            let row = if dy > 0.0 { row_left } else { row_right };
            ((hx - back) * per_wall - 0.5, v_wall + row)
        } else if dz < 0.0 {
            (
                (hy + half) * per_floor - 0.5,
                (hx - back) * per_floor - 0.5 + row_floor,
            )
        } else {
            (1.5, row_ceiling + 1.5)
        };
        out.push(sample_replicate(atlas, u, v));
    }
    Ok(out)
}

/// One plane to composite: the pixel box (x0, y0, x1, y1) it covers, the homography from
/// normalised rays to its texture coordinates, the supersampling factor, and the last texture
/// row it may show (`None`: all of it).
#[derive(Debug, Clone, Copy)]
pub struct PlaneDraw {
    pub pixel_box: [usize; 4],
    pub homography: [[f64; 3]; 3],
    pub supersample: usize,
    pub v_max: Option<f32>,
}

/// Composites a premultiplied (radiance * coverage, coverage) texture lying in a plane into
/// `image` (row-major, `size`) over `draw.pixel_box`: each pixel's texture coordinates from its
/// ray (`rays`: (x, y) per pixel of the image), scaled up n x n linearly, the samples looked up
/// and averaged over each pixel, then blended over what the image holds.
pub fn blend_plane(
    image: &mut [f32],
    size: (usize, usize),
    rays: &[f32],
    draw: &PlaneDraw,
    texture: &Texture<'_>,
) -> CoreResult<()> {
    let (iw, ih) = size;
    if image.len() != iw * ih || rays.len() != iw * ih * 2 {
        return Err(bad(
            "image",
            format!(
                "image and rays: {} and {} values for a {iw} x {ih} image",
                image.len(),
                rays.len()
            ),
        ));
    }
    if texture.channels != 2 {
        return Err(bad(
            "texture",
            "two channels (premultiplied radiance, coverage) expected".into(),
        ));
    }
    let [x0, y0, x1, y1] = draw.pixel_box;
    check_box(draw.pixel_box, size)?;
    let n = draw.supersample;
    if n == 0 || n > MAX_SUPERSAMPLE {
        return Err(bad(
            "supersample",
            format!("must be in 1..={MAX_SUPERSAMPLE}, got {n}"),
        ));
    }
    let (bw, bh) = (x1 - x0, y1 - y0);
    for y in y0..y1 {
        if !all_finite(&rays[(y * iw + x0) * 2..(y * iw + x1) * 2]) {
            return Err(bad("rays", format!("not finite at pixel row {y}")));
        }
    }
    let coords = PlaneCoords {
        m: draw.homography,
        v_max: draw.v_max,
    };
    if n == 1 {
        // One sample per pixel: each pixel's coordinates looked up as they are computed, four
        // at a time where the machine has AVX2 (the same pixels to the bit).
        let wide = plane_avx2::available(texture);
        for y in y0..y1 {
            let row = &mut image[y * iw + x0..y * iw + x1];
            let ray_row = &rays[(y * iw + x0) * 2..(y * iw + x1) * 2];
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: AVX2 is there and the texture suits it (`available`).
                unsafe { plane_avx2::blend_row(row, ray_row, &coords, texture) };
                continue;
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = wide;
            for (px, ray) in row.iter_mut().zip(ray_row.chunks_exact(2)) {
                let (u, v) = coords.at(ray[0], ray[1]);
                let t = sample_constant2(texture, u, v);
                *px = *px * (1.0 - t[1]) + t[0];
            }
        }
        return Ok(());
    }
    let mut uv = Vec::with_capacity(bw * bh * 2);
    for y in y0..y1 {
        for ray in rays[(y * iw + x0) * 2..(y * iw + x1) * 2].chunks_exact(2) {
            let (u, v) = coords.at(ray[0], ray[1]);
            uv.push(u);
            uv.push(v);
        }
    }
    let tiles = FlatTiles::build(texture, &uv, 2 * (bw * bh * n * n) as i64);
    // The n x n samples of each pixel: its texture coordinates scaled up linearly (as
    // `resize_linear` computes them), a pixel at a time.
    let xt = linear_taps(bw, bw * n);
    let yt = linear_taps(bh, bh * n);
    let norm = 1.0 / (n * n) as f32;
    // Every row of the coordinates scaled up across first (as `resize_linear` does), so a
    // sample is then one blend of two of these rows.
    let sw = bw * n;
    let mut across = Vec::with_capacity(bh * sw * 2);
    for r in uv.chunks_exact(bw * 2) {
        for &(i0, i1, fx) in &xt {
            for ch in 0..2 {
                across.push(r[i0 * 2 + ch] * (1.0 - fx) + r[i1 * 2 + ch] * fx);
            }
        }
    }
    // Each sample's coordinates in 1/32 texels (None: no tap inside the texture).
    let mut block = [None::<(i64, i64)>; MAX_SUPERSAMPLE * MAX_SUPERSAMPLE];
    for y in 0..bh {
        let row = &mut image[(y0 + y) * iw + x0..(y0 + y) * iw + x1];
        let taps = &yt[y * n..(y + 1) * n];
        for (x, px) in row.iter_mut().enumerate() {
            let samples = &mut block[..n * n];
            let mut k = 0;
            let mut all_fixed = true;
            for &(j0, j1, fy) in taps {
                let g = 1.0 - fy;
                let top = &across[(j0 * sw + x * n) * 2..(j0 * sw + x * n + n) * 2];
                let bottom = &across[(j1 * sw + x * n) * 2..(j1 * sw + x * n + n) * 2];
                for (t, b) in top.chunks_exact(2).zip(bottom.chunks_exact(2)) {
                    let c = (fixed(t[0] * g + b[0] * fy), fixed(t[1] * g + b[1] * fy));
                    samples[k] = match c {
                        (Some(xs), Some(ys)) => Some((xs, ys)),
                        _ => {
                            all_fixed = false;
                            None
                        }
                    };
                    k += 1;
                }
            }
            // Inside a flat stretch of the texture (a marker cell, the white board) every
            // sample reads the same value: no need to read them one by one.
            if all_fixed {
                if let Some(v) = tiles.as_ref().and_then(|t| t.flat_under(samples)) {
                    *px = *px * (1.0 - v[1]) + v[0];
                    continue;
                }
            }
            let mut acc = [0.0f32; 2];
            for c in samples.iter() {
                let t = match *c {
                    Some((xs, ys)) => lookup_fixed2(texture, xs, ys),
                    None => [0.0, 0.0],
                };
                acc[0] += t[0];
                acc[1] += t[1];
            }
            acc = [acc[0] * norm, acc[1] * norm];
            *px = *px * (1.0 - acc[1]) + acc[0];
        }
    }
    Ok(())
}

/// A plane's texture coordinates of normalised rays: its homography, and misses (far outside
/// any texture) beyond its horizon and below the last row it may show.
struct PlaneCoords {
    m: [[f64; 3]; 3],
    v_max: Option<f32>,
}

impl PlaneCoords {
    #[inline(always)]
    fn at(&self, ray_x: f32, ray_y: f32) -> (f32, f32) {
        let m = &self.m;
        let (rx, ry) = (f64::from(ray_x), f64::from(ray_y));
        let w = m[2][0] * rx + m[2][1] * ry + m[2][2];
        let (u, v) = if w.abs() > f64::from(f32::EPSILON) {
            let inv = 1.0 / w;
            (
                ((m[0][0] * rx + m[0][1] * ry + m[0][2]) * inv) as f32,
                ((m[1][0] * rx + m[1][1] * ry + m[1][2]) * inv) as f32,
            )
        } else {
            (0.0, 0.0)
        };
        // Beyond the plane's horizon the ray meets it behind the camera.
        if w <= 0.0 || self.v_max.is_some_and(|vm| v > vm) {
            return (MISS, MISS);
        }
        (u, v)
    }
}

/// Side, in texels, of the tiles `FlatTiles` checks.
const TILE: i64 = 4;

/// Which TILE x TILE tiles of a texture, over the texels a plane's samples reach, hold one
/// value throughout (both channels).
struct FlatTiles {
    origin: [i64; 2], // first tile's (column, row) in tiles
    cols: i64,
    rows: i64,
    size: [i64; 2], // texture width, height
    value: Vec<Option<[f32; 2]>>,
}

impl FlatTiles {
    /// None when the samples reach no texel, or spread over many more texels than there
    /// are samples (checking the tiles would cost more than it saves).
    fn build(tex: &Texture<'_>, uv: &[f32], max_texels: i64) -> Option<Self> {
        let (w, h) = (tex.width as i64, tex.height as i64);
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for s in uv.chunks_exact(2) {
            // misses (far outside) and non-numbers say nothing of the texels read
            if s[0].abs() < 1.0e8 && s[1].abs() < 1.0e8 {
                lo = [lo[0].min(s[0]), lo[1].min(s[1])];
                hi = [hi[0].max(s[0]), hi[1].max(s[1])];
            }
        }
        if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
            return None;
        }
        let tx0 = ((lo[0] - 0.05).floor() as i64).max(0);
        let ty0 = ((lo[1] - 0.05).floor() as i64).max(0);
        let tx1 = ((hi[0] + 0.05).floor() as i64 + 1).min(w - 1);
        let ty1 = ((hi[1] + 0.05).floor() as i64 + 1).min(h - 1);
        if tx0 > tx1 || ty0 > ty1 {
            return None;
        }
        if (tx1 - tx0 + 1) * (ty1 - ty0 + 1) > max_texels {
            return None;
        }
        let origin = [tx0 / TILE, ty0 / TILE];
        let cols = tx1 / TILE - origin[0] + 1;
        let rows = ty1 / TILE - origin[1] + 1;
        let mut value = Vec::with_capacity((cols * rows) as usize);
        for r in 0..rows {
            for c in 0..cols {
                let (x0, y0) = ((origin[0] + c) * TILE, (origin[1] + r) * TILE);
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let first = ((y0 * w + x0) * 2) as usize;
                let v = [tex.data[first], tex.data[first + 1]];
                let flat = (y0..y1).all(|y| {
                    let a = ((y * w + x0) * 2) as usize;
                    let b = ((y * w + x1) * 2) as usize;
                    tex.data[a..b]
                        .chunks_exact(2)
                        .all(|t| t[0] == v[0] && t[1] == v[1])
                });
                value.push(flat.then_some(v));
            }
        }
        Some(Self {
            origin,
            cols,
            rows,
            size: [w, h],
            value,
        })
    }

    /// The one value every tap of these samples (coordinates in 1/32 texels) reads, if they
    /// all lie inside the texture in flat tiles of one value.
    fn flat_under(&self, samples: &[Option<(i64, i64)>]) -> Option<[f32; 2]> {
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for s in samples {
            let (xs, ys) = (*s)?;
            let (ix, iy) = (xs >> 5, ys >> 5);
            lo = [lo[0].min(ix), lo[1].min(iy)];
            hi = [hi[0].max(ix + 1), hi[1].max(iy + 1)];
        }
        self.flat_within(lo, hi)
    }

    /// The one value of the texels lo..=hi (columns, rows), if they are all inside the
    /// texture in flat tiles of one value.
    fn flat_within(&self, lo: [i64; 2], hi: [i64; 2]) -> Option<[f32; 2]> {
        if lo[0] < 0 || lo[1] < 0 || hi[0] >= self.size[0] || hi[1] >= self.size[1] {
            return None;
        }
        let (c0, c1) = (lo[0] / TILE - self.origin[0], hi[0] / TILE - self.origin[0]);
        let (r0, r1) = (lo[1] / TILE - self.origin[1], hi[1] / TILE - self.origin[1]);
        if c0 < 0 || r0 < 0 || c1 >= self.cols || r1 >= self.rows {
            return None;
        }
        let mut found: Option<[f32; 2]> = None;
        for r in r0..=r1 {
            for c in c0..=c1 {
                let v = self.value[(r * self.cols + c) as usize]?;
                match found {
                    Some(f) if f != v => return None,
                    _ => found = Some(v),
                }
            }
        }
        found
    }
}

/// The sheet a board bows into, in its marker frame O: a parabola across X, `sag_m` out of
/// the face on the centre line and 0 at X = +-`half_m` (`cfvision.sim.camera.scene.Scene.sag_O`).
#[derive(Debug, Clone, Copy)]
pub struct BowedSheet {
    /// Rotation camera -> O (R_O_C) and the camera's position in O.
    pub r_o_c: [[f64; 3]; 3],
    pub p_o: [f64; 3],
    pub sag_m: f64,
    pub half_m: f64,
    /// Fixed-point steps from the plane's hit to the sheet's.
    pub steps: usize,
}

/// Texture coordinates ((u, v) per pixel of `pixel_box`, row-major) where the rays of the box
/// meet the bowed sheet: from the plane's hit, the point is moved along its ray to where its
/// height above the plane is the bow's, `steps` times, then mapped by `homography` (O's
/// (X, Y, 1) to texture coordinates). The arithmetic is the numpy twin's, operation for
/// operation in double precision, so the coordinates are the same to the bit.
pub fn bowed_plane_uv(
    rays: &[f32],
    size: (usize, usize),
    pixel_box: [usize; 4],
    sheet: &BowedSheet,
    homography: &[[f64; 3]; 3],
) -> CoreResult<Vec<f32>> {
    let iw = size.0;
    check_ray_grid(rays, size)?;
    let [x0, y0, x1, y1] = pixel_box;
    check_box(pixel_box, size)?;
    if !(sheet.half_m.is_finite() && sheet.half_m > 0.0) {
        return Err(bad(
            "half_width_m",
            format!("must be positive, got {}", sheet.half_m),
        ));
    }
    let r = &sheet.r_o_c;
    let p = sheet.p_o;
    let (s, b) = (sheet.sag_m, sheet.half_m);
    let sag = |x: f64| {
        let u = x / b;
        s * (1.0 - u * u)
    };
    let h = homography;
    let mut out = Vec::with_capacity((x1 - x0) * (y1 - y0) * 2);
    #[cfg(target_arch = "x86_64")]
    let wide = crate::simd::avx2();
    for y in y0..y1 {
        let mut row = &rays[(y * iw + x0) * 2..(y * iw + x1) * 2];
        #[cfg(target_arch = "x86_64")]
        if wide {
            let done = row.len() / 8 * 8;
            // SAFETY: AVX2 is there.
            unsafe { sheet_avx2::uv(&row[..done], sheet, h, &mut out) };
            row = &row[done..];
        }
        for ray in row.chunks_exact(2) {
            let (x, yy) = (f64::from(ray[0]), f64::from(ray[1]));
            let dx = r[0][0] * x + r[0][1] * yy + r[0][2];
            let dy = r[1][0] * x + r[1][1] * yy + r[1][2];
            let dz = r[2][0] * x + r[2][1] * yy + r[2][2];
            // np.where(|dz| > 1e-12, dz, 1e-12): a NaN takes 1e-12 too
            let dz = if dz.abs() > 1e-12 { dz } else { 1e-12 };
            let mut z = 0.0;
            for _ in 0..sheet.steps {
                let t = (z - p[2]) / dz;
                z = sag(p[0] + t * dx);
            }
            let t = (z - p[2]) / dz;
            let (xo, yo) = (p[0] + t * dx, p[1] + t * dy);
            let q0 = h[0][0] * xo + h[0][1] * yo + h[0][2];
            let q1 = h[1][0] * xo + h[1][1] * yo + h[1][2];
            let q2 = h[2][0] * xo + h[2][1] * yo + h[2][2];
            out.push((q0 / q2) as f32);
            out.push((q1 / q2) as f32);
        }
    }
    Ok(out)
}

/// `v` clamped to 0..255 and truncated; NaN gives 0 (a float-to-int `as` does that).
#[inline]
fn to_gray(v: f32) -> u8 {
    v.clamp(0.0, 255.0) as u8
}

/// The 8-bit frame of a radiance image: `radiance * gain + noise_sigma * noise + 0.5`
/// clamped to 0..255 and truncated, in float32 as the Python effects chain computes it
/// (`noise`: one standard normal draw per pixel, or none).
pub fn quantize_frame(
    radiance: &[f32],
    gain: f32,
    noise: Option<(&[f32], f32)>,
) -> CoreResult<Vec<u8>> {
    if let Some((field, _)) = noise {
        if field.len() != radiance.len() {
            return Err(bad(
                "noise",
                format!("{} values for {} pixels", field.len(), radiance.len()),
            ));
        }
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        let mut out = Vec::new();
        // SAFETY: AVX2 is there; the noise field (if any) is as long as the radiance.
        unsafe { quantize_avx2::quantize(radiance, gain, noise, &mut out) };
        return Ok(out);
    }
    Ok(quantize_scalar(radiance, gain, noise))
}

/// `quantize_frame` a pixel at a time (the reference for the AVX2 path).
fn quantize_scalar(radiance: &[f32], gain: f32, noise: Option<(&[f32], f32)>) -> Vec<u8> {
    match noise {
        Some((field, sigma)) => radiance
            .iter()
            .zip(field)
            .map(|(&r, &z)| {
                let v = r * gain + sigma * z;
                to_gray(v + 0.5)
            })
            .collect(),
        None => radiance.iter().map(|&r| to_gray(r * gain + 0.5)).collect(),
    }
}

/// `quantize_frame` eight pixels at a time: the same float operations per pixel, and a
/// clamp that gives 0 for NaN as the scalar `clamp` and saturating cast do.
#[cfg(target_arch = "x86_64")]
mod quantize_avx2 {
    use std::arch::x86_64::*;

    /// # Safety
    /// AVX2 must be available, and a noise field as long as `radiance`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn quantize(
        radiance: &[f32],
        gain: f32,
        noise: Option<(&[f32], f32)>,
        out: &mut Vec<u8>,
    ) {
        let n = radiance.len();
        out.reserve(n);
        let dst: *mut u8 = out.as_mut_ptr();
        let (g, half) = (_mm256_set1_ps(gain), _mm256_set1_ps(0.5));
        let (lo, hi) = (_mm256_setzero_ps(), _mm256_set1_ps(255.0));
        let (field, sigma) = match noise {
            Some((f, s)) => (f.as_ptr(), s),
            None => (std::ptr::null(), 0.0),
        };
        let sg = _mm256_set1_ps(sigma);
        let mut i = 0;
        while i + 8 <= n {
            let mut v = _mm256_mul_ps(_mm256_loadu_ps(radiance.as_ptr().add(i)), g);
            if !field.is_null() {
                v = _mm256_add_ps(v, _mm256_mul_ps(sg, _mm256_loadu_ps(field.add(i))));
            }
            v = _mm256_add_ps(v, half);
            // max(v, 0) returns its second operand for a NaN: 0, as the scalar path has it.
            let c = _mm256_min_ps(_mm256_max_ps(v, lo), hi);
            let ints = _mm256_cvttps_epi32(c);
            let words = _mm_packus_epi32(
                _mm256_castsi256_si128(ints),
                _mm256_extracti128_si256::<1>(ints),
            );
            let bytes = _mm_packus_epi16(words, words);
            _mm_storel_epi64(dst.add(i).cast(), bytes);
            i += 8;
        }
        for (k, &r) in radiance.iter().enumerate().skip(i) {
            let mut v = r * gain;
            if !field.is_null() {
                v += sigma * *field.add(k);
            }
            *dst.add(k) = super::to_gray(v + 0.5);
        }
        out.set_len(n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::{scalar_only, wide_to_compare};

    /// (x, y) rays of a pinhole grid of `size` pixels: centre `c` and focal length `f` in
    /// pixels.
    fn ray_grid((w, h): (usize, usize), c: (f32, f32), f: f32) -> Vec<f32> {
        (0..w * h)
            .flat_map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                [(x - c.0) / f, (y - c.1) / f]
            })
            .collect()
    }

    #[test]
    fn all_finite_finds_a_bad_value_anywhere() {
        let mut v = vec![0.5f32; 1000];
        assert!(all_finite(&v) && all_finite(&[]));
        for i in [0, 255, 256, 511, 999] {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                v[i] = bad;
                assert!(!all_finite(&v), "{bad} at {i}");
                v[i] = f32::MAX;
                assert!(all_finite(&v));
            }
        }
    }

    #[test]
    fn linear_resize_matches_the_half_pixel_rule() {
        let src = [0.0f32, 1.0, 2.0, 3.0];
        let out = resize_linear(&src, (4, 1), 1, (12, 1)).unwrap();
        let want = [
            0.0,
            0.0,
            1.0 / 3.0,
            2.0 / 3.0,
            1.0,
            4.0 / 3.0,
            5.0 / 3.0,
            2.0,
            7.0 / 3.0,
            8.0 / 3.0,
            3.0,
            3.0,
        ];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn two_channel_lookups_round_to_a_32nd_and_read_zero_outside() {
        let data = [0.0f32, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0];
        let tex = Texture::new(&data, 2, 2, 2).unwrap();
        assert_eq!(sample_constant2(&tex, 0.3, 0.0), [0.3125, 0.3125]);
        assert_eq!(sample_constant2(&tex, MISS, MISS), [0.0, 0.0]);
        assert_eq!(sample_constant2(&tex, f32::NAN, 0.0), [0.0, 0.0]);
        // half-way between two 32nds: to the even one, as OpenCV rounds
        assert_eq!(fixed(0.5 / 32.0), Some(0));
        assert_eq!(fixed(1.5 / 32.0), Some(2));
        assert_eq!(fixed(-2.5 / 32.0), Some(-2));
        assert_eq!(fixed(1.0e6), None);
        // half a texel right of the last column: its own half of the weight only
        assert_eq!(sample_constant2(&tex, 1.5, 0.0), [0.5, 0.5]);
    }

    #[test]
    fn one_channel_lookups_repeat_the_edge() {
        let data = [0.0f32, 1.0, 2.0, 3.0];
        let tex = Texture::new(&data, 2, 2, 1).unwrap();
        assert_eq!(sample_replicate(&tex, -5.0, -5.0), 0.0);
        assert_eq!(sample_replicate(&tex, 9.0, 9.0), 3.0);
        assert!((sample_replicate(&tex, 0.5, 0.5) - 1.5).abs() < 1e-6);
        assert_eq!(sample_replicate(&tex, f32::INFINITY, 0.0), 1.0);
        assert_eq!(sample_replicate(&tex, f32::NAN, 0.0), 0.0);
    }

    #[test]
    fn an_opaque_plane_facing_the_camera_covers_its_box() {
        // A 4 x 4 texel opaque texture of radiance 0.5, seen square on: u = 40 x + 1.5.
        let tex_data: Vec<f32> = (0..16).flat_map(|_| [0.5f32, 1.0]).collect();
        let tex = Texture::new(&tex_data, 4, 4, 2).unwrap();
        let (w, h) = (8usize, 8usize);
        let rays: Vec<f32> = (0..h)
            .flat_map(|y| {
                (0..w).flat_map(move |x| [(x as f32 - 3.5) / 40.0, (y as f32 - 3.5) / 40.0])
            })
            .collect();
        let mut image = vec![0.1f32; w * h];
        let draw = PlaneDraw {
            pixel_box: [0, 0, w, h],
            homography: [[40.0, 0.0, 1.5], [0.0, 40.0, 1.5], [0.0, 0.0, 1.0]],
            supersample: 3,
            v_max: None,
        };
        blend_plane(&mut image, (w, h), &rays, &draw, &tex).unwrap();
        // the texture spans pixels 2..6: inside it the board, outside the old value
        assert!((image[4 * w + 4] - 0.5).abs() < 1e-6);
        assert!((image[0] - 0.1).abs() < 1e-6);
    }

    #[test]
    fn the_wide_rows_draw_the_scalar_rows_to_the_bit() {
        if !wide_to_compare() {
            return;
        }
        // A plane seen at an angle over an odd-sized box: lanes inside, straddling the
        // texture's edges, beyond them, behind the horizon and below the last row shown.
        let (tw, th) = (37usize, 23usize);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let tex_data: Vec<f32> = (0..tw * th * 2).map(|_| next()).collect();
        let tex = Texture::new(&tex_data, tw, th, 2).unwrap();
        let (w, h) = (53usize, 41usize);
        let rays = ray_grid((w, h), (26.0, 20.0), 30.0);
        for (homography, v_max) in [
            (
                [[31.0, 4.0, 18.0], [-3.0, 29.0, 11.0], [0.4, 0.9, 1.0]],
                None,
            ),
            (
                [[25.0, -6.0, 14.5], [2.0, 27.0, 9.25], [0.05, -1.3, 0.6]],
                Some(15.5),
            ),
        ] {
            let draw = PlaneDraw {
                pixel_box: [1, 2, w - 1, h],
                homography,
                supersample: 1,
                v_max,
            };
            let base: Vec<f32> = (0..w * h).map(|_| next()).collect();
            let (mut wide, mut narrow) = (base.clone(), base.clone());
            blend_plane(&mut wide, (w, h), &rays, &draw, &tex).unwrap();
            scalar_only(|| blend_plane(&mut narrow, (w, h), &rays, &draw, &tex)).unwrap();
            let same = wide
                .iter()
                .zip(&narrow)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "the AVX2 rows differ from the scalar rows");
            let drawn = wide.iter().zip(&base).filter(|(a, b)| a != b).count();
            assert!(drawn > w * h / 8 && drawn < w * h, "{drawn} pixels drawn");
        }
    }

    #[test]
    fn frames_round_and_clamp_to_eight_bits() {
        let r = [0.0f32, 0.5, 1.0, 2.0, -1.0, f32::NAN];
        assert_eq!(
            quantize_frame(&r, 255.0, None).unwrap(),
            [0, 128, 255, 255, 0, 0]
        );
        let z = [1.0f32, -1.0, 0.0, 0.0, 0.0, 0.0];
        let out = quantize_frame(&r, 255.0, Some((&z, 2.0))).unwrap();
        assert_eq!(&out[..2], &[2, 126]);
        assert!(quantize_frame(&r, 255.0, Some((&z[..2], 2.0))).is_err());
    }

    #[test]
    fn the_wide_room_trace_is_the_scalar_one_to_the_bit() {
        if !wide_to_compare() {
            return;
        }
        // A textured atlas, a camera turned off every axis, inside the room and outside it
        // (clamped in): rays reach every face, edges and corners included.
        let (aw, ah) = (41usize, 60usize);
        let atlas_data: Vec<f32> = (0..aw * ah)
            .map(|i| ((i * 7919) % 997) as f32 / 997.0)
            .collect();
        let atlas = Texture::new(&atlas_data, aw, ah, 1).unwrap();
        let room = Room {
            back_x_m: -1.5,
            front_x_m: 4.0,
            half_width_m: 3.0,
            height_m: 2.5,
            wall_texel_m: 0.2,
            floor_texel_m: 0.1,
            rows: [1.0, 11.0, 21.0, 31.0, 41.0, 55.0],
        };
        let (w, h) = (37usize, 29usize);
        let rays = ray_grid((w, h), (18.0, 14.0), 9.0);
        // Camera axes (right, down, forward) in the world (forward, left, up), then turned.
        let base = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let turn = nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.7);
        let rot = turn.matrix() * base;
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| rot[(i, j)]));
        for p in [[-1.0, 0.2, 0.6], [3.9, -2.9, 2.4], [9.0, 5.0, -1.0]] {
            let wide = trace_room(&rays, (w, h), &r, p, &room, &atlas).unwrap();
            let narrow = scalar_only(|| trace_room(&rays, (w, h), &r, p, &room, &atlas)).unwrap();
            assert_eq!(wide.len(), w * h);
            let same = wide
                .iter()
                .zip(&narrow)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "the AVX2 trace differs from the scalar one at {p:?}");
        }
    }

    #[test]
    fn the_wide_sheet_rays_are_the_scalar_ones_to_the_bit() {
        if !wide_to_compare() {
            return;
        }
        let (w, h) = (23usize, 11usize);
        let mut rays = ray_grid((w, h), (11.0, 5.0), 14.0);
        rays[10] = f32::NAN;
        rays[41] = 1.0e30;
        let turn = nalgebra::Rotation3::from_euler_angles(0.3, -1.2, 0.4);
        let r_o_c = [0, 1, 2].map(|i| [0, 1, 2].map(|j| turn.matrix()[(i, j)]));
        let homography = [
            [300.0, 2.0, 150.0],
            [-1.0, -300.0, 150.0],
            [0.01, 0.02, 1.0],
        ];
        for (p_o, steps) in [
            ([0.1, -0.05, 0.8], 4),
            ([-0.2, 0.1, -0.4], 0),
            ([0.0, 0.0, 2.0], 7),
        ] {
            let sheet = BowedSheet {
                r_o_c,
                p_o,
                sag_m: 0.004,
                half_m: 0.12,
                steps,
            };
            let pixel_box = [1, 0, w - 1, h];
            let wide = bowed_plane_uv(&rays, (w, h), pixel_box, &sheet, &homography);
            let narrow =
                scalar_only(|| bowed_plane_uv(&rays, (w, h), pixel_box, &sheet, &homography));
            let (wide, narrow) = (wide.unwrap(), narrow.unwrap());
            assert_eq!(wide.len(), (w - 2) * h * 2);
            let same = wide
                .iter()
                .zip(&narrow)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same,
                "the AVX2 sheet rays differ from the scalar ones ({p_o:?})"
            );
        }
        let sheet = BowedSheet {
            r_o_c,
            p_o: [0.0; 3],
            sag_m: 0.0,
            half_m: 0.0,
            steps: 1,
        };
        assert!(bowed_plane_uv(&rays, (w, h), [0, 0, w, h], &sheet, &homography).is_err());
        let sheet = BowedSheet {
            half_m: 0.1,
            ..sheet
        };
        assert!(bowed_plane_uv(&rays, (w, h), [0, 0, w + 1, h], &sheet, &homography).is_err());
    }

    #[test]
    fn the_wide_quantizer_rounds_as_the_scalar_one() {
        if !wide_to_compare() {
            return;
        }
        let mut r: Vec<f32> = (0..1003).map(|i| (i as f32 * 0.37).sin() * 1.3).collect();
        r[5] = f32::NAN;
        r[6] = f32::INFINITY;
        r[7] = f32::NEG_INFINITY;
        r[8] = -0.0;
        r[9] = 0.5 / 255.0;
        let z: Vec<f32> = (0..1003).map(|i| (i as f32 * 1.7).cos() * 2.0).collect();
        for noise in [None, Some((&z[..], 3.0f32))] {
            let got = quantize_frame(&r, 255.0, noise).unwrap();
            assert_eq!(
                got,
                scalar_only(|| quantize_frame(&r, 255.0, noise)).unwrap()
            );
        }
    }

    #[test]
    fn bad_boxes_and_factors_are_errors() {
        let tex_data = [0.0f32; 8];
        let tex = Texture::new(&tex_data, 2, 2, 2).unwrap();
        let rays = vec![0.0f32; 32];
        let mut image = vec![0.0f32; 16];
        let mut draw = PlaneDraw {
            pixel_box: [0, 0, 5, 4],
            homography: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            supersample: 1,
            v_max: None,
        };
        assert!(blend_plane(&mut image, (4, 4), &rays, &draw, &tex).is_err());
        draw.pixel_box = [0, 0, 4, 4];
        draw.supersample = 0;
        assert!(blend_plane(&mut image, (4, 4), &rays, &draw, &tex).is_err());
        assert!(Texture::new(&tex_data, 3, 2, 2).is_err());
    }
}
