//! The measurement noise of one marker pose, as the filter's covariance.
//!
//! A pose solved from a marker's four corners (IPPE) has its orientation much less certain
//! than its bearing, and the errors grow with distance: the marker's yaw and pitch errors grow
//! about linearly with distance, and the vehicle's position in the marker frame inherits them
//! through the lever arm (the distance): a yaw error of d_yaw moves the computed position
//! sideways by about distance * d_yaw, so the lateral and yaw errors are almost perfectly
//! correlated (measured in lockstep flights: correlation 0.99, slope the distance); the pitch
//! error moves the height the same way, so its error grows as the distance squared. The
//! distance's own error grows about linearly over the range flown (its d^2 growth from the
//! apparent size sits under the corners' noise floor near the marker). With the `Distance`
//! model the four configured standard deviations are their values at `REFERENCE_DISTANCE_M`
//! (the lateral one is what remains besides the yaw's lever).

use nalgebra::DMatrix;

use crate::error::{CoreError, CoreResult};
use crate::frame::MarkerGeometry;

/// Where the configured standard deviations hold.
pub const REFERENCE_DISTANCE_M: f64 = 1.0;
/// Nearer than this (or a nonsensical distance) counts as this: the corners' own noise
/// floor, so that the covariance never collapses.
pub const MIN_DISTANCE_M: f64 = 0.15;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasNoiseModel {
    /// The configured per-axis variances, whatever the distance (the thesis's filter).
    Constant,
    /// Scaled with the distance, with the yaw-lateral correlation (module docs).
    Distance,
}

impl MeasNoiseModel {
    pub fn parse(name: &str) -> CoreResult<Self> {
        match name {
            "constant" => Ok(Self::Constant),
            "distance" => Ok(Self::Distance),
            other => Err(CoreError::invalid(
                "meas_noise_model",
                format!("expected 'constant' or 'distance', got '{other}'"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Constant => "constant",
            Self::Distance => "distance",
        }
    }
}

/// The covariance of measurement `z` (yaw, lateral, forward, up), from the per-axis variances
/// `var_ref` (at the reference distance for `Distance`); None for `Constant` (the filter's
/// configured diagonal).
pub fn measurement_covariance(
    model: MeasNoiseModel,
    var_ref: &[f64; 4],
    z: &[f64],
    geometry: MarkerGeometry,
) -> Option<DMatrix<f64>> {
    if model == MeasNoiseModel::Constant {
        return None;
    }
    if geometry == MarkerGeometry::Floor {
        return Some(floor_covariance(var_ref, z));
    }
    let forward = z.get(2).copied().unwrap_or(f64::NAN);
    // NaN-safe: a non-finite distance takes the floor (the filter refuses the z anyway).
    let d = if forward.is_finite() {
        forward.abs().max(MIN_DISTANCE_M)
    } else {
        MIN_DISTANCE_M
    };
    let s = d / REFERENCE_DISTANCE_M;
    let yaw = var_ref[0] * s * s; // the orientation error grows as d
    let lever = yaw * d * d; // ... and moves the position sideways by d times it
    let mut r = DMatrix::zeros(4, 4);
    r[(0, 0)] = yaw;
    r[(1, 1)] = lever + var_ref[1] * s * s;
    r[(0, 1)] = yaw * d;
    r[(1, 0)] = yaw * d;
    r[(2, 2)] = var_ref[2] * s * s; // as d over the range flown
    r[(3, 3)] = var_ref[3] * s.powi(4); // the pitch error's lever: as d^2
    Some(r)
}

/// Over a floor marker the distance is the height; the marker's tilt error (not its yaw) moves
/// the horizontal position by the height times it, in both axes and uncorrelated with the yaw;
/// the height carries the distance's error (the forward axis's on the wall).
fn floor_covariance(var_ref: &[f64; 4], z: &[f64]) -> DMatrix<f64> {
    let up = z.get(3).copied().unwrap_or(f64::NAN);
    let d = if up.is_finite() {
        up.abs().max(MIN_DISTANCE_M)
    } else {
        MIN_DISTANCE_M
    };
    let s = d / REFERENCE_DISTANCE_M;
    let yaw = var_ref[0] * s * s;
    let mut r = DMatrix::zeros(4, 4);
    r[(0, 0)] = yaw;
    r[(1, 1)] = yaw * d * d + var_ref[1] * s * s;
    r[(2, 2)] = yaw * d * d + var_ref[1] * s * s;
    r[(3, 3)] = var_ref[2] * s * s;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_is_the_configured_diagonal() {
        assert!(measurement_covariance(
            MeasNoiseModel::Constant,
            &[1.0; 4],
            &[0.0; 4],
            MarkerGeometry::Wall
        )
        .is_none());
    }

    #[test]
    fn distance_scales_and_correlates_yaw_with_lateral() {
        let var = [
            0.05_f64.powi(2),
            0.005_f64.powi(2),
            0.004_f64.powi(2),
            0.04_f64.powi(2),
        ];
        let at = |d: f64| {
            measurement_covariance(
                MeasNoiseModel::Distance,
                &var,
                &[0.0, 0.0, d, 0.0],
                MarkerGeometry::Wall,
            )
            .unwrap()
        };
        let one = at(1.0);
        assert!((one[(0, 0)] - var[0]).abs() < 1e-15);
        assert!((one[(2, 2)] - var[2]).abs() < 1e-15);
        let two = at(2.0);
        assert!((two[(0, 0)] / one[(0, 0)] - 4.0).abs() < 1e-12);
        assert!((two[(2, 2)] / one[(2, 2)] - 4.0).abs() < 1e-12);
        assert!((two[(3, 3)] / one[(3, 3)] - 16.0).abs() < 1e-12);
        // yaw-lateral correlation near 1 where the lever dominates the lateral residual
        let rho = two[(0, 1)] / (two[(0, 0)] * two[(1, 1)]).sqrt();
        assert!(rho > 0.99 && rho < 1.0, "{rho}");
        // positive definite at every distance, the floor included
        for d in [0.0, 0.1, 0.5, 1.0, 3.0, f64::NAN, -1.0] {
            let r = at(d);
            assert!(r.clone().cholesky().is_some(), "{d}");
        }
        assert_eq!(at(0.0), at(MIN_DISTANCE_M));
    }

    #[test]
    fn unknown_model_is_refused() {
        assert!(MeasNoiseModel::parse("linear").is_err());
        assert_eq!(
            MeasNoiseModel::parse("distance").unwrap().name(),
            "distance"
        );
    }
}
