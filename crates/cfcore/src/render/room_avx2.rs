//! `trace_room`'s rays four at a time with AVX2 (chosen at run time; the scalar loop is the
//! reference): each lane does the scalar loop's operations in its order and precision (no
//! fused multiply-adds), so the background is the same to the bit.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// What the scalar loop holds fixed over a frame, as it computes it.
#[derive(Debug, Clone, Copy)]
pub(super) struct RoomView {
    /// Camera rotation (world from camera) and the camera's position (clamped into the room)
    /// as a float.
    pub(super) r: [[f64; 3]; 3],
    pub(super) p: [f32; 3],
    /// Per axis (x, y, z): the distances to the low and high face, as floats.
    pub(super) near: [[f32; 2]; 3],
    pub(super) per_wall: f32,
    pub(super) per_floor: f32,
    pub(super) back: f32,
    pub(super) half: f32,
    pub(super) top: f32,
    /// Atlas rows: back, front, left, right, floor, ceiling.
    pub(super) rows: [f32; 6],
}

/// Traces `rays` ((x, y) pairs, a multiple of 4 of them, all finite) into `out`.
///
/// # Safety
/// AVX2 must be available; the atlas must hold width * height values (one channel).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn trace(
    rays: &[f32],
    view: &RoomView,
    atlas: &super::Texture<'_>,
    out: &mut Vec<f32>,
) {
    let r = &view.r;
    let d = _mm256_set1_pd;
    let rm = [
        [d(r[0][0]), d(r[0][1]), d(r[0][2])],
        [d(r[1][0]), d(r[1][1]), d(r[1][2])],
        [d(r[2][0]), d(r[2][1]), d(r[2][2])],
    ];
    let s = _mm_set1_ps;
    let (zero, one, half_px, inf) = (s(0.0), s(1.0), s(0.5), s(f32::INFINITY));
    let abs_mask = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
    let exit = |axis: usize, dir: __m128| {
        // Distance to the face this axis leaves through (inf: parallel or behind).
        let [lo, hi] = view.near[axis];
        let num = _mm_blendv_ps(s(hi), s(lo), _mm_cmplt_ps(dir, zero));
        let t = _mm_div_ps(num, dir);
        let ok = _mm_and_ps(
            _mm_cmplt_ps(_mm_and_ps(t, abs_mask), inf),
            _mm_cmpgt_ps(t, zero),
        );
        _mm_blendv_ps(inf, t, ok)
    };
    let (w, h) = (atlas.width, atlas.height);
    let (max_u, max_v) = (s((w - 1) as f32), s((h - 1) as f32));
    let (last_col, last_row) = (_mm_set1_epi32(w as i32 - 1), _mm_set1_epi32(h as i32 - 1));
    let [row_back, row_front, row_left, row_right, row_floor, row_ceiling] = view.rows;
    let (pw, pf) = (s(view.per_wall), s(view.per_floor));
    let data = atlas.data;
    for quad in rays.chunks_exact(8) {
        let lo = _mm_loadu_ps(quad.as_ptr());
        let hi = _mm_loadu_ps(quad.as_ptr().add(4));
        let x = _mm256_cvtps_pd(_mm_shuffle_ps::<0b10_00_10_00>(lo, hi));
        let y = _mm256_cvtps_pd(_mm_shuffle_ps::<0b11_01_11_01>(lo, hi));
        let dir = |row: &[__m256d; 3]| {
            _mm256_cvtpd_ps(_mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(row[0], x), _mm256_mul_pd(row[1], y)),
                row[2],
            ))
        };
        let (dx, dy, dz) = (dir(&rm[0]), dir(&rm[1]), dir(&rm[2]));
        let (tx, ty, tz) = (exit(0, dx), exit(1, dy), exit(2, dz));
        let t = _mm_min_ps(_mm_min_ps(tx, ty), tz);
        let hx = _mm_add_ps(s(view.p[0]), _mm_mul_ps(t, dx));
        let hy = _mm_add_ps(s(view.p[1]), _mm_mul_ps(t, dy));
        let hz = _mm_add_ps(s(view.p[2]), _mm_mul_ps(t, dz));
        let v_wall = _mm_sub_ps(_mm_mul_ps(_mm_sub_ps(s(view.top), hz), pw), half_px);
        let across_y = _mm_add_ps(hy, s(view.half));
        let along_x = _mm_sub_ps(hx, s(view.back));
        // The face each ray leaves through, in the scalar loop's order of tests.
        let on_x = _mm_cmpeq_ps(t, tx);
        let on_y = _mm_andnot_ps(on_x, _mm_cmpeq_ps(t, ty));
        let on_floor = _mm_andnot_ps(_mm_or_ps(on_x, on_y), _mm_cmplt_ps(dz, zero));
        let row_x = _mm_blendv_ps(s(row_front), s(row_back), _mm_cmplt_ps(dx, zero));
        let row_y = _mm_blendv_ps(s(row_right), s(row_left), _mm_cmpgt_ps(dy, zero));
        let u_x = _mm_sub_ps(_mm_mul_ps(across_y, pw), half_px);
        let u_y = _mm_sub_ps(_mm_mul_ps(along_x, pw), half_px);
        let u_f = _mm_sub_ps(_mm_mul_ps(across_y, pf), half_px);
        let v_f = _mm_add_ps(_mm_sub_ps(_mm_mul_ps(along_x, pf), half_px), s(row_floor));
        let mut u = s(1.5);
        let mut v = s(row_ceiling + 1.5);
        u = _mm_blendv_ps(u, u_f, on_floor);
        v = _mm_blendv_ps(v, v_f, on_floor);
        u = _mm_blendv_ps(u, u_y, on_y);
        v = _mm_blendv_ps(v, _mm_add_ps(v_wall, row_y), on_y);
        u = _mm_blendv_ps(u, u_x, on_x);
        v = _mm_blendv_ps(v, _mm_add_ps(v_wall, row_x), on_x);
        // Bilinear, edges repeated: `sample_replicate` (a NaN reads texel 0 with weight 0,
        // as max(NaN, 0) gives 0).
        let cu = _mm_min_ps(_mm_max_ps(u, zero), max_u);
        let cv = _mm_min_ps(_mm_max_ps(v, zero), max_v);
        let (x0, y0) = (_mm_cvttps_epi32(cu), _mm_cvttps_epi32(cv));
        let fx = _mm_sub_ps(cu, _mm_cvtepi32_ps(x0));
        let fy = _mm_sub_ps(cv, _mm_cvtepi32_ps(y0));
        let x1 = _mm_min_epi32(_mm_add_epi32(x0, _mm_set1_epi32(1)), last_col);
        let y1 = _mm_min_epi32(_mm_add_epi32(y0, _mm_set1_epi32(1)), last_row);
        let mut idx = [[0i32; 4]; 4];
        _mm_storeu_si128(idx[0].as_mut_ptr().cast(), x0);
        _mm_storeu_si128(idx[1].as_mut_ptr().cast(), x1);
        _mm_storeu_si128(idx[2].as_mut_ptr().cast(), y0);
        _mm_storeu_si128(idx[3].as_mut_ptr().cast(), y1);
        let tap = |ys: usize, xs: usize| {
            let at = |l: usize| *data.get_unchecked(idx[ys][l] as usize * w + idx[xs][l] as usize);
            _mm_set_ps(at(3), at(2), at(1), at(0))
        };
        let (a, b, c, e) = (tap(2, 0), tap(2, 1), tap(3, 0), tap(3, 1));
        let gx = _mm_sub_ps(one, fx);
        let top_row = _mm_add_ps(_mm_mul_ps(a, gx), _mm_mul_ps(b, fx));
        let bottom_row = _mm_add_ps(_mm_mul_ps(c, gx), _mm_mul_ps(e, fx));
        let value = _mm_add_ps(
            _mm_mul_ps(top_row, _mm_sub_ps(one, fy)),
            _mm_mul_ps(bottom_row, fy),
        );
        let mut four = [0.0f32; 4];
        _mm_storeu_ps(four.as_mut_ptr(), value);
        out.extend_from_slice(&four);
    }
}
