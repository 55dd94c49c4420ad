//! Unit tests of `kalman`.

use super::*;
use approx::assert_relative_eq;
use std::f64::consts::PI;

fn config(n: usize) -> KalmanConfig {
    KalmanConfig {
        accel_noise: vec![0.5; n],
        meas_noise: vec![0.04; n],
        angular: (0..n).map(|i| i == 0).collect(),
        gate_nis: 16.0,
        max_rejections: 3,
        decay_alpha: 0.85,
        n_max: 25,
        initial_var: 1.0,
    }
}

#[test]
fn predict_matches_dense_f_p_ft_plus_q() {
    let mut kf = PoseKalman::new(config(2)).unwrap();
    kf.reset(Some(&[0.1, 2.0])).unwrap();
    kf.update(&[0.2, 2.1], None).unwrap();
    let p0 = kf.p().clone();
    let x0 = kf.x().clone();
    let dt = 0.037;
    kf.predict(dt).unwrap();
    let mut f = DMatrix::identity(4, 4);
    f[(0, 1)] = dt;
    f[(2, 3)] = dt;
    let mut q = DMatrix::zeros(4, 4);
    for a in 0..2 {
        let (i, j) = (2 * a, 2 * a + 1);
        q[(i, i)] = 0.5 * dt.powi(4) / 4.0;
        q[(i, j)] = 0.5 * dt.powi(3) / 2.0;
        q[(j, i)] = q[(i, j)];
        q[(j, j)] = 0.5 * dt * dt;
    }
    let want_p = &f * &p0 * f.transpose() + q;
    let want_x = &f * &x0;
    assert_relative_eq!(kf.p().clone(), want_p, epsilon = 1e-15);
    assert_relative_eq!(kf.x().clone(), want_x, epsilon = 1e-15);
}

#[test]
fn scalar_update_matches_hand_computation() {
    // One axis, P = diag(1, 1), R = 0.04: S = 1.04, K = (1/1.04, 0), x = z / 1.04.
    let mut cfg = config(1);
    cfg.angular = vec![false];
    let mut kf = PoseKalman::new(cfg).unwrap();
    let out = kf.update(&[0.52], None).unwrap();
    assert!(out.accepted && !out.forced);
    assert_relative_eq!(out.nis, 0.52 * 0.52 / 1.04, epsilon = 1e-15);
    assert_relative_eq!(kf.x()[0], 0.5, epsilon = 1e-15);
    // Joseph: (1 - K)^2 * 1 + K^2 * 0.04 = R / (1 + R) for P = 1.
    assert_relative_eq!(kf.p()[(0, 0)], 0.04 / 1.04, epsilon = 1e-15);
    assert_relative_eq!(kf.p()[(1, 1)], 1.0, epsilon = 1e-15);
}

#[test]
fn yaw_innovation_wraps_across_pi() {
    let mut kf = PoseKalman::new(config(1)).unwrap();
    kf.reset(Some(&[PI - 0.05])).unwrap();
    // The measurement -pi + 0.05 is 0.1 rad away, not 2 pi - 0.1.
    let out = kf.update(&[-PI + 0.05], None).unwrap();
    assert!(out.accepted);
    let k = 1.0 / 1.04;
    assert_relative_eq!(out.nis, 0.01 / 1.04, epsilon = 1e-12);
    assert_relative_eq!(kf.x()[0], wrap_pi(PI - 0.05 + 0.1 * k), epsilon = 1e-12);
    assert!(kf.x()[0] < 0.0 && kf.x()[0] >= -PI);
}

#[test]
fn gating_rejects_then_forces() {
    let mut kf = PoseKalman::new(config(2)).unwrap();
    kf.reset(Some(&[0.0, 0.0])).unwrap();
    for i in 1..=3 {
        let out = kf.update(&[0.0, 50.0], None).unwrap();
        assert!(!out.accepted, "update {i} should be gated out");
        assert_eq!(kf.rejections(), i);
    }
    let out = kf.update(&[0.0, 50.0], None).unwrap();
    assert!(out.accepted && out.forced);
    assert_eq!(kf.rejections(), 0);
}

#[test]
fn subset_gate_uses_its_own_degrees_of_freedom() {
    let gates = subset_gates(16.0, 4);
    assert_eq!(gates[3], 16.0);
    // The same tail probability (about 0.3%) for 1 dof is about 9 (chi2 quantile 8.8).
    assert!(gates[0] > 8.0 && gates[0] < 10.0, "{gates:?}");
    assert!(gates.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn decay_then_lost() {
    let mut cfg = config(1);
    cfg.n_max = 2;
    let mut kf = PoseKalman::new(cfg).unwrap();
    kf.reset(Some(&[0.0])).unwrap();
    kf.predict(0.1).unwrap();
    kf.update(&[0.1], None).unwrap();
    let v = kf.x()[1];
    assert!(v > 0.0);
    kf.mark_missed();
    assert_relative_eq!(kf.x()[1], v * 0.85);
    assert!(kf.coasting() && !kf.lost());
    kf.mark_missed();
    assert_relative_eq!(kf.x()[1], v * 0.85 * 0.85);
    kf.mark_missed();
    assert!(kf.lost() && !kf.coasting());
    assert_eq!(kf.x()[1], 0.0);
}

#[test]
fn singular_innovation_covariance_is_an_error() {
    let mut cfg = config(1);
    cfg.meas_noise = vec![0.0];
    let mut kf = PoseKalman::new(cfg).unwrap();
    kf.update(&[1.0], None).unwrap(); // perfect measurement: position variance 0
    let err = kf.update(&[1.0], None).unwrap_err();
    assert!(err.to_string().contains("innovation covariance"), "{err}");
}

#[test]
fn bad_config_names_the_field() {
    let mut cfg = config(2);
    cfg.meas_noise = vec![0.1];
    let err = PoseKalman::new(cfg).unwrap_err();
    assert!(err.to_string().starts_with("meas_noise"), "{err}");
    let mut cfg = config(2);
    cfg.decay_alpha = 1.5;
    assert!(PoseKalman::new(cfg)
        .unwrap_err()
        .to_string()
        .starts_with("decay_alpha"));
    let mut kf = PoseKalman::new(config(2)).unwrap();
    assert!(kf.predict(0.0).unwrap_err().to_string().starts_with("dt_s"));
    let err = kf.update(&[0.0, 0.0], Some(&[false, false])).unwrap_err();
    assert!(err.to_string().starts_with("mask"));
}

#[test]
fn predicted_state_leaves_the_filter_alone() {
    let mut kf = PoseKalman::new(config(1)).unwrap();
    kf.reset(Some(&[PI - 0.1])).unwrap();
    kf.predict(0.1).unwrap();
    kf.update(&[PI - 0.05], None).unwrap();
    let before = kf.x().clone();
    let ahead = kf.predicted_state(1.0).unwrap();
    assert_eq!(kf.x(), &before);
    assert_relative_eq!(ahead[0], wrap_pi(before[0] + before[1]), epsilon = 1e-15);
}
