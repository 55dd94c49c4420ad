//! Tests of `frame` (tests).

use super::*;
use approx::assert_relative_eq;

fn config() -> FrameCoreConfig {
    let gains = LoopGains {
        kp: 1.0,
        ki: 0.1,
        kd: 0.0,
        beta: 0.0,
        derivative_tau_s: 0.0,
    };
    FrameCoreConfig {
        camera_matrix: Matrix3::new(250.0, 0.0, 320.0, 0.0, 250.0, 240.0, 0.0, 0.0, 1.0),
        lens: LensDistortion::Brown5([0.0; 5]),
        marker_length_m: 0.19,
        standoff_m: 0.15,
        mount_pitch_up_rad: 0.0,
        t_b_c_m: Vector3::zeros(),
        marker_geometry: MarkerGeometry::Wall,
        ambiguity_ratio: 0.6,
        accel_noise: [1.0; 4],
        meas_noise: [1e-4; 4],
        meas_noise_model: crate::frame::noise::MeasNoiseModel::Constant,
        gate_nis: 16.0,
        max_rejections: 3,
        decay_alpha: 0.85,
        n_max: 2,
        initial_var: 1.0,
        gains: [
            gains,
            gains,
            LoopGains {
                beta: 1.0,
                ki: 0.0,
                ..gains
            },
        ],
        anti_windup: AntiWindup::Clamp,
        max_speed_mps: 0.15,
        max_yaw_rate_rad_s: PI / 2.0,
        max_accel_mps2: f64::INFINITY,
        max_yaw_accel_rad_s2: f64::INFINITY,
        integrate_max_speed_mps: f64::INFINITY,
    }
}

/// Corners of the marker seen from a level body at (forward, lateral, up) in M, yaw_rel.
fn corners_for(
    cfg: &FrameCoreConfig,
    forward: f64,
    lateral: f64,
    up: f64,
    yaw_rel: f64,
) -> [[f64; 2]; 4] {
    let mount = CameraMount::new(cfg.mount_pitch_up_rad, cfg.t_b_c_m);
    let geometry = cfg.marker_geometry;
    let r_m_b = rot_z(yaw_rel + geometry.yaw_offset_rad());
    let p_m_b = Vector3::new(forward, lateral, up);
    let r_m_c = r_m_b * mount.r_b_c;
    let p_m_c = p_m_b + r_m_b * mount.t_b_c;
    let h = 0.5 * cfg.marker_length_m;
    let model = [[-h, h], [h, h], [h, -h], [-h, -h]];
    let camera = CameraModel::with_lens(&cfg.camera_matrix, cfg.lens).unwrap();
    let mut out = [[0.0; 2]; 4];
    for (o, m) in out.iter_mut().zip(model) {
        let p_m = geometry.r_m_o() * Vector3::new(m[0], m[1], 0.0);
        let p_c = r_m_c.transpose() * (p_m - p_m_c);
        *o = camera.distort(p_c[0] / p_c[2], p_c[1] / p_c[2]);
    }
    out
}

#[test]
fn measures_the_relative_pose_and_commands_toward_the_standoff() {
    let cfg = config();
    let mut core = FrameCore::new(cfg.clone()).unwrap();
    let corners = corners_for(&cfg, 1.2, 0.1, 0.05, 0.2);
    let out = core.process(Some(&corners), 0.0, 0.05, true).unwrap();
    assert!(out.has_measurement && out.accepted && !out.lost);
    assert_relative_eq!(out.measured[0], 0.2, epsilon = 1e-9);
    assert_relative_eq!(out.measured[1], 0.1, epsilon = 1e-9);
    assert_relative_eq!(out.measured[2], 1.2, epsilon = 1e-9);
    assert_relative_eq!(out.measured[3], 0.05, epsilon = 1e-9);
    // Yaw rate negative (reduce yaw_rel), lateral velocity negative, forward negative.
    assert!(out.yaw_rate_rad_s < 0.0);
    assert!(out.vy_marker_mps < 0.0 && out.vx_marker_mps < 0.0);
    assert_relative_eq!(
        out.vx_marker_mps.hypot(out.vy_marker_mps),
        0.15,
        epsilon = 1e-12
    );
}

#[test]
fn loops_off_command_nothing_and_wind_no_integrator_up() {
    let cfg = config();
    let corners = corners_for(&cfg, 1.2, 0.1, 0.05, 0.3);
    let mut held = FrameCore::new(cfg.clone()).unwrap();
    let mut fresh = FrameCore::new(cfg.clone()).unwrap();
    for k in 0..20 {
        let t = 0.1 * k as f64;
        let out = held
            .process(Some(&corners), t, t + 0.01, Loops::Off)
            .unwrap();
        assert_eq!(
            (out.vx_body_mps, out.vy_body_mps, out.yaw_rate_rad_s),
            (0.0, 0.0, 0.0)
        );
        assert!(!out.lost);
    }
    // The held core's next servoing frame commands what a core that never held does: the
    // 2 s of yaw and lateral error were not integrated.
    fresh
        .process(Some(&corners), 1.9, 1.91, Loops::Off)
        .unwrap();
    let a = held.process(Some(&corners), 2.0, 2.01, true).unwrap();
    let b = fresh.process(Some(&corners), 2.0, 2.01, true).unwrap();
    assert_relative_eq!(a.yaw_rate_rad_s, b.yaw_rate_rad_s, epsilon = 1e-3);
    assert_relative_eq!(a.pid[YAW][1], b.pid[YAW][1], epsilon = 1e-3);
}

#[test]
fn a_new_standoff_moves_the_forward_setpoint_and_a_bad_one_is_refused() {
    let cfg = config();
    let corners = corners_for(&cfg, 0.5, 0.0, 0.0, 0.0);
    let mut core = FrameCore::new(cfg.clone()).unwrap();
    core.process(Some(&corners), 0.0, 0.01, true).unwrap();
    let toward = core.process(Some(&corners), 0.1, 0.11, true).unwrap();
    assert!(toward.vx_marker_mps < 0.0); // 0.5 m out, stand-off 0.15: closer
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(core.set_standoff(bad).is_err());
        assert_eq!(core.standoff_m(), 0.15);
    }
    core.set_standoff(0.8).unwrap();
    let away = core.process(Some(&corners), 0.2, 0.21, true).unwrap();
    assert!(away.vx_marker_mps > 0.0); // now inside the stand-off: back off
}

#[test]
fn missing_frames_coast_then_lose_the_marker() {
    let cfg = config();
    let mut core = FrameCore::new(cfg.clone()).unwrap();
    let corners = corners_for(&cfg, 1.0, 0.0, 0.0, 0.0);
    core.process(Some(&corners), 0.0, 0.01, true).unwrap();
    let out = core.process(None, 0.1, 0.11, true).unwrap();
    assert!(!out.has_measurement && !out.lost);
    core.process(None, 0.2, 0.21, true).unwrap();
    let out = core.process(None, 0.3, 0.31, true).unwrap();
    assert!(out.lost);
    assert_eq!(out.vx_body_mps, 0.0);
    assert_eq!(out.yaw_rate_rad_s, 0.0);
}

#[test]
fn times_must_increase() {
    let cfg = config();
    let mut core = FrameCore::new(cfg).unwrap();
    core.process(None, 1.0, 1.0, true).unwrap();
    let err = core.process(None, 1.0, 1.1, true).unwrap_err();
    assert!(err.to_string().starts_with("t_capture_s"), "{err}");
    let err = core.process(None, 1.1, 1.0, true).unwrap_err();
    assert!(err.to_string().starts_with("t_now_s"), "{err}");
}

#[test]
fn degenerate_corners_are_a_missing_measurement() {
    let mut core = FrameCore::new(config()).unwrap();
    let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
    let out = core.process(Some(&line), 0.0, 0.0, true).unwrap();
    assert!(!out.has_measurement);
    assert!(out.pose_error.contains("corners_px"), "{}", out.pose_error);
}

#[test]
fn a_loops_bad_gain_is_named_as_the_configuration_names_it() {
    let mut cfg = config();
    cfg.gains[LATERAL].kd = -1.0;
    let err = FrameCore::new(cfg).err().map(|e| e.to_string());
    assert!(
        err.as_deref()
            .is_some_and(|e| e.starts_with("lateral_kd: ")),
        "{err:?}"
    );
    let mut cfg = config();
    cfg.gains[FORWARD].derivative_tau_s = f64::NAN;
    let err = FrameCore::new(cfg).err().map(|e| e.to_string());
    assert!(
        err.as_deref()
            .is_some_and(|e| e.starts_with("forward_tau_s: ")),
        "{err:?}"
    );
}

#[test]
fn floor_marker_seen_from_above_gives_offset_height_and_yaw() {
    let cfg = FrameCoreConfig {
        mount_pitch_up_rad: -PI / 2.0,
        marker_geometry: MarkerGeometry::Floor,
        ..config()
    };
    let mut core = FrameCore::new(cfg.clone()).unwrap();
    let corners = corners_for(&cfg, 0.3, -0.1, 0.9, 0.25);
    let out = core.process(Some(&corners), 0.0, 0.05, true).unwrap();
    assert!(out.has_measurement && out.accepted && !out.lost);
    assert_relative_eq!(out.measured[0], 0.25, epsilon = 1e-6);
    assert_relative_eq!(out.measured[1], -0.1, epsilon = 1e-6);
    assert_relative_eq!(out.measured[2], 0.3, epsilon = 1e-6);
    assert_relative_eq!(out.measured[3], 0.9, epsilon = 1e-6);
    // Toward the centre (setpoint 0, not the stand-off): back along x_M, left along y_M.
    assert!(out.vx_marker_mps < 0.0 && out.vy_marker_mps > 0.0);
    let (bx, by) = body_velocity_from_marker_velocity(
        out.vx_marker_mps,
        out.vy_marker_mps,
        out.state[0],
        MarkerGeometry::Floor,
    );
    assert_relative_eq!(out.vx_body_mps, bx, epsilon = 1e-12);
    assert_relative_eq!(out.vy_body_mps, by, epsilon = 1e-12);
}

#[test]
fn marker_geometry_names_round_trip_and_bad_names_are_refused() {
    for g in [MarkerGeometry::Wall, MarkerGeometry::Floor] {
        assert_eq!(MarkerGeometry::parse(g.name()).unwrap(), g);
    }
    let err = MarkerGeometry::parse("ceiling").unwrap_err();
    assert!(err.to_string().contains("marker_geometry"));
}

#[test]
fn the_target_as_a_one_marker_map_is_process_exactly() {
    let cfg = config();
    let mut single = FrameCore::new(cfg.clone()).unwrap();
    let mut multi = FrameCore::new(cfg.clone()).unwrap();
    multi
        .set_marker_map(vec![MarkerPlacement::target(3, cfg.marker_length_m)])
        .unwrap();
    for (k, yaw) in [0.2, 0.1, -0.05, 0.0].into_iter().enumerate() {
        let c = corners_for(&cfg, 1.2 - 0.1 * k as f64, 0.1, 0.05, yaw);
        let t = 0.1 * k as f64;
        let a = single.process(Some(&c), t, t + 0.05, true).unwrap();
        // An id not in the map is ignored.
        let b = multi
            .process_markers(&[5, 3], &[c, c], t, t + 0.05, true)
            .unwrap();
        // Debug output compares NaN (nis) as equal and every float to its last bit.
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(a.markers_used, 1);
    }
}

#[test]
fn process_markers_refuses_twice_seen_ids_and_mismatched_lengths() {
    let cfg = config();
    let mut core = FrameCore::new(cfg.clone()).unwrap();
    core.set_marker_map(vec![MarkerPlacement::target(3, cfg.marker_length_m)])
        .unwrap();
    let c = corners_for(&cfg, 1.2, 0.1, 0.05, 0.0);
    assert_eq!(
        core.process_markers(&[3, 3], &[c, c], 0.0, 0.1, true)
            .unwrap_err()
            .name(),
        "ids"
    );
    assert_eq!(
        core.process_markers(&[3], &[c, c], 0.0, 0.1, true)
            .unwrap_err()
            .name(),
        "corners_px"
    );
    let out = core.process_markers(&[4], &[c], 0.0, 0.1, true).unwrap();
    assert!(!out.has_measurement && out.pose_error.is_empty() && out.markers_used == 0);
    let dup = vec![
        MarkerPlacement::target(3, 0.2),
        MarkerPlacement::target(3, 0.2),
    ];
    assert_eq!(core.set_marker_map(dup).unwrap_err().name(), "ids");
    assert_eq!(core.marker_map().len(), 1);
}
