//! Rotations (Rodrigues, ZYX Euler), angle wrapping, Brown distortion of points.
