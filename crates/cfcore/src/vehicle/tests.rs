use super::*;

fn hover_params() -> Params {
    Params {
        mass_kg: 0.0326,
        base_mass_kg: 0.0286,
        camera: true,
        camera_power_w: 0.3,
        electronics_power_w: 0.3,
        hover_power_w: 6.5,
        max_thrust_n: 0.6,
        max_tilt_deg: 20.0,
        motor_tau_s: 0.05,
        velocity_wn_rad_s: 6.0,
        velocity_zeta: 0.8,
        velocity_integral_time_s: 0.0,
        yaw_rate_wn_rad_s: 20.0,
        yaw_rate_zeta: 0.8,
        height_gain_per_s: 2.0,
        height_integral_per_s2: 0.5,
        vertical_wn_rad_s: 10.0,
        vertical_zeta: 0.9,
        position_gain_per_s: 2.0,
        max_speed_xy_mps: 1.0,
        max_speed_z_mps: 1.0,
        yaw_gain_per_s: 3.0,
        max_yaw_rate_deg_s: 200.0,
        attitude_tau_s: 0.05,
        drag_per_s: 0.3,
        flow_bias_tau_s: 5.0,
        flow_min_height_m: 0.08,
        ground_effect_max_gain: 1.5,
        rotor_radius_m: 0.023,
        ground_friction: 0.6,
        body_radius_m: 0.05,
        crash_speed_mps: 1.5,
        ..Default::default()
    }
}

fn vehicle() -> VehicleCore {
    VehicleCore {
        params: hover_params(),
        dt_s: 0.002,
        on_ground: true,
        geometry: Geometry {
            back_x_m: -1.5,
            front_x_m: 4.0,
            half_width_m: 3.0,
            height_m: 2.5,
            ..Default::default()
        },
        ..Default::default()
    }
}

#[test]
fn hypot_is_cpythons() {
    // Values math.hypot gives on CPython 3.11 (where libm's hypot differs in the last bit).
    assert_eq!(py_hypot(3.0, 4.0), 5.0);
    assert_eq!(py_hypot(-0.0, 0.0), 0.0);
    assert_eq!(py_hypot(f64::NAN, f64::INFINITY), f64::INFINITY);
    assert!(py_hypot(f64::NAN, 1.0).is_nan());
    assert_eq!(py_hypot(1e-310, 0.0), 1e-310);
    assert_eq!(py_hypot(1e308, 1e308), 1.4142135623730951e308);
    let (x, y) = (0.1_f64, 0.7_f64);
    let exact = (x * x + y * y).sqrt();
    assert!((py_hypot(x, y) - exact).abs() <= f64::EPSILON);
}

#[test]
fn modulo_and_wrap_are_pythons() {
    assert_eq!(py_mod(-1.0, 3.0), 2.0);
    assert_eq!(py_mod(1.0, -3.0), -2.0);
    assert!(py_mod(-3.0, 3.0).is_sign_positive());
    let pi = std::f64::consts::PI;
    assert_eq!(py_wrap_angle(pi), -pi);
    assert!((py_wrap_angle(3.0 * pi / 2.0) + pi / 2.0).abs() < 1e-15);
}

#[test]
fn delay_holds_values_for_its_steps() {
    let mut d = Delay::new(2, 0.0);
    assert_eq!([d.push(1.0), d.push(2.0), d.push(3.0)], [0.0, 0.0, 1.0]);
    let mut none = Delay::new(0, 0.0);
    assert_eq!(none.push(5.0), 5.0);
}

#[test]
fn takes_off_and_holds_a_height() {
    let mut v = vehicle();
    let mut est = Estimate::default();
    let sp = Setpoint {
        mode_xy: MODE_VELOCITY,
        mode_z: MODE_ABS,
        mode_yaw: MODE_VELOCITY,
        z_m: 0.5,
        ..Default::default()
    };
    let mut touchdowns = 0;
    for k in 1..=3000 {
        v.noise.extend([0.0; MAX_DRAWS_PER_STEP]);
        let out = v.step(&mut est, &sp, true, k as f64 * 0.002, [0.0; 3], 4.0);
        assert!(out.power_w > 0.0);
        touchdowns += usize::from(out.touchdown.is_some());
        assert!(out.crash.is_none());
    }
    assert!(!v.on_ground);
    assert!((v.z - 0.5).abs() < 0.02, "z {}", v.z);
    assert!((est.z_m - v.z).abs() < 0.02);
    assert_eq!(touchdowns, 0);
}

#[test]
fn a_wall_crashes_it() {
    let mut v = vehicle();
    v.on_ground = false;
    (v.x, v.z, v.vx) = (3.949, 1.0, 2.0);
    let mut est = Estimate::default();
    v.noise.extend([0.0; MAX_DRAWS_PER_STEP]);
    let out = v.step(&mut est, &Setpoint::default(), false, 0.002, [0.0; 3], 4.0);
    assert_eq!(out.crash, Some(Crash::Hit(Hit::Wall)));
    assert!(v.crashed && v.vx == 0.0);
}

#[test]
fn a_moved_box_is_hit_where_it_stands() {
    let stand = SimBox {
        x_min_m: -0.01,
        x_max_m: 0.0,
        y_min_m: -0.2,
        y_max_m: 0.2,
        z_min_m: 0.0,
        z_max_m: 1.0,
        placement: Some(Placement {
            dx_m: 1.0,
            dy_m: 0.0,
            dz_m: 0.0,
            dyaw_deg: 90.0,
        }),
    };
    let g = Geometry {
        back_x_m: -1.5,
        front_x_m: 4.0,
        half_width_m: 3.0,
        height_m: 2.5,
        obstacles: vec![stand],
        surfaces: vec![],
    };
    // Turned by 90 deg about home and moved 1 m along x: the slab now runs along x at y ~ 0.
    assert_eq!(g.collision(1.1, 0.0, 0.5, 0.05), Some(Hit::Obstacle(0)));
    assert_eq!(g.collision(0.0, 0.0, 0.5, 0.05), None);
}
