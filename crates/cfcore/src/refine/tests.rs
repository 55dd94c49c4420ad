//! Refinement of rendered squares: accuracy, failure modes and both windings.

use super::profile::LEVEL_FAR_STEPS;
use super::vec2::cross;
use super::*;

/// Renders a dark square (value `dark`) on `bright`, with each pixel the area-weighted mean
/// (supersampled `ss` x `ss`), so the true edge sits exactly on the geometric line.
fn render_square(w: usize, h: usize, corners: &[P2; 4], ss: usize) -> Vec<u8> {
    let inside = |x: f64, y: f64| {
        let mut sign = 0.0;
        for i in 0..4 {
            let a = corners[i];
            let b = corners[(i + 1) % 4];
            let c = cross(sub(b, a), sub([x, y], a));
            if sign == 0.0 {
                sign = c.signum();
            } else if c * sign < 0.0 {
                return false;
            }
        }
        true
    };
    supersample(w, h, ss, inside)
}

/// A w x h image, 30 where `inside(x, y)` and 220 elsewhere, each pixel the mean of
/// ss x ss point samples (pixel centres at integer coordinates).
pub(super) fn supersample(
    w: usize,
    h: usize,
    ss: usize,
    inside: impl Fn(f64, f64) -> bool,
) -> Vec<u8> {
    let mut img = vec![0u8; w * h];
    for r in 0..h {
        for c in 0..w {
            let mut acc = 0.0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let x = c as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
                    let y = r as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64;
                    acc += if inside(x, y) { 30.0 } else { 220.0 };
                }
            }
            img[r * w + c] = (acc / (ss * ss) as f64).round() as u8;
        }
    }
    img
}

fn max_err(a: &[P2; 4], b: &[P2; 4]) -> f64 {
    (0..4).map(|i| norm(sub(a[i], b[i]))).fold(0.0, f64::max)
}

#[test]
fn crossing_finds_the_midpoint_nearest_the_centre() {
    // A step from 20 to 200 blurred into a linear ramp over s in [-0.5, 0.5] around
    // s = 0.3, sampled every PROFILE_STEP_PX from -3 to 3 px.
    let reach = LEVEL_FAR_STEPS;
    let edge = 0.3;
    let profile: Vec<f64> = (0..=2 * reach)
        .map(|k| {
            let s = (k as f64 - reach as f64) * PROFILE_STEP_PX;
            20.0 + 180.0 * (s - edge + 0.5).clamp(0.0, 1.0)
        })
        .collect();
    let bright = bright_level(&profile, reach);
    assert_eq!(bright, 200.0);
    let x = crossing(&profile, reach, bright, 20.0).unwrap();
    assert!((x - edge).abs() < 1e-12, "{x}");
    // Too little contrast: no crossing.
    assert!(crossing(&profile, reach, bright, 195.0).is_none());
}

#[test]
fn bilinear_interpolates_and_refuses_outside() {
    let data = [0u8, 100, 50, 150];
    let img = GrayImage::new(&data, 2, 2, 2).unwrap();
    assert_eq!(img.bilinear(0.5, 0.0), Some(50.0));
    assert_eq!(img.bilinear(0.5, 0.5), Some(75.0));
    assert_eq!(img.bilinear(1.0, 1.0), Some(150.0));
    assert_eq!(img.bilinear(-0.01, 0.0), None);
    assert_eq!(img.bilinear(0.0, 1.01), None);
}

#[test]
fn image_rejects_short_buffer() {
    let data = [0u8; 10];
    assert!(GrayImage::new(&data, 4, 3, 4).is_err());
    assert!(GrayImage::new(&data, 4, 2, 3).is_err());
}

#[test]
fn refines_a_rotated_square_to_a_small_fraction_of_a_pixel() {
    let truth = [[40.3, 30.7], [90.1, 38.2], [82.6, 88.0], [32.8, 80.5]];
    let img = render_square(128, 120, &truth, 8);
    let image = GrayImage::new(&img, 128, 120, 128).unwrap();
    let rough = [[41.3, 29.9], [89.2, 39.0], [83.5, 87.1], [32.0, 81.6]];
    let out = refine_quad(&image, &rough, None, &RefineConfig::default()).unwrap();
    assert!(out.ok(), "{}", out.status.describe());
    assert!(max_err(&out.corners, &truth) < 0.05, "{:?}", out.corners);
}

#[test]
fn keeps_clockwise_and_counter_clockwise_order() {
    let truth = [[20.0, 20.0], [60.0, 20.0], [60.0, 60.0], [20.0, 60.0]];
    let img = render_square(80, 80, &truth, 4);
    let image = GrayImage::new(&img, 80, 80, 80).unwrap();
    let mut rev = truth;
    rev.reverse();
    for quad in [truth, rev] {
        let out = refine_quad(&image, &quad, None, &RefineConfig::default()).unwrap();
        assert!(out.ok(), "{}", out.status.describe());
        assert!(max_err(&out.corners, &quad) < 0.05);
    }
}

#[test]
fn fails_cleanly_when_the_quad_leaves_the_image() {
    let truth = [[-10.0, 20.0], [40.0, 20.0], [40.0, 60.0], [-10.0, 60.0]];
    let img = render_square(80, 80, &truth, 2);
    let image = GrayImage::new(&img, 80, 80, 80).unwrap();
    let out = refine_quad(&image, &truth, None, &RefineConfig::default()).unwrap();
    assert!(!out.ok());
    assert_eq!(out.corners, truth);
}

#[test]
fn fails_on_a_flat_image() {
    let img = vec![128u8; 64 * 64];
    let image = GrayImage::new(&img, 64, 64, 64).unwrap();
    let quad = [[10.0, 10.0], [50.0, 10.0], [50.0, 50.0], [10.0, 50.0]];
    let out = refine_quad(&image, &quad, None, &RefineConfig::default()).unwrap();
    assert!(matches!(out.status, RefineStatus::TooFewPoints { .. }));
}

#[test]
fn rejects_bad_arguments() {
    let img = vec![0u8; 16];
    let image = GrayImage::new(&img, 4, 4, 4).unwrap();
    let quad = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [f64::NAN, 3.0]];
    assert!(refine_quad(&image, &quad, None, &RefineConfig::default()).is_err());
    let quad = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]];
    let config = RefineConfig { search_px: 100.0 };
    assert!(refine_quad(&image, &quad, None, &config).is_err());
}

fn thesis_lens() -> CameraModel {
    let k = nalgebra::Matrix3::new(
        248.1442, -0.263, 308.4223, 0.0, 244.0496, 255.108, 0.0, 0.0, 1.0,
    );
    CameraModel::new(&k, &[0.2141, -0.2542, -0.0035, 0.0015, -0.0708]).unwrap()
}

#[test]
fn refines_a_curved_square_in_undistorted_space() {
    let lens = thesis_lens();
    // A square in undistorted normalised coordinates, rendered through the lens.
    let sq = [[0.15, -0.25], [0.55, -0.22], [0.52, 0.18], [0.12, 0.15]];
    let (w, h) = (640usize, 480usize);
    let bbox: Vec<P2> = sq.iter().map(|q| lens.distort(q[0], q[1])).collect();
    let (x_lo, x_hi) = (
        bbox.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min) - 4.5,
        bbox.iter().map(|p| p[0]).fold(0.0, f64::max) + 4.5,
    );
    let (y_lo, y_hi) = (
        bbox.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) - 4.5,
        bbox.iter().map(|p| p[1]).fold(0.0, f64::max) + 4.5,
    );
    // Only samples near the square are undistorted (the rest of the frame is bright).
    let img = supersample(w, h, 4, |x, y| {
        if x < x_lo || x > x_hi || y < y_lo || y > y_hi {
            return false;
        }
        let q = lens.undistort(x, y).unwrap();
        (0..4).all(|i| cross(sub(sq[(i + 1) % 4], sq[i]), sub(q, sq[i])) > 0.0)
    });
    let image = GrayImage::new(&img, w, h, w).unwrap();
    let truth: [P2; 4] = [bbox[0], bbox[1], bbox[2], bbox[3]];
    let rough = [
        [truth[0][0] + 1.0, truth[0][1] - 0.8],
        [truth[1][0] - 0.7, truth[1][1] + 0.9],
        [truth[2][0] + 0.6, truth[2][1] + 1.0],
        [truth[3][0] - 1.0, truth[3][1] - 0.5],
    ];
    let with_lens = refine_quad(&image, &rough, Some(&lens), &RefineConfig::default()).unwrap();
    assert!(with_lens.ok(), "{}", with_lens.status.describe());
    let err_lens = max_err(&with_lens.corners, &truth);
    assert!(err_lens < 0.05, "with lens: {err_lens}");
    let plain = refine_quad(&image, &rough, None, &RefineConfig::default()).unwrap();
    if plain.ok() {
        assert!(max_err(&plain.corners, &truth) > 2.0 * err_lens);
    }
    // With no lens model, curved edges fitted in the image find the corners too.
    let curved = refine_quad_curved(&image, &rough, &RefineConfig::default()).unwrap();
    assert!(curved.ok(), "{}", curved.status.describe());
    assert_eq!(curved.method, RefineMethod::Curves);
    let err_curved = max_err(&curved.corners, &truth);
    assert!(err_curved < 0.1, "curved, no lens: {err_curved}");
    if plain.ok() {
        assert!(err_curved < max_err(&plain.corners, &truth));
    }
    let bad = RefineConfig { search_px: 100.0 };
    assert!(refine_quad_curved(&image, &rough, &bad).is_err());
}
