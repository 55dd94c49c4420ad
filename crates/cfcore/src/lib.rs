//! cfcore: the per-frame hot path of cfvision.
//!
//! Plain Rust modules hold the math; the pyo3 layer in `py/` (feature `python`) only checks
//! arguments, converts arrays and maps errors, so `cargo test` needs no Python.

pub mod error;
pub mod frame;
pub mod geometry;
pub mod homography;
pub mod kalman;
pub mod marker_set;
pub mod pid;
pub mod pose;
pub mod refine;
pub mod render;
mod simd;
pub mod vehicle;

#[cfg(feature = "python")]
mod py;

pub use error::{CoreError, CoreResult};
