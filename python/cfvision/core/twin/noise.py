"""The measurement noise of one marker pose, as the filter's covariance (the twin of the Rust
core's `frame/noise.rs`, where the model is explained): with the "distance" model the four
configured variances hold at REFERENCE_DISTANCE_M; the orientation error grows as the
distance, moves the lateral position by the distance times it (so yaw and lateral are
correlated), the pitch error moves the height likewise (as the distance squared), and the
distance's own error grows about linearly over the range flown."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

MODELS = ("constant", "distance")
REFERENCE_DISTANCE_M = 1.0
MIN_DISTANCE_M = 0.15


def measurement_covariance(model: str, var_ref: F64, z: F64, geometry: str = "wall") -> F64 | None:
    """The covariance of measurement `z` (yaw, lateral, forward, up); None for "constant"."""
    if model == "constant":
        return None
    if geometry == "floor":
        return _floor_covariance(var_ref, z)
    forward = float(z[2])
    d = max(abs(forward), MIN_DISTANCE_M) if math.isfinite(forward) else MIN_DISTANCE_M
    s = d / REFERENCE_DISTANCE_M
    yaw = var_ref[0] * s * s
    r = np.zeros((4, 4))
    r[0, 0] = yaw
    r[1, 1] = yaw * d * d + var_ref[1] * s * s
    r[0, 1] = r[1, 0] = yaw * d
    r[2, 2] = var_ref[2] * s * s
    r[3, 3] = var_ref[3] * s**4
    return r


def _floor_covariance(var_ref: F64, z: F64) -> F64:
    """Over a floor marker the distance is the height; the marker's tilt error (not its yaw)
    moves the horizontal position by the height times it, in both axes and uncorrelated with
    the yaw; the height carries the distance's error (the forward axis's on the wall)."""
    up = float(z[3])
    d = max(abs(up), MIN_DISTANCE_M) if math.isfinite(up) else MIN_DISTANCE_M
    s = d / REFERENCE_DISTANCE_M
    yaw = var_ref[0] * s * s
    r = np.zeros((4, 4))
    r[0, 0] = yaw
    r[1, 1] = yaw * d * d + var_ref[1] * s * s
    r[2, 2] = yaw * d * d + var_ref[1] * s * s
    r[3, 3] = var_ref[2] * s * s
    return r
