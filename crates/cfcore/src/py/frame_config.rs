//! The per-frame core's configuration, read from the Python dataclass
//! `cfvision.core.frame.FrameCoreConfig` by attribute name: that class is the one place a
//! setting is declared (with its default, range and meaning); this module lists the
//! attributes it reads and checks each under its own name, as the dataclass may have been
//! bypassed (any object with these attributes is accepted). The pure-Python twin reads the
//! same attributes with the same checks (`cfvision/core/twin/frame.py`).

use nalgebra::{Matrix3, Vector3};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::checks::{count, f64_array, finite, real, string};
use crate::frame::noise::MeasNoiseModel;
use crate::frame::{FrameCoreConfig, LoopGains, MarkerGeometry};
use crate::pid::AntiWindup;

/// The attributes of `FrameCoreConfig`, unconverted: each is checked below under its name.
#[derive(FromPyObject)]
struct Attributes<'py> {
    standoff_m: Bound<'py, PyAny>,
    mount_pitch_up_rad: Bound<'py, PyAny>,
    marker_geometry: Bound<'py, PyAny>,
    #[pyo3(attribute("t_B_C_x_m"))]
    t_b_c_x_m: Bound<'py, PyAny>,
    #[pyo3(attribute("t_B_C_y_m"))]
    t_b_c_y_m: Bound<'py, PyAny>,
    #[pyo3(attribute("t_B_C_z_m"))]
    t_b_c_z_m: Bound<'py, PyAny>,
    ambiguity_ratio: Bound<'py, PyAny>,
    yaw_accel_std_rad_s2: Bound<'py, PyAny>,
    lateral_accel_std_mps2: Bound<'py, PyAny>,
    forward_accel_std_mps2: Bound<'py, PyAny>,
    up_accel_std_mps2: Bound<'py, PyAny>,
    yaw_meas_std_rad: Bound<'py, PyAny>,
    lateral_meas_std_m: Bound<'py, PyAny>,
    forward_meas_std_m: Bound<'py, PyAny>,
    up_meas_std_m: Bound<'py, PyAny>,
    meas_noise_model: Bound<'py, PyAny>,
    gate_nis: Bound<'py, PyAny>,
    max_rejections: Bound<'py, PyAny>,
    decay_alpha: Bound<'py, PyAny>,
    n_max: Bound<'py, PyAny>,
    initial_var: Bound<'py, PyAny>,
    yaw_kp: Bound<'py, PyAny>,
    yaw_ki: Bound<'py, PyAny>,
    yaw_kd: Bound<'py, PyAny>,
    yaw_beta: Bound<'py, PyAny>,
    yaw_tau_s: Bound<'py, PyAny>,
    lateral_kp: Bound<'py, PyAny>,
    lateral_ki: Bound<'py, PyAny>,
    lateral_kd: Bound<'py, PyAny>,
    lateral_beta: Bound<'py, PyAny>,
    lateral_tau_s: Bound<'py, PyAny>,
    forward_kp: Bound<'py, PyAny>,
    forward_ki: Bound<'py, PyAny>,
    forward_kd: Bound<'py, PyAny>,
    forward_beta: Bound<'py, PyAny>,
    forward_tau_s: Bound<'py, PyAny>,
    anti_windup: Bound<'py, PyAny>,
    integrate_max_speed_mps: Bound<'py, PyAny>,
    max_speed_mps: Bound<'py, PyAny>,
    max_yaw_rate_rad_s: Bound<'py, PyAny>,
    max_accel_mps2: Bound<'py, PyAny>,
    max_yaw_accel_rad_s2: Bound<'py, PyAny>,
}

/// A standard deviation whose square (the variance the filter takes) is finite and, with
/// `positive`, above zero: otherwise the filter would refuse it under its array's name.
fn std_dev(name: &str, obj: &Bound<'_, PyAny>, positive: bool) -> PyResult<f64> {
    let v = real(name, obj)?;
    let var = v * v;
    let ok = v.is_finite() && v >= 0.0 && var.is_finite() && (!positive || var > 0.0);
    if !ok {
        let what = if positive { "> 0" } else { ">= 0" };
        return Err(PyValueError::new_err(format!(
            "{name}: must be finite and {what}, its square too, got {v}"
        )));
    }
    Ok(v)
}

fn gains(names: [&str; 5], values: [&Bound<'_, PyAny>; 5]) -> PyResult<LoopGains> {
    Ok(LoopGains {
        kp: real(names[0], values[0])?,
        ki: real(names[1], values[1])?,
        kd: real(names[2], values[2])?,
        beta: real(names[3], values[3])?,
        derivative_tau_s: real(names[4], values[4])?,
    })
}

/// The core's configuration from `config` (a `FrameCoreConfig`) and the camera and marker.
pub(super) fn frame_core_config(
    config: &Bound<'_, PyAny>,
    camera_matrix: &Bound<'_, PyAny>,
    dist_coeffs: &Bound<'_, PyAny>,
    lens_model: Option<&Bound<'_, PyAny>>,
    marker_length_m: &Bound<'_, PyAny>,
) -> PyResult<FrameCoreConfig> {
    let (k, _) = f64_array("camera_matrix", camera_matrix, &[Some(3), Some(3)])?;
    let lens = super::pose::lens(dist_coeffs, lens_model)?;
    let marker_length_m = real("marker_length_m", marker_length_m)?;
    let a: Attributes<'_> = config.extract().map_err(|err| {
        PyTypeError::new_err(format!(
            "config: expected a cfvision.core.frame.FrameCoreConfig, got {} ({err})",
            config
                .get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })?;
    let t = Vector3::new(
        finite("t_B_C_x_m", &a.t_b_c_x_m)?,
        finite("t_B_C_y_m", &a.t_b_c_y_m)?,
        finite("t_B_C_z_m", &a.t_b_c_z_m)?,
    );
    let accel = [
        std_dev("yaw_accel_std_rad_s2", &a.yaw_accel_std_rad_s2, false)?,
        std_dev("lateral_accel_std_mps2", &a.lateral_accel_std_mps2, false)?,
        std_dev("forward_accel_std_mps2", &a.forward_accel_std_mps2, false)?,
        std_dev("up_accel_std_mps2", &a.up_accel_std_mps2, false)?,
    ];
    let meas = [
        std_dev("yaw_meas_std_rad", &a.yaw_meas_std_rad, true)?,
        std_dev("lateral_meas_std_m", &a.lateral_meas_std_m, true)?,
        std_dev("forward_meas_std_m", &a.forward_meas_std_m, true)?,
        std_dev("up_meas_std_m", &a.up_meas_std_m, true)?,
    ];
    let yaw = gains(
        ["yaw_kp", "yaw_ki", "yaw_kd", "yaw_beta", "yaw_tau_s"],
        [&a.yaw_kp, &a.yaw_ki, &a.yaw_kd, &a.yaw_beta, &a.yaw_tau_s],
    )?;
    let lateral = gains(
        [
            "lateral_kp",
            "lateral_ki",
            "lateral_kd",
            "lateral_beta",
            "lateral_tau_s",
        ],
        [
            &a.lateral_kp,
            &a.lateral_ki,
            &a.lateral_kd,
            &a.lateral_beta,
            &a.lateral_tau_s,
        ],
    )?;
    let forward = gains(
        [
            "forward_kp",
            "forward_ki",
            "forward_kd",
            "forward_beta",
            "forward_tau_s",
        ],
        [
            &a.forward_kp,
            &a.forward_ki,
            &a.forward_kd,
            &a.forward_beta,
            &a.forward_tau_s,
        ],
    )?;
    Ok(FrameCoreConfig {
        camera_matrix: Matrix3::from_row_slice(&k),
        lens,
        marker_length_m,
        standoff_m: real("standoff_m", &a.standoff_m)?,
        mount_pitch_up_rad: real("mount_pitch_up_rad", &a.mount_pitch_up_rad)?,
        t_b_c_m: t,
        marker_geometry: MarkerGeometry::parse(&string("marker_geometry", &a.marker_geometry)?)?,
        ambiguity_ratio: real("ambiguity_ratio", &a.ambiguity_ratio)?,
        accel_noise: accel.map(|s| s * s),
        meas_noise: meas.map(|s| s * s),
        gate_nis: real("gate_nis", &a.gate_nis)?,
        max_rejections: count("max_rejections", &a.max_rejections)?,
        decay_alpha: real("decay_alpha", &a.decay_alpha)?,
        n_max: count("n_max", &a.n_max)?,
        initial_var: real("initial_var", &a.initial_var)?,
        gains: [yaw, lateral, forward],
        anti_windup: AntiWindup::parse(&string("anti_windup", &a.anti_windup)?)?,
        meas_noise_model: MeasNoiseModel::parse(&string("meas_noise_model", &a.meas_noise_model)?)?,
        max_speed_mps: real("max_speed_mps", &a.max_speed_mps)?,
        max_yaw_rate_rad_s: real("max_yaw_rate_rad_s", &a.max_yaw_rate_rad_s)?,
        max_accel_mps2: real("max_accel_mps2", &a.max_accel_mps2)?,
        max_yaw_accel_rad_s2: real("max_yaw_accel_rad_s2", &a.max_yaw_accel_rad_s2)?,
        integrate_max_speed_mps: real("integrate_max_speed_mps", &a.integrate_max_speed_mps)?,
    })
}
