//! `bowed_plane_uv`'s rays four at a time with AVX2 (chosen at run time; the scalar loop is
//! the reference): the same double-precision operations in the same order, so the same
//! coordinates to the bit. The loop is bound by its divisions, which AVX2 does four at once.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Appends the (u, v) of each (x, y) ray pair in `rays` (a multiple of 4 pairs) to `out`.
///
/// # Safety
/// AVX2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn uv(
    rays: &[f32],
    sheet: &super::BowedSheet,
    h: &[[f64; 3]; 3],
    out: &mut Vec<f32>,
) {
    let d = _mm256_set1_pd;
    let r = &sheet.r_o_c;
    let row = |i: usize| (d(r[i][0]), d(r[i][1]), d(r[i][2]));
    let ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)) = (row(0), row(1), row(2));
    let hm = |i: usize| (d(h[i][0]), d(h[i][1]), d(h[i][2]));
    let ((h00, h01, h02), (h10, h11, h12), (h20, h21, h22)) = (hm(0), hm(1), hm(2));
    let (p0, p1, p2) = (d(sheet.p_o[0]), d(sheet.p_o[1]), d(sheet.p_o[2]));
    let (s, b, one) = (d(sheet.sag_m), d(sheet.half_m), d(1.0));
    let tiny = d(1e-12);
    let abs_mask = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let lin = |a: __m256d, x: __m256d, bb: __m256d, y: __m256d, c: __m256d| {
        _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(a, x), _mm256_mul_pd(bb, y)), c)
    };
    for quad in rays.chunks_exact(8) {
        let lo = _mm_loadu_ps(quad.as_ptr());
        let hi = _mm_loadu_ps(quad.as_ptr().add(4));
        let x = _mm256_cvtps_pd(_mm_shuffle_ps::<0b10_00_10_00>(lo, hi));
        let y = _mm256_cvtps_pd(_mm_shuffle_ps::<0b11_01_11_01>(lo, hi));
        let dx = lin(r00, x, r01, y, r02);
        let dy = lin(r10, x, r11, y, r12);
        let dz = lin(r20, x, r21, y, r22);
        // |dz| > 1e-12 or 1e-12 (NaN compares false: 1e-12), as np.where has it
        let keep = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_and_pd(dz, abs_mask), tiny);
        let dz = _mm256_blendv_pd(tiny, dz, keep);
        let mut z = _mm256_setzero_pd();
        for _ in 0..sheet.steps {
            let t = _mm256_div_pd(_mm256_sub_pd(z, p2), dz);
            let u = _mm256_div_pd(_mm256_add_pd(p0, _mm256_mul_pd(t, dx)), b);
            z = _mm256_mul_pd(s, _mm256_sub_pd(one, _mm256_mul_pd(u, u)));
        }
        let t = _mm256_div_pd(_mm256_sub_pd(z, p2), dz);
        let xo = _mm256_add_pd(p0, _mm256_mul_pd(t, dx));
        let yo = _mm256_add_pd(p1, _mm256_mul_pd(t, dy));
        let q0 = lin(h00, xo, h01, yo, h02);
        let q1 = lin(h10, xo, h11, yo, h12);
        let q2 = lin(h20, xo, h21, yo, h22);
        let u = _mm256_cvtpd_ps(_mm256_div_pd(q0, q2));
        let v = _mm256_cvtpd_ps(_mm256_div_pd(q1, q2));
        // (u0 v0 u1 v1), (u2 v2 u3 v3)
        let mut pairs = [0.0f32; 8];
        _mm_storeu_ps(pairs.as_mut_ptr(), _mm_unpacklo_ps(u, v));
        _mm_storeu_ps(pairs.as_mut_ptr().add(4), _mm_unpackhi_ps(u, v));
        out.extend_from_slice(&pairs);
    }
}
