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
