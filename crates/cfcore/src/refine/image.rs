//! The image stage: a borrowed 8-bit grey image and its bilinear samples.

use crate::error::{CoreError, CoreResult};

/// A borrowed 8-bit grey image: `height` rows of `width` pixels, rows `row_stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    pub(super) data: &'a [u8],
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) row_stride: usize,
}

impl<'a> GrayImage<'a> {
    /// Checks that `data` holds `height` rows of `width` pixels `row_stride` apart.
    pub fn new(data: &'a [u8], width: usize, height: usize, row_stride: usize) -> CoreResult<Self> {
        if width < 2 || height < 2 {
            return Err(CoreError::invalid(
                "image",
                format!("must be at least 2x2 pixels, got {height}x{width}"),
            ));
        }
        if row_stride < width {
            return Err(CoreError::invalid(
                "image",
                format!("row stride {row_stride} is smaller than the width {width}"),
            ));
        }
        let needed = (height - 1) * row_stride + width;
        if data.len() < needed {
            return Err(CoreError::invalid(
                "image",
                format!(
                    "buffer holds {} bytes, {height}x{width} with stride {row_stride} needs {needed}",
                    data.len()
                ),
            ));
        }
        Ok(Self {
            data,
            width,
            height,
            row_stride,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Whether (x, y) lies in the pixel centres' hull (false for NaN).
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64
    }

    /// Bilinear intensity at (x, y), or None outside the pixel centres' hull.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f64> {
        self.contains(x, y).then(|| self.bilinear_inside(x, y))
    }

    /// Bilinear intensity at a point that `contains` accepts (a point outside reads a clamped,
    /// wrong value, never out of bounds).
    #[inline(always)]
    pub(super) fn bilinear_inside(&self, x: f64, y: f64) -> f64 {
        debug_assert!(self.contains(x, y));
        // Inside, truncation is the floor (libm's floor is a call on the baseline x86-64
        // target, and this is the refinement's inner loop); `as` saturates.
        let x0 = (x as usize).min(self.width - 1);
        let y0 = (y as usize).min(self.height - 1);
        let fx = x - x0 as f64;
        let fy = y - y0 as f64;
        // At the last column/row the weight of the next one is zero; clamp the index.
        let x1 = (x0 + 1).min(self.width - 1);
        let r0 = y0 * self.row_stride;
        let r1 = (y0 + 1).min(self.height - 1) * self.row_stride;
        // SAFETY: the clamps above keep every index at most (height - 1) row_stride + width - 1,
        // inside `data` (checked in `new`), whatever x and y are.
        let at = |i: usize| f64::from(unsafe { *self.data.get_unchecked(i) });
        let (a, b) = (at(r0 + x0), at(r0 + x1));
        let (c, d) = (at(r1 + x0), at(r1 + x1));
        let top = a + fx * (b - a);
        let bottom = c + fx * (d - c);
        top + fy * (bottom - top)
    }
}

/// The samples `profile[k] = bilinear_inside(p + s_k n)`, s_k = (k - reach) PROFILE_STEP_PX,
/// four at a time: the same double-precision operations in the same order as the scalar
/// loop, so the same values to the bit. Returns how many it wrote (a multiple of four; the
/// caller does the rest).
///
/// # Safety
/// AVX2 must be available, the image narrower than 2^31 pixels, and every sample point in the
/// hull `contains` accepts (or off it by rounding only: indices are clamped as the scalar
/// path clamps them).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn sample_line_avx2(
    image: &GrayImage<'_>,
    p: [f64; 2],
    n: [f64; 2],
    reach: usize,
    profile: &mut [f64],
) -> usize {
    use std::arch::x86_64::*;
    let step = _mm256_set1_pd(super::profile::PROFILE_STEP_PX);
    let (px, py) = (_mm256_set1_pd(p[0]), _mm256_set1_pd(p[1]));
    let (nx, ny) = (_mm256_set1_pd(n[0]), _mm256_set1_pd(n[1]));
    let reach_f = _mm256_set1_pd(reach as f64);
    let zero = _mm_setzero_si128();
    let (last_x, last_y) = (
        _mm_set1_epi32(image.width as i32 - 1),
        _mm_set1_epi32(image.height as i32 - 1),
    );
    let data = image.data;
    let stride = image.row_stride;
    let count = profile.len() / 4 * 4;
    let mut k = 0;
    while k < count {
        let ks = _mm256_set_pd((k + 3) as f64, (k + 2) as f64, (k + 1) as f64, k as f64);
        let s = _mm256_mul_pd(_mm256_sub_pd(ks, reach_f), step);
        let x = _mm256_add_pd(px, _mm256_mul_pd(s, nx));
        let y = _mm256_add_pd(py, _mm256_mul_pd(s, ny));
        // `as usize` truncates and takes a negative (or NaN) to 0; then the last pixel at most.
        let x0 = _mm_min_epi32(_mm_max_epi32(_mm256_cvttpd_epi32(x), zero), last_x);
        let y0 = _mm_min_epi32(_mm_max_epi32(_mm256_cvttpd_epi32(y), zero), last_y);
        let fx = _mm256_sub_pd(x, _mm256_cvtepi32_pd(x0));
        let fy = _mm256_sub_pd(y, _mm256_cvtepi32_pd(y0));
        let (mut xs, mut ys) = ([0i32; 4], [0i32; 4]);
        _mm_storeu_si128(xs.as_mut_ptr().cast(), x0);
        _mm_storeu_si128(ys.as_mut_ptr().cast(), y0);
        // Each row's two taps are adjacent bytes: one 16-bit load per row and lane (the
        // low byte the left tap), split in the vector. In the last column the right tap is
        // the left one (the scalar path's clamp; its weight is zero).
        let (mut top_pair, mut bottom_pair) = ([0i32; 4], [0i32; 4]);
        for lane in 0..4 {
            let (x0, y0) = (xs[lane] as usize, ys[lane] as usize);
            let r0 = y0 * stride;
            let r1 = (y0 + 1).min(image.height - 1) * stride;
            let pair = |i: usize| -> i32 {
                if x0 + 1 < image.width {
                    // Both bytes are in the row (not past the buffer's last pixel).
                    debug_assert!(i + 1 < data.len());
                    i32::from(data.as_ptr().add(i).cast::<u16>().read_unaligned())
                } else {
                    i32::from(*data.get_unchecked(i)) * 0x101
                }
            };
            top_pair[lane] = pair(r0 + x0);
            bottom_pair[lane] = pair(r1 + x0);
        }
        let low = _mm_set1_epi32(0xff);
        let (tp, bp) = (
            _mm_loadu_si128(top_pair.as_ptr().cast()),
            _mm_loadu_si128(bottom_pair.as_ptr().cast()),
        );
        let a = _mm256_cvtepi32_pd(_mm_and_si128(tp, low));
        let b = _mm256_cvtepi32_pd(_mm_srli_epi32(tp, 8));
        let c = _mm256_cvtepi32_pd(_mm_and_si128(bp, low));
        let d = _mm256_cvtepi32_pd(_mm_srli_epi32(bp, 8));
        let top = _mm256_add_pd(a, _mm256_mul_pd(fx, _mm256_sub_pd(b, a)));
        let bottom = _mm256_add_pd(c, _mm256_mul_pd(fx, _mm256_sub_pd(d, c)));
        let value = _mm256_add_pd(top, _mm256_mul_pd(fy, _mm256_sub_pd(bottom, top)));
        _mm256_storeu_pd(profile.as_mut_ptr().add(k), value);
        k += 4;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wide_line_samples_are_the_scalar_ones_to_the_bit() {
        let (w, h, stride) = (29usize, 17usize, 32usize);
        let data: Vec<u8> = (0..h * stride).map(|i| ((i * 37) % 251) as u8).collect();
        let image = GrayImage::new(&data, w, h, stride).unwrap();
        #[cfg(target_arch = "x86_64")]
        if crate::simd::wide_to_compare() {
            let step = super::super::profile::PROFILE_STEP_PX;
            for (p, n, reach) in [
                ([14.3, 8.1], [0.6, 0.8], 9usize),
                ([3.05, 2.5], [-0.28, 0.96], 10),
                ([27.9, 15.95], [0.0, -1.0], 12),
                ([0.5, 0.5], [1.0, 0.0], 2),
                // down the last column (its right tap is clamped) and along the last row
                ([28.0, 8.0], [0.0, 1.0], 8),
                ([20.0, 16.0], [1.0, 0.0], 8),
            ] {
                let mut wide = vec![0.0; 2 * reach + 1];
                let done = unsafe { sample_line_avx2(&image, p, n, reach, &mut wide) };
                assert_eq!(done, wide.len() / 4 * 4);
                for (k, v) in wide.iter().enumerate().take(done) {
                    let s = (k as f64 - reach as f64) * step;
                    let (x, y) = (p[0] + s * n[0], p[1] + s * n[1]);
                    let want = image.bilinear_inside(x.clamp(0.0, 28.0), y.clamp(0.0, 16.0));
                    if image.contains(x, y) {
                        assert_eq!(v.to_bits(), want.to_bits(), "sample {k} of {p:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_wide_samples_never_read_past_a_tight_buffer() {
        // No row padding and nothing after the last pixel: a two-byte read at the
        // bottom-right pixel would leave the buffer (a debug assertion, in tests).
        let (w, h) = (9usize, 7usize);
        let data: Vec<u8> = (0..w * h).map(|i| ((i * 53) % 251) as u8).collect();
        let image = GrayImage::new(&data, w, h, w).unwrap();
        #[cfg(target_arch = "x86_64")]
        if crate::simd::wide_to_compare() {
            let step = super::super::profile::PROFILE_STEP_PX;
            let reach = 8usize;
            // down the last column, through the last pixel at the profile's centre
            let (p, n) = ([8.0, 6.0], [0.0, 1.0]);
            let mut wide = vec![0.0; 2 * reach + 1];
            let done = unsafe { sample_line_avx2(&image, p, n, reach, &mut wide) };
            for (k, v) in wide.iter().enumerate().take(done) {
                let y = p[1] + (k as f64 - reach as f64) * step;
                if image.contains(p[0], y) {
                    let want = image.bilinear_inside(p[0], y);
                    assert_eq!(v.to_bits(), want.to_bits(), "sample {k}");
                }
            }
        }
    }
}
