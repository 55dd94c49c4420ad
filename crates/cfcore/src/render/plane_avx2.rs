//! `blend_plane`'s one-sample-per-pixel rows four pixels at a time with AVX2 (chosen at run
//! time; the scalar path is the reference). Every lane does the scalar path's operations in
//! its order, in the same precision (no fused multiply-adds), so the image is the same to the
//! bit; a lookup straddling the texture's edge takes the scalar path. (The supersampled
//! pixels, done the same way, ran no faster than the scalar code: most of them read one flat
//! tile, which the scalar path already does in a few operations.)

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(target_arch = "x86_64")]
use super::{lookup_fixed2, PlaneCoords, Texture, FIXED_LIMIT, ROUND_MAGIC, TAB_SIZE};

/// Whether this machine runs the AVX2 path for `texture`: 32-bit indices reach all of it, and
/// it has the 2 x 2 texels an empty lane's placeholder read needs.
pub(super) fn available(texture: &super::Texture<'_>) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::simd::avx2()
            && texture.data.len() < i32::MAX as usize
            && texture.width >= 2
            && texture.height >= 2
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = texture;
        false
    }
}

/// Four lookups of `sample_constant2` at 1/32-texel coordinates (xs, ys), where `ok` (all
/// ones) says the coordinate exists; (radiance, coverage) per lane.
///
/// # Safety
/// AVX2, and a texture `available` accepts.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lookup4(xs: __m128i, ys: __m128i, ok: __m128i, tex: &Texture<'_>) -> (__m128, __m128) {
    let (w_tex, h_tex) = (tex.width as i32, tex.height as i32);
    let (wv, hv) = (_mm_set1_epi32(w_tex), _mm_set1_epi32(h_tex));
    let tab = _mm_set1_ps(TAB_SIZE);
    let one = _mm_set1_ps(1.0);
    let ix = _mm_srai_epi32::<5>(xs);
    let iy = _mm_srai_epi32::<5>(ys);
    let mask31 = _mm_set1_epi32(31);
    let fx = _mm_div_ps(_mm_cvtepi32_ps(_mm_and_si128(xs, mask31)), tab);
    let fy = _mm_div_ps(_mm_cvtepi32_ps(_mm_and_si128(ys, mask31)), tab);
    // All four taps inside: ix >= 0, iy >= 0, ix + 1 < w, iy + 1 < h; none: ix >= w, iy >= h,
    // ix + 1 < 0 or iy + 1 < 0 (or no coordinate). The rest straddle the edge.
    let minus1 = _mm_set1_epi32(-1);
    let one_i = _mm_set1_epi32(1);
    let zero_i = _mm_setzero_si128();
    let (ix1, iy1) = (_mm_add_epi32(ix, one_i), _mm_add_epi32(iy, one_i));
    let inside = _mm_and_si128(
        _mm_and_si128(_mm_cmpgt_epi32(ix, minus1), _mm_cmpgt_epi32(iy, minus1)),
        _mm_and_si128(_mm_cmpgt_epi32(wv, ix1), _mm_cmpgt_epi32(hv, iy1)),
    );
    let inside = _mm_and_si128(inside, ok);
    let none = _mm_or_si128(
        _mm_or_si128(
            _mm_cmpgt_epi32(ix, _mm_sub_epi32(wv, one_i)),
            _mm_cmpgt_epi32(iy, _mm_sub_epi32(hv, one_i)),
        ),
        _mm_or_si128(_mm_cmplt_epi32(ix1, zero_i), _mm_cmplt_epi32(iy1, zero_i)),
    );
    let none = _mm_or_si128(none, _mm_xor_si128(ok, minus1));
    let w0 = _mm_mul_ps(_mm_sub_ps(one, fy), _mm_sub_ps(one, fx));
    let w1 = _mm_mul_ps(_mm_sub_ps(one, fy), fx);
    let w2 = _mm_mul_ps(fy, _mm_sub_ps(one, fx));
    let w3 = _mm_mul_ps(fy, fx);
    // Each lane's texel pairs are two 4-float loads (row iy: a0..a3, row iy + 1: b0..b3),
    // transposed into one vector per tap (four plain loads beat AVX2's gathers on the
    // machines measured). Other lanes read texel (0, 0) and are zeroed.
    let take = _mm_castsi128_ps(inside);
    let k = _mm_and_si128(
        _mm_slli_epi32::<1>(_mm_add_epi32(_mm_mullo_epi32(iy, wv), ix)),
        inside,
    );
    let mut ks = [0i32; 4];
    _mm_storeu_si128(ks.as_mut_ptr().cast(), k);
    let data = tex.data.as_ptr();
    let below = 2 * tex.width;
    let load = |lane: usize, off: usize| _mm_loadu_ps(data.add(ks[lane] as usize + off));
    let (mut a0, mut a1, mut a2, mut a3) = (load(0, 0), load(1, 0), load(2, 0), load(3, 0));
    _MM_TRANSPOSE4_PS(&mut a0, &mut a1, &mut a2, &mut a3);
    let (mut b0, mut b1, mut b2, mut b3) = (
        load(0, below),
        load(1, below),
        load(2, below),
        load(3, below),
    );
    _MM_TRANSPOSE4_PS(&mut b0, &mut b1, &mut b2, &mut b3);
    let z = |v: __m128| _mm_and_ps(v, take);
    let (a0, a1, a2, a3) = (z(a0), z(a1), z(a2), z(a3));
    let (b0, b1, b2, b3) = (z(b0), z(b1), z(b2), z(b3));
    let t0 = _mm_add_ps(
        _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(a0, w0), _mm_mul_ps(a2, w1)),
            _mm_mul_ps(b0, w2),
        ),
        _mm_mul_ps(b2, w3),
    );
    let t1 = _mm_add_ps(
        _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(a1, w0), _mm_mul_ps(a3, w1)),
            _mm_mul_ps(b1, w2),
        ),
        _mm_mul_ps(b3, w3),
    );
    let straddle = _mm_movemask_ps(_mm_castsi128_ps(_mm_or_si128(inside, none))) ^ 0b1111;
    if straddle == 0 {
        return (t0, t1);
    }
    // A lookup at the texture's edge: that lane from the scalar path.
    let (mut r0, mut r1) = ([0.0f32; 4], [0.0f32; 4]);
    _mm_storeu_ps(r0.as_mut_ptr(), t0);
    _mm_storeu_ps(r1.as_mut_ptr(), t1);
    let (mut x4, mut y4) = ([0i32; 4], [0i32; 4]);
    _mm_storeu_si128(x4.as_mut_ptr().cast(), xs);
    _mm_storeu_si128(y4.as_mut_ptr().cast(), ys);
    for lane in 0..4 {
        if straddle & (1 << lane) != 0 {
            let t = lookup_fixed2(tex, i64::from(x4[lane]), i64::from(y4[lane]));
            (r0[lane], r1[lane]) = (t[0], t[1]);
        }
    }
    (_mm_loadu_ps(r0.as_ptr()), _mm_loadu_ps(r1.as_ptr()))
}

/// `fixed` of four coordinates: (1/32-texel integers, all ones where the coordinate exists).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fixed4(c: __m128) -> (__m128i, __m128i) {
    let abs_mask = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
    let magic = _mm_set1_ps(ROUND_MAGIC);
    let s = _mm_mul_ps(c, _mm_set1_ps(TAB_SIZE));
    // NaN compares false: no coordinate, as `fixed` says.
    let ok = _mm_cmplt_ps(_mm_and_ps(s, abs_mask), _mm_set1_ps(FIXED_LIMIT));
    let r = _mm_cvttps_epi32(_mm_sub_ps(_mm_add_ps(s, magic), magic));
    (r, _mm_castps_si128(ok))
}

/// Splits four interleaved (u, v) pairs at `p` into u and v lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn split_pairs(p: *const f32) -> (__m128, __m128) {
    let lo = _mm_loadu_ps(p);
    let hi = _mm_loadu_ps(p.add(4));
    (
        _mm_shuffle_ps::<0b10_00_10_00>(lo, hi),
        _mm_shuffle_ps::<0b11_01_11_01>(lo, hi),
    )
}

/// Blends one row of pixels (`rays`: their (x, y) pairs) as the scalar n = 1 loop does.
///
/// # Safety
/// AVX2, and a texture `available` accepts.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn blend_row(
    row: &mut [f32],
    rays: &[f32],
    coords: &PlaneCoords,
    tex: &Texture<'_>,
) {
    let n = row.len().min(rays.len() / 2);
    let m = &coords.m;
    let splat = _mm256_set1_pd;
    let (m00, m01, m02) = (splat(m[0][0]), splat(m[0][1]), splat(m[0][2]));
    let (m10, m11, m12) = (splat(m[1][0]), splat(m[1][1]), splat(m[1][2]));
    let (m20, m21, m22) = (splat(m[2][0]), splat(m[2][1]), splat(m[2][2]));
    let eps = splat(f64::from(f32::EPSILON));
    let abs_mask_d = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let miss = _mm_set1_ps(super::MISS);
    let one = _mm_set1_ps(1.0);
    let v_max = coords.v_max.map(|v| _mm_set1_ps(v));
    let mut x = 0;
    while x + 4 <= n {
        let (rx, ry) = split_pairs(rays.as_ptr().add(2 * x));
        let (rx, ry) = (_mm256_cvtps_pd(rx), _mm256_cvtps_pd(ry));
        let w = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(m20, rx), _mm256_mul_pd(m21, ry)),
            m22,
        );
        let nu = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(m00, rx), _mm256_mul_pd(m01, ry)),
            m02,
        );
        let nv = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(m10, rx), _mm256_mul_pd(m11, ry)),
            m12,
        );
        let inv = _mm256_div_pd(_mm256_set1_pd(1.0), w);
        // |w| at most FLT_EPSILON: coordinates (0, 0), as the scalar path has them.
        let finite_w = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_and_pd(w, abs_mask_d), eps);
        let u = _mm256_cvtpd_ps(_mm256_and_pd(_mm256_mul_pd(nu, inv), finite_w));
        let v = _mm256_cvtpd_ps(_mm256_and_pd(_mm256_mul_pd(nv, inv), finite_w));
        // Behind the camera (w <= 0, in double precision) or below the last row shown: a
        // miss. The double mask's lanes become one bit each, then a float mask.
        let behind = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(w, _mm256_setzero_pd()));
        let bit = _mm_set_epi32(8, 4, 2, 1);
        let mut missed = _mm_castsi128_ps(_mm_cmpeq_epi32(
            _mm_and_si128(_mm_set1_epi32(behind), bit),
            bit,
        ));
        if let Some(vm) = v_max {
            missed = _mm_or_ps(missed, _mm_cmpgt_ps(v, vm));
        }
        let u = _mm_blendv_ps(u, miss, missed);
        let v = _mm_blendv_ps(v, miss, missed);
        let (xs, ok_x) = fixed4(u);
        let (ys, ok_y) = fixed4(v);
        let (t0, t1) = lookup4(xs, ys, _mm_and_si128(ok_x, ok_y), tex);
        let px = _mm_loadu_ps(row.as_ptr().add(x));
        let out = _mm_add_ps(_mm_mul_ps(px, _mm_sub_ps(one, t1)), t0);
        _mm_storeu_ps(row.as_mut_ptr().add(x), out);
        x += 4;
    }
    for (p, ray) in row[x..n].iter_mut().zip(rays[2 * x..].chunks_exact(2)) {
        let (u, v) = coords.at(ray[0], ray[1]);
        let t = super::sample_constant2(tex, u, v);
        *p = *p * (1.0 - t[1]) + t[0];
    }
}
