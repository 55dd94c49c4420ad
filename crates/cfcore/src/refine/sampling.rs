//! Image sampling through a quad: grey levels at points given in the marker's unit square.
//!
//! The code reading and the border checks (`cfvision.vision.decode`) sample a few hundred
//! points per candidate at module centres, quiet-zone rows and border profiles; here one call
//! maps them through the square-to-quad homography and reads them bilinearly, instead of three
//! numpy passes per check.

use super::GrayImage;

type P2 = [f64; 2];

/// The projective map of the unit square onto a quad: (0, 0), (1, 0), (1, 1), (0, 1) to the
/// corners in that order (Heckbert, "Fundamentals of Texture Mapping and Image Warping", 1989,
/// section 2.2.3: the square-to-quad case in closed form).
#[derive(Debug, Clone, Copy)]
pub struct SquareToQuad {
    // x = (a u + b v + c) / (g u + h v + 1), y = (d u + e v + f) / (g u + h v + 1)
    m: [f64; 8],
}

impl SquareToQuad {
    /// None when three corners are collinear (no projective map of the square).
    pub fn new(q: &[P2; 4]) -> Option<Self> {
        let (x0, y0, x1, y1) = (q[0][0], q[0][1], q[1][0], q[1][1]);
        let (x2, y2, x3, y3) = (q[2][0], q[2][1], q[3][0], q[3][1]);
        let (dx1, dy1) = (x1 - x2, y1 - y2);
        let (dx2, dy2) = (x3 - x2, y3 - y2);
        let (sx, sy) = (x0 - x1 + x2 - x3, y0 - y1 + y2 - y3);
        let det = dx1 * dy2 - dx2 * dy1;
        if !det.is_finite() || det.abs() < 1e-12 {
            return None;
        }
        let g = (sx * dy2 - dx2 * sy) / det;
        let h = (dx1 * sy - sx * dy1) / det;
        let m = [
            x1 - x0 + g * x1,
            x3 - x0 + h * x3,
            x0,
            y1 - y0 + g * y1,
            y3 - y0 + h * y3,
            y0,
            g,
            h,
        ];
        m.iter().all(|v| v.is_finite()).then_some(Self { m })
    }

    /// The image point of (u, v); None on the map's horizon.
    #[inline]
    pub fn map(&self, u: f64, v: f64) -> Option<P2> {
        let [a, b, c, d, e, f, g, h] = self.m;
        let w = g * u + h * v + 1.0;
        if w.abs() < 1e-12 {
            return None;
        }
        Some([(a * u + b * v + c) / w, (d * u + e * v + f) / w])
    }
}

/// Bilinear grey levels of `image` at the unit-square points `uv` mapped onto `corners`
/// into `out` (cleared first); false (out unspecified) if the quad is degenerate or a point
/// falls outside the image's pixel centres.
pub fn sample_quad(
    image: &GrayImage<'_>,
    corners: &[P2; 4],
    uv: &[P2],
    out: &mut Vec<f64>,
) -> bool {
    out.clear();
    let Some(map) = SquareToQuad::new(corners) else {
        return false;
    };
    out.reserve(uv.len());
    for &[u, v] in uv {
        match map.map(u, v).and_then(|[x, y]| image.bilinear(x, y)) {
            Some(value) => out.push(value),
            None => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_the_unit_square_onto_the_corners() {
        let q = [[10.0, 12.0], [50.0, 9.0], [57.0, 44.0], [8.0, 40.0]];
        let map = SquareToQuad::new(&q).unwrap();
        for (uv, want) in [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
            .iter()
            .zip(q)
        {
            let got = map.map(uv[0], uv[1]).unwrap();
            assert!((got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9);
        }
        // Projective, not bilinear: the centre maps to the diagonals' crossing.
        let c = map.map(0.5, 0.5).unwrap();
        let cross =
            |p: P2, a: P2, b: P2| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        assert!(cross(c, q[0], q[2]).abs() < 1e-9);
        assert!(cross(c, q[1], q[3]).abs() < 1e-9);
    }

    #[test]
    fn refuses_collinear_corners_and_points_outside() {
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        assert!(SquareToQuad::new(&line).is_none());
        let data: Vec<u8> = (0..100).map(|i| (i % 10 * 20) as u8).collect();
        let img = GrayImage::new(&data, 10, 10, 10).unwrap();
        let q = [[1.0, 1.0], [8.0, 1.0], [8.0, 8.0], [1.0, 8.0]];
        let mut out = Vec::new();
        assert!(sample_quad(&img, &q, &[[0.0, 0.0], [1.0, 1.0]], &mut out));
        assert_eq!(out, vec![20.0, 160.0]);
        // Half-way between columns 1 and 8 (values 20 and 160) on an affine quad.
        assert!(sample_quad(&img, &q, &[[0.5, 0.5]], &mut out));
        assert!((out[0] - 90.0).abs() < 1e-9);
        assert!(!sample_quad(&img, &q, &[[1.2, 0.5]], &mut out));
    }
}
