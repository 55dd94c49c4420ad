//! Robustness tests of `kalman`.

use super::*;

fn one_axis() -> KalmanConfig {
    KalmanConfig {
        accel_noise: vec![1.0],
        meas_noise: vec![0.01],
        angular: vec![false],
        gate_nis: 16.0,
        max_rejections: 3,
        decay_alpha: 0.85,
        n_max: 25,
        initial_var: 1.0,
    }
}

#[test]
fn too_many_axes_are_refused_before_allocating() {
    let mut cfg = one_axis();
    cfg.accel_noise = vec![1.0; MAX_AXES + 1];
    cfg.meas_noise = vec![1.0; MAX_AXES + 1];
    cfg.angular = vec![false; MAX_AXES + 1];
    let err = PoseKalman::new(cfg).unwrap_err();
    assert!(err.to_string().starts_with("n_axes: "), "{err}");
}

#[test]
fn an_overflowing_step_changes_nothing() {
    let mut kf = PoseKalman::new(one_axis()).unwrap();
    kf.update(&[1.0], None).unwrap();
    let (x, p) = (kf.x().clone(), kf.p().clone());
    let err = kf.predict(1e100).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("dt_s: the covariance overflows"),
        "{err}"
    );
    assert_eq!((kf.x(), kf.p()), (&x, &p));
}
