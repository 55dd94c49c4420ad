//! Constant-velocity Kalman filter for the relative pose.
