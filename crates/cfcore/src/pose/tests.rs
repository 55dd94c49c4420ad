//! Tests of `pose` (tests).

use super::*;
use crate::geometry::{matrix_from_euler_zyx, matrix_from_rodrigues};
use approx::assert_relative_eq;

fn thesis_camera() -> CameraModel {
    let k = Matrix3::new(
        248.1442, -0.2630, 308.4223, 0.0, 244.0496, 255.1080, 0.0, 0.0, 1.0,
    );
    CameraModel::new(&k, &[0.2141, -0.2542, -0.0035, 0.0015, -0.0708]).unwrap()
}

fn project(r: &Matrix3<f64>, t: &Vector3<f64>, length: f64, cam: &CameraModel) -> [[f64; 2]; 4] {
    let model = square_model_points(length / 2.0);
    let mut out = [[0.0; 2]; 4];
    for (m, o) in model.iter().zip(out.iter_mut()) {
        let p = r * Vector3::new(m[0], m[1], 0.0) + t;
        *o = cam.distort(p[0] / p[2], p[1] / p[2]);
    }
    out
}

/// A marker facing the camera (its z toward the camera), tilted by (yaw, pitch, roll).
fn marker_rotation(yaw: f64, pitch: f64, roll: f64) -> Matrix3<f64> {
    let facing = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    matrix_from_euler_zyx(yaw, pitch, roll) * facing
}

#[test]
fn ippe_recovers_exact_pose() {
    let cam = thesis_camera();
    let r = marker_rotation(0.2, -0.4, 0.1);
    let t = Vector3::new(0.1, -0.05, 1.2);
    let corners = project(&r, &t, 0.2, &cam);
    let sols = solve_square_pose(&corners, &cam, 0.2).unwrap();
    assert!(sols[0].reprojection_error_px < 1e-9);
    assert!(sols[1].reprojection_error_px > sols[0].reprojection_error_px);
    assert_relative_eq!(sols[0].rotation, r, epsilon = 1e-9);
    assert_relative_eq!(sols[0].tvec, t, epsilon = 1e-9);
    assert_relative_eq!(matrix_from_rodrigues(&sols[0].rvec), r, epsilon = 1e-12);
    for s in &sols {
        check_rotation("s", &s.rotation).unwrap();
    }
}

#[test]
fn homography_decomposition_recovers_exact_pose() {
    let cam = thesis_camera();
    let r = marker_rotation(-0.3, 0.5, 0.2);
    let t = Vector3::new(-0.2, 0.1, 2.0);
    let corners = project(&r, &t, 0.2, &cam);
    let sol = pose_from_homography(&corners, &cam, 0.2).unwrap();
    assert_relative_eq!(sol.rotation, r, epsilon = 1e-9);
    assert_relative_eq!(sol.tvec, t, epsilon = 1e-9);
    assert!(sol.reprojection_error_px < 1e-9);
}

#[test]
fn rejects_bad_corners_and_length() {
    let cam = thesis_camera();
    let good = [
        [300.0, 240.0],
        [340.0, 240.0],
        [340.0, 280.0],
        [300.0, 280.0],
    ];
    assert!(solve_square_pose(&good, &cam, 0.2).is_ok());
    assert!(solve_square_pose(&good, &cam, 0.0).is_err());
    assert!(solve_square_pose(&good, &cam, -1.0).is_err());
    let repeated = [good[0], good[0], good[2], good[3]];
    let collinear = [
        [300.0, 240.0],
        [320.0, 240.0],
        [340.0, 240.0],
        [300.0, 280.0],
    ];
    let bowtie = [good[0], good[2], good[1], good[3]];
    let line = [
        [300.0, 240.0],
        [310.0, 250.0],
        [320.0, 260.0],
        [330.0, 270.0],
    ];
    for bad in [repeated, collinear, bowtie, line] {
        let err = solve_square_pose(&bad, &cam, 0.2).unwrap_err();
        assert!(
            matches!(
                err,
                CoreError::Degenerate {
                    name: "corners_px",
                    ..
                }
            ),
            "{err}"
        );
        assert!(pose_from_homography(&bad, &cam, 0.2).is_err());
    }
}

fn with_error(rotation: Matrix3<f64>, err: f64) -> PoseSolution {
    PoseSolution {
        rotation,
        tvec: Vector3::new(0.0, 0.0, 1.0),
        rvec: rodrigues_from_rotation(&rotation),
        reprojection_error_px: err,
    }
}

#[test]
fn select_pose_rules() {
    let ra = marker_rotation(0.0, 0.3, 0.0);
    let rb = marker_rotation(0.0, -0.3, 0.0);
    let clear = [with_error(ra, 0.1), with_error(rb, 1.0)];
    let close = [with_error(ra, 0.9), with_error(rb, 1.0)];
    // Clear winner: lowest error, reference ignored.
    let c = select_pose(&clear, Some(&rb), 0.6).unwrap();
    assert_eq!(
        c,
        PoseChoice {
            index: 0,
            ambiguous: false
        }
    );
    // Ambiguous: nearest to the reference.
    let c = select_pose(&close, Some(&rb), 0.6).unwrap();
    assert_eq!(
        c,
        PoseChoice {
            index: 1,
            ambiguous: true
        }
    );
    // Ambiguous without reference: lowest error.
    let c = select_pose(&close, None, 0.6).unwrap();
    assert_eq!(
        c,
        PoseChoice {
            index: 0,
            ambiguous: true
        }
    );
    // Unsorted input still picks the lowest error.
    let swapped = [close[1], close[0]];
    assert_eq!(select_pose(&swapped, None, 0.6).unwrap().index, 1);
    assert!(select_pose(&[], None, 0.6).is_err());
    assert!(select_pose(&close, None, 1.5).is_err());
    assert!(select_pose(&close, Some(&(ra * 2.0)), 0.6).is_err());
    let single = select_pose(&close[..1], Some(&rb), 0.6).unwrap();
    assert_eq!(
        single,
        PoseChoice {
            index: 0,
            ambiguous: false
        }
    );
}
