//! Tests of `marker_set`: synthetic views of a three-marker map from known poses.

use super::*;
use crate::geometry::rotation_angle_between;

fn camera() -> CameraModel {
    CameraModel::new(
        &Matrix3::new(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0),
        &[-0.1, 0.05, 0.001, -0.001, 0.0],
    )
    .unwrap()
}

/// The target at the origin, one marker to its right on the same wall, one turned 30 deg
/// about the wall's vertical and set below.
fn map() -> Vec<MarkerPlacement> {
    vec![
        MarkerPlacement::target(7, 0.2),
        MarkerPlacement {
            id: 8,
            half_length_m: 0.075,
            r_t_o: Matrix3::identity(),
            t_t_o: Vector3::new(0.45, 0.05, 0.0),
        },
        MarkerPlacement {
            id: 9,
            half_length_m: 0.1,
            r_t_o: matrix_from_rodrigues(&Vector3::new(0.0, 0.5, 0.0)),
            t_t_o: Vector3::new(-0.4, -0.25, 0.05),
        },
    ]
}

/// The pose of T in the camera: 1.5 m in front, looking at it slightly from the side.
fn truth() -> (Matrix3<f64>, Vector3<f64>) {
    (
        matrix_from_rodrigues(&Vector3::new(3.0, 0.15, 0.1)),
        Vector3::new(0.05, -0.02, 1.5),
    )
}

fn project(place: &MarkerPlacement, r: &Matrix3<f64>, t: &Vector3<f64>, cam: &CameraModel) -> Quad {
    let mut out = [[0.0; 2]; 4];
    for (o, p) in out.iter_mut().zip(corners_in_target(place)) {
        let q = r * Vector3::new(p[0], p[1], p[2]) + t;
        *o = cam.distort(q[0] / q[2], q[1] / q[2]);
    }
    out
}

fn views(places: &[MarkerPlacement]) -> Vec<MarkerView> {
    let (r, t) = truth();
    let cam = camera();
    places
        .iter()
        .map(|p| MarkerView {
            placement: *p,
            corners_px: project(p, &r, &t, &cam),
        })
        .collect()
}

#[test]
fn the_target_alone_is_the_single_marker_path_exactly() {
    let v = views(&map()[..1]);
    let got = solve_marker_set_pose(&v, &camera()).unwrap();
    let want = solve_square_pose(&v[0].corners_px, &camera(), 0.2).unwrap();
    assert_eq!(got.markers_used, 1);
    assert_eq!(got.solutions, want.to_vec());
}

#[test]
fn one_other_marker_alone_gives_both_candidates_in_the_target_frame() {
    let v = views(&map()[1..2]);
    let got = solve_marker_set_pose(&v, &camera()).unwrap();
    assert_eq!(got.solutions.len(), 2);
    let (r, t) = truth();
    let best = &got.solutions[0];
    assert!(rotation_angle_between(&best.rotation, &r) < 1e-6);
    assert!((best.tvec - t).norm() < 1e-6);
}

#[test]
fn all_markers_recover_the_pose_even_without_the_target() {
    let cam = camera();
    let (r, t) = truth();
    for places in [map(), map()[1..].to_vec()] {
        let got = solve_marker_set_pose(&views(&places), &cam).unwrap();
        assert_eq!(got.markers_used, places.len());
        assert_eq!(got.solutions.len(), 1);
        let s = &got.solutions[0];
        assert!(rotation_angle_between(&s.rotation, &r) < 1e-9);
        assert!((s.tvec - t).norm() < 1e-9);
        assert!(s.reprojection_error_px < 1e-6);
    }
}

#[test]
fn a_degenerate_quad_among_several_is_skipped() {
    let mut v = views(&map());
    v[1].corners_px[2] = v[1].corners_px[1];
    let got = solve_marker_set_pose(&v, &camera()).unwrap();
    assert_eq!(got.markers_used, 2);
    assert_eq!(got.skipped.len(), 1);
    assert_eq!(got.skipped[0].0, 1);
    let (r, _) = truth();
    assert!(rotation_angle_between(&got.solutions[0].rotation, &r) < 1e-9);
}

#[test]
fn a_misplaced_marker_is_dropped_as_an_outlier() {
    let mut v = views(&map());
    // The map puts marker 8 ten centimetres from where it is.
    v[1].placement.t_t_o[1] += 0.1;
    let got = solve_marker_set_pose(&v, &camera()).unwrap();
    assert_eq!(got.markers_used, 2);
    assert_eq!(got.skipped.len(), 1);
    assert!(got.skipped[0].1.to_string().contains("an outlier"));
    let (_, t) = truth();
    assert!((got.solutions[0].tvec - t).norm() < 1e-6);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let cam = camera();
    assert!(solve_marker_set_pose(&[], &cam).is_err());
    let mut v = views(&map());
    v[2].corners_px[0][0] = f64::NAN;
    let err = solve_marker_set_pose(&v, &cam).unwrap_err();
    assert_eq!(err.name(), "corners_px");
    let mut v = views(&map());
    v[0].placement.half_length_m = -1.0;
    assert_eq!(
        solve_marker_set_pose(&v, &cam).unwrap_err().name(),
        "half_lengths"
    );
    let mut v = views(&map());
    v[0].placement.r_t_o[(0, 0)] = 2.0;
    assert_eq!(
        solve_marker_set_pose(&v, &cam).unwrap_err().name(),
        "rotations"
    );
    // Every quad degenerate: the first one's error.
    let mut v = views(&map());
    for view in &mut v {
        view.corners_px[1] = view.corners_px[0];
    }
    let err = solve_marker_set_pose(&v, &cam).unwrap_err();
    assert!(err.to_string().contains("coincide"), "{err}");
}
