//! Tests of `geometry` (tests).

use super::*;
use approx::assert_relative_eq;

fn thesis_camera() -> CameraModel {
    let k = Matrix3::new(
        248.1442, -0.2630, 308.4223, 0.0, 244.0496, 255.1080, 0.0, 0.0, 1.0,
    );
    CameraModel::new(&k, &[0.2141, -0.2542, -0.0035, 0.0015, -0.0708]).unwrap()
}

#[test]
fn wrap_angle_range_and_values() {
    assert_eq!(wrap_angle(PI), -PI);
    assert_eq!(wrap_angle(-PI), -PI);
    assert_relative_eq!(wrap_angle(3.0 * PI / 2.0), -PI / 2.0, epsilon = 1e-15);
    assert_relative_eq!(wrap_angle(-7.0), -7.0 + TAU, epsilon = 1e-15);
    assert_eq!(wrap_angle(0.0), 0.0);
    let tiny = wrap_angle(-1e-300);
    assert!((-PI..PI).contains(&tiny));
    for i in -1000..1000 {
        let a = wrap_angle(i as f64 * 0.37);
        assert!((-PI..PI).contains(&a), "{a}");
    }
}

#[test]
fn rodrigues_round_trip_including_small_and_pi() {
    let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
    for angle in [0.0, 1e-12, 1e-6, 1e-4, 0.3, 1.0, 3.0, PI - 1e-9, PI] {
        let rvec = axis * angle;
        let r = matrix_from_rodrigues(&rvec);
        check_rotation("r", &r).unwrap();
        let back = rodrigues_from_matrix(&r).unwrap();
        let r_back = matrix_from_rodrigues(&back);
        assert_relative_eq!(r_back, r, epsilon = 1e-14);
        assert_relative_eq!(back.norm(), angle, epsilon = 1e-14);
        if angle < PI - 1e-6 {
            assert_relative_eq!(back, rvec, epsilon = 1e-14);
        }
    }
}

#[test]
fn rodrigues_matches_axis_angle_formula() {
    // 90 deg about z maps x to y.
    let r = matrix_from_rodrigues(&Vector3::new(0.0, 0.0, PI / 2.0));
    let expect = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    assert_relative_eq!(r, expect, epsilon = 1e-15);
}

#[test]
fn rejects_non_rotations() {
    let scaled = Matrix3::identity() * 2.0;
    assert!(rodrigues_from_matrix(&scaled).is_err());
    let reflection = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    assert!(euler_zyx_from_matrix(&reflection).is_err());
}

#[test]
fn euler_round_trip() {
    for &(yaw, pitch, roll) in &[
        (0.1, 0.2, 0.3),
        (-3.0, 1.2, 2.9),
        (2.0, -1.5, -0.7),
        (0.0, 0.0, 0.0),
    ] {
        let r = matrix_from_euler_zyx(yaw, pitch, roll);
        let e = euler_zyx_from_matrix(&r).unwrap();
        assert_relative_eq!(e.yaw_rad, yaw, epsilon = 1e-13);
        assert_relative_eq!(e.pitch_rad, pitch, epsilon = 1e-13);
        assert_relative_eq!(e.roll_rad, roll, epsilon = 1e-13);
    }
}

#[test]
fn euler_gimbal_lock_follows_thesis() {
    // pitch = +pi/2: yaw 0.4 and roll 1.1 only matter through roll - yaw (eq. 3.18).
    let r = matrix_from_euler_zyx(0.4, FRAC_PI_2, 1.1);
    let e = euler_zyx_from_matrix(&r).unwrap();
    assert_eq!(e.yaw_rad, 0.0);
    assert_eq!(e.pitch_rad, FRAC_PI_2);
    assert_relative_eq!(e.roll_rad, 0.7, epsilon = 1e-12);
    assert_relative_eq!(
        matrix_from_euler_zyx(e.yaw_rad, e.pitch_rad, e.roll_rad),
        r,
        epsilon = 1e-12
    );
    // pitch = -pi/2: roll + yaw is what is observable (eq. 3.19).
    let r = matrix_from_euler_zyx(0.4, -FRAC_PI_2, 1.1);
    let e = euler_zyx_from_matrix(&r).unwrap();
    assert_eq!(e.pitch_rad, -FRAC_PI_2);
    assert_relative_eq!(e.roll_rad, 1.5, epsilon = 1e-12);
}

#[test]
fn geodesic_angle() {
    let a = matrix_from_euler_zyx(0.3, 0.1, -0.2);
    let d = matrix_from_rodrigues(&Vector3::new(0.0, 0.7, 0.0));
    assert_relative_eq!(rotation_angle_between(&a, &(a * d)), 0.7, epsilon = 1e-14);
    assert_relative_eq!(rotation_angle_between(&a, &a), 0.0, epsilon = 1e-15);
}

#[test]
fn undistort_inverts_distort_on_thesis_lens() {
    let cam = thesis_camera();
    for &(x, y) in &[
        (0.0, 0.0),
        (0.3, -0.2),
        (-0.6, 0.5),
        (0.7, 0.6),
        (-0.9, 0.1),
    ] {
        let px = cam.distort(x, y);
        let back = cam.undistort(px[0], px[1]).unwrap();
        assert_relative_eq!(back[0], x, epsilon = 1e-12);
        assert_relative_eq!(back[1], y, epsilon = 1e-12);
    }
}

#[test]
fn undistort_refuses_points_beyond_the_fold() {
    // The thesis polynomial peaks near r = 0.98 (distorted radius about 0.89): the image
    // corner has no undistorted preimage.
    let cam = thesis_camera();
    assert!(cam.undistort(0.0, 0.0).is_err());
    let err = undistort_points("points_px", &[[300.0, 250.0], [0.0, 0.0]], &cam).unwrap_err();
    assert!(err.to_string().contains("point 1"), "{err}");
}

#[test]
fn pixel_jacobian_matches_finite_differences() {
    let cam = thesis_camera();
    let (x, y) = (0.31, -0.42);
    let (p, jac) = cam.distort_with_jacobian(x, y);
    assert_eq!(p, cam.distort(x, y));
    let h = 1e-6;
    for col in 0..2 {
        let (dx, dy) = if col == 0 { (h, 0.0) } else { (0.0, h) };
        let plus = cam.distort(x + dx, y + dy);
        let minus = cam.distort(x - dx, y - dy);
        for row in 0..2 {
            let fd = (plus[row] - minus[row]) / (2.0 * h);
            assert!((fd - jac[2 * row + col]).abs() < 1e-5, "{row},{col}: {fd}");
        }
    }
    // The normalised Jacobian is the pixel one without K.
    let j = cam.distort_jacobian(x, y);
    assert_relative_eq!(jac[3], cam.fy * j[3], epsilon = 1e-12);
    assert_relative_eq!(jac[0], cam.fx * j[0] + cam.skew * j[2], epsilon = 1e-12);
}

#[test]
fn undistort_near_starts_from_the_guess_and_keeps_a_fold_margin() {
    let cam = thesis_camera();
    let q = [0.42, -0.35];
    let p = cam.distort(q[0], q[1]);
    let from_guess = cam
        .undistort_near(p[0], p[1], [0.4, -0.3], MIN_LENS_JACOBIAN_DET)
        .unwrap();
    assert_relative_eq!(from_guess[0], q[0], epsilon = 1e-12);
    assert_relative_eq!(from_guess[1], q[1], epsilon = 1e-12);
    // Near the fold (r ~ 0.9) the determinant is small: a margin of 0.5 refuses it.
    let near_fold = cam.distort(0.9, 0.0);
    assert!(cam.undistort(near_fold[0], near_fold[1]).is_ok());
    let refused = cam.undistort_near(near_fold[0], near_fold[1], [0.9, 0.0], 0.5);
    assert_eq!(refused, Err(UndistortFailure::Folded));
}

#[test]
fn camera_matrix_checks() {
    let mut k = Matrix3::new(250.0, 0.0, 320.0, 0.0, 250.0, 240.0, 0.0, 0.0, 1.0);
    assert!(CameraModel::new(&k, &[0.0; 5]).is_ok());
    k[(1, 1)] = 0.0;
    let err = CameraModel::new(&k, &[0.0; 5]).unwrap_err();
    assert!(matches!(err, CoreError::Singular { .. }));
    k[(1, 1)] = 250.0;
    k[(2, 0)] = 0.5;
    assert!(CameraModel::new(&k, &[0.0; 5]).is_err());
}

/// The thesis camera with a rational model that is one-to-one over the whole 640x480 frame.
fn rational_camera() -> CameraModel {
    let k = Matrix3::new(
        248.1442, -0.2630, 308.4223, 0.0, 244.0496, 255.1080, 0.0, 0.0, 1.0,
    );
    let d = [
        0.115493, 0.610741, -0.0035, 0.0015, 0.0371053, -0.0934049, 0.822691, 0.118324,
    ];
    CameraModel::with_lens(&k, LensDistortion::Rational(d)).unwrap()
}

/// A 640x480 fisheye whose frame corners see about 74 degrees off the axis.
fn fisheye_camera() -> CameraModel {
    let k = Matrix3::new(300.0, 0.0, 321.5, 0.0, 299.0, 238.2, 0.0, 0.0, 1.0);
    let d = [0.03, -0.01, 0.002, -0.0005];
    CameraModel::with_lens(&k, LensDistortion::Fisheye(d)).unwrap()
}

#[test]
fn wide_lenses_undistort_the_whole_frame() {
    for cam in [rational_camera(), fisheye_camera()] {
        for i in 0..=32 {
            for j in 0..=24 {
                let (u, v) = (i as f64 * 20.0 - 0.5, j as f64 * 20.0 - 0.5);
                let p = cam
                    .undistort(u, v)
                    .unwrap_or_else(|e| panic!("{u},{v}: {e:?}"));
                let back = cam.distort(p[0], p[1]);
                assert!((back[0] - u).abs() < 1e-9 && (back[1] - v).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn every_model_has_the_jacobian_of_finite_differences() {
    let h = 1e-6;
    for cam in [thesis_camera(), rational_camera(), fisheye_camera()] {
        for &(x, y) in &[
            (0.31, -0.42),
            (1.7, 0.9),
            (-2.5, -1.1),
            (1e-9, 2e-9),
            (0.0, 0.0),
        ] {
            if cam.lens.name() == "brown5" && x * x + y * y > 0.9 {
                continue; // the Brown polynomial is only meaningful inside its fold
            }
            let (_, jac) = cam.distort_with_jacobian(x, y);
            for col in 0..2 {
                let (dx, dy) = if col == 0 { (h, 0.0) } else { (0.0, h) };
                let plus = cam.distort(x + dx, y + dy);
                let minus = cam.distort(x - dx, y - dy);
                for row in 0..2 {
                    let fd = (plus[row] - minus[row]) / (2.0 * h);
                    let got = jac[2 * row + col];
                    assert!(
                        (fd - got).abs() < 1e-5 * (1.0 + got.abs()),
                        "{x},{y}: {fd} {got}"
                    );
                }
            }
        }
    }
}

#[test]
fn brown_is_the_rational_model_without_a_denominator() {
    let k = Matrix3::new(250.0, 0.1, 320.0, 0.0, 251.0, 240.0, 0.0, 0.0, 1.0);
    let b = [0.2141, -0.2542, -0.0035, 0.0015, -0.0708];
    let brown = CameraModel::new(&k, &b).unwrap();
    let mut r = [0.0; 8];
    r[..5].copy_from_slice(&b);
    let rational = CameraModel::with_lens(&k, LensDistortion::Rational(r)).unwrap();
    for &(x, y) in &[(0.1, 0.2), (-0.5, 0.3), (0.6, -0.6)] {
        assert_eq!(
            brown.distort_with_jacobian(x, y),
            rational.distort_with_jacobian(x, y)
        );
    }
}

#[test]
fn a_rational_pole_is_no_lens() {
    // 1 - s has its pole at r = 1: nothing beyond is reached, nothing there is a solution.
    let k = Matrix3::new(250.0, 0.0, 320.0, 0.0, 250.0, 240.0, 0.0, 0.0, 1.0);
    let d = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0];
    let cam = CameraModel::with_lens(&k, LensDistortion::Rational(d)).unwrap();
    assert!(cam.distort_norm(1.5, 0.0).0.is_nan());
    let inside = cam.distort(0.5, 0.0);
    assert_relative_eq!(
        cam.undistort(inside[0], inside[1]).unwrap()[0],
        0.5,
        epsilon = 1e-12
    );
}

#[test]
fn lens_coefficients_are_checked() {
    let brown = LensDistortion::from_coeffs(&[0.1, 0.2, 0.0, 0.0], None).unwrap();
    assert_eq!(brown, LensDistortion::Brown5([0.1, 0.2, 0.0, 0.0, 0.0]));
    assert_eq!(
        LensDistortion::from_coeffs(&[0.0; 8], None).unwrap().name(),
        "rational"
    );
    let fisheye = LensDistortion::from_coeffs(&[0.1; 4], Some("fisheye")).unwrap();
    assert_eq!(fisheye.coeffs(), &[0.1; 4]);
    for (coeffs, model, name) in [
        (&[0.0; 6][..], None, "dist_coeffs"),
        (&[0.0; 5][..], Some("fisheye"), "dist_coeffs"),
        (&[0.0; 5][..], Some("rational"), "dist_coeffs"),
        (&[0.0; 5][..], Some("kannala"), "lens_model"),
        (
            &[0.0, f64::NAN, 0.0, 0.0][..],
            Some("fisheye"),
            "dist_coeffs",
        ),
    ] {
        let err = LensDistortion::from_coeffs(coeffs, model).unwrap_err();
        assert_eq!(err.name(), name, "{err}");
    }
}
