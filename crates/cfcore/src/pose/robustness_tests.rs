//! Tests of `pose` (robustness tests).

use super::*;

#[test]
fn a_pose_that_overflows_is_refused_naming_the_marker_length() {
    let k = Matrix3::new(250.0, 0.0, 320.0, 0.0, 250.0, 240.0, 0.0, 0.0, 1.0);
    let cam = CameraModel::new(&k, &[0.0; 5]).unwrap();
    let corners = [
        [300.0, 220.0],
        [340.0, 220.0],
        [340.0, 260.0],
        [300.0, 260.0],
    ];
    for length in [1e300, 1e308] {
        let err = pose_from_homography(&corners, &cam, length).unwrap_err();
        assert!(err.to_string().starts_with("marker_length_m: "), "{err}");
        assert!(solve_square_pose(&corners, &cam, length).is_err());
    }
    assert!(pose_from_homography(&corners, &cam, 0.1).is_ok());
}
