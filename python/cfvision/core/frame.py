"""Configuration of the per-frame core (pose -> Kalman -> PID) and a builder for either backend.

`FrameCoreConfig` holds every number of the control path with a documented default; the
mission passes its `[control]` table through unchanged, so the field names are the TOML keys.
The camera intrinsics and the marker size come from the calibration file and the marker
settings and are given to `make_frame_core` separately.

This class is the one declaration of these settings: both backends' `FrameCore` take an
instance and read its attributes by name (the Rust binding in crates/cfcore/src/py/
frame_config.rs, the twin in core/twin/frame.py), checking each again under its own name.

Defaults start from the thesis (PID gains of 5.3, velocity limits of 4.8.1, alpha and n_max of
4.7.2/5.2) and are adapted where our loop differs: it runs at the camera's frame rate instead
of ~10 Hz and its outputs are velocities (m/s, rad/s) computed from errors in metres and
radians, streamed to the Crazyflie's on-board velocity controller (flow deck). The mission
helper tunes them in simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.config_fields import check_fields, documented, ranged
from cfvision.core import load_backend

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FrameCoreConfig:
    """The per-frame core's settings. Angles in radians, distances in metres."""

    # --- geometry ---------------------------------------------------------------------------
    standoff_m: float = ranged(
        0.15,
        0.0,
        5.0,
        "forward-loop setpoint: distance in front of the marker plane (thesis 5.6: 15 cm)",
        lo_open=True,
    )
    mount_pitch_up_rad: float = ranged(
        0.0, -math.pi / 2, math.pi / 2, "camera pitch on the body, positive = optical axis up"
    )
    t_B_C_x_m: float = ranged(0.0, -0.5, 0.5, "camera centre in the body frame, x (forward)")
    t_B_C_y_m: float = ranged(0.0, -0.5, 0.5, "camera centre in the body frame, y (left)")
    t_B_C_z_m: float = ranged(0.0, -0.5, 0.5, "camera centre in the body frame, z (up)")
    marker_geometry: str = documented(
        "wall",
        "'wall': a marker on a stand, approached face on to the stand-off; 'floor': a marker "
        "lying face up, the forward setpoint over its centre (docs/frames.md)",
    )
    ambiguity_ratio: float = ranged(
        0.6,
        0.0,
        1.0,
        "IPPE solutions with error ratio best/second above this are ambiguous; the one "
        "nearest the filter's predicted pose is then used",
    )
    # --- Kalman filter (thesis 4.7.2, per axis yaw, lateral, forward, up) -------------------
    # White-noise acceleration: how fast the relative pose may change between frames. A
    # Crazyflie under these velocity limits accelerates well below 1 m/s^2; yaw reaches the
    # 90 deg/s limit within about half a second.
    yaw_accel_std_rad_s2: float = ranged(2.0, 0.0, 100.0, "process noise, yaw axis")
    lateral_accel_std_mps2: float = ranged(1.0, 0.0, 100.0, "process noise, lateral axis")
    forward_accel_std_mps2: float = ranged(1.0, 0.0, 100.0, "process noise, forward axis")
    up_accel_std_mps2: float = ranged(1.0, 0.0, 100.0, "process noise, up axis")
    # Measurement noise of a pose from the marker's corners. With the "distance" model (the
    # default) these are the standard deviations at 1 m, and each grows with the distance as
    # measured in lockstep flights of the thesis scenario (yaw about 2.5 deg at 1 m; lateral
    # and up mostly the orientation error times the distance): `frame/noise.rs`.
    yaw_meas_std_rad: float = ranged(
        0.04, 0.0, 10.0, "measurement noise, yaw (at 1 m with the distance model)", lo_open=True
    )
    lateral_meas_std_m: float = ranged(
        0.0045,
        0.0,
        10.0,
        "measurement noise, lateral, besides the yaw error's lever (at 1 m: distance model)",
        lo_open=True,
    )
    forward_meas_std_m: float = ranged(
        0.004, 0.0, 10.0, "measurement noise, forward (at 1 m: distance model)", lo_open=True
    )
    up_meas_std_m: float = ranged(
        0.035, 0.0, 10.0, "measurement noise, up (at 1 m: distance model)", lo_open=True
    )
    meas_noise_model: str = documented(
        "distance",
        "'distance': the noise above scaled with the distance to the marker, yaw and lateral"
        " correlated; 'constant': the values above whatever the distance",
    )
    gate_nis: float = ranged(
        16.0,
        0.0,
        math.inf,
        "NIS gate for a full update (4 dof: about 0.3% false rejections); inf = no gating",
        lo_open=True,
    )
    max_rejections: int = ranged(3, 0, 1000, "consecutive gated-out updates, then one is forced")
    decay_alpha: float = ranged(
        0.85, 0.0, 1.0, "velocity factor per frame without the marker (thesis 5.2: 0.85)"
    )
    n_max: int = ranged(
        25,
        0,
        100000,
        "frames without the marker before the estimate counts as lost (thesis 5.2: 25; "
        "about 0.8 s at 30 fps)",
    )
    initial_var: float = ranged(
        1.0, 0.0, 1e6, "covariance diagonal when the filter (re)starts", lo_open=True
    )
    # --- PID loops: outputs are velocity commands ---------------------------------------------
    # Yaw: the thesis's manual tuning (Kp 1.0, Ki 0.10, Kd 0.045; unitless between deg and
    # deg/s, so the same in rad -> rad/s).
    yaw_kp: float = ranged(1.0, 0.0, 100.0, "yaw loop P gain, (rad/s)/rad")
    yaw_ki: float = ranged(0.1, 0.0, 100.0, "yaw loop I gain, (rad/s)/(rad s)")
    yaw_kd: float = ranged(0.045, 0.0, 100.0, "yaw loop D gain (on measurement), (rad/s)/(rad/s)")
    yaw_beta: float = ranged(0.0, 0.0, 1.0, "yaw setpoint weight (0 = P on measurement)")
    yaw_tau_s: float = ranged(0.05, 0.0, 10.0, "yaw derivative low-pass time constant")
    # Lateral: the thesis's x gains (5.1, 5.4, 0.62) drove an attitude-like command at 10 Hz;
    # as a velocity loop on the flow deck, 1 (m/s)/m is a ~1 s closed-loop time constant that
    # saturates at the speed limit beyond 15 cm. The thesis's proportional-on-measurement
    # (beta = 0) is kept; with setpoint 0 it equals P on error.
    lateral_kp: float = ranged(1.0, 0.0, 100.0, "lateral loop P gain, (m/s)/m")
    lateral_ki: float = ranged(0.1, 0.0, 100.0, "lateral loop I gain, (m/s)/(m s)")
    lateral_kd: float = ranged(0.05, 0.0, 100.0, "lateral loop D gain (on measurement), s")
    lateral_beta: float = ranged(0.0, 0.0, 1.0, "lateral setpoint weight (0 = P on measurement)")
    lateral_tau_s: float = ranged(0.05, 0.0, 10.0, "lateral derivative low-pass time constant")
    # Forward: a plain P loop as in the thesis (5.3); beta must be 1 with ki = 0, or the loop
    # could not hold the non-zero stand-off setpoint.
    forward_kp: float = ranged(0.8, 0.0, 100.0, "forward loop P gain, (m/s)/m")
    forward_ki: float = ranged(0.0, 0.0, 100.0, "forward loop I gain, (m/s)/(m s)")
    forward_kd: float = ranged(0.0, 0.0, 100.0, "forward loop D gain (on measurement), s")
    forward_beta: float = ranged(1.0, 0.0, 1.0, "forward setpoint weight")
    forward_tau_s: float = ranged(0.0, 0.0, 10.0, "forward derivative low-pass time constant")
    anti_windup: str = documented(
        "clamp", "'clamp' (conditional integration) or 'back_calculation'"
    )
    integrate_max_speed_mps: float = ranged(
        math.inf,
        0.0,
        math.inf,
        "the lateral and forward loops integrate only while the estimated horizontal speed"
        " relative to the marker is at most this (inf: always): a transient (a decelerating"
        " approach, a far estimate's noise) otherwise winds the integrals up, and they"
        " overshoot or hold an offset for seconds",
        lo_open=True,
    )
    # --- limits -------------------------------------------------------------------------------
    # The thesis flew at 0.08 m/s in a small room; 0.15 m/s halves the approach time (1.35 m
    # in about 9 s) and stays below cflib MotionCommander's 0.2 m/s default, at which the flow
    # deck holds position well.
    max_speed_mps: float = ranged(
        0.15, 0.0, 1.0, "horizontal speed command limit (norm)", lo_open=True
    )
    max_yaw_rate_rad_s: float = ranged(
        math.radians(90.0),
        0.0,
        math.radians(360.0),
        "yaw rate limit (thesis 4.8.1)",
        lo_open=True,
    )
    max_accel_mps2: float = ranged(
        0.5,
        0.0,
        math.inf,
        "rate limit of the lateral and forward commands (0 to full speed in 0.3 s)",
        lo_open=True,
    )
    max_yaw_accel_rad_s2: float = ranged(
        3.0, 0.0, math.inf, "rate limit of the yaw-rate command", lo_open=True
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if self.meas_noise_model not in ("constant", "distance"):
            raise ValueError(
                "meas_noise_model: expected 'constant' or 'distance', got "
                f"{self.meas_noise_model!r}"
            )
        if self.marker_geometry not in ("wall", "floor"):
            raise ValueError(
                f"marker_geometry: expected 'wall' or 'floor', got {self.marker_geometry!r}"
            )
        if self.anti_windup not in ("clamp", "back_calculation"):
            raise ValueError(
                f"anti_windup: expected 'clamp' or 'back_calculation', got {self.anti_windup!r}"
            )
        for loop in ("yaw", "lateral", "forward"):
            kp, ki, kd = (getattr(self, f"{loop}_{g}") for g in ("kp", "ki", "kd"))
            if self.anti_windup == "back_calculation" and ki > 0.0 and kp == 0.0 and kd == 0.0:
                raise ValueError(
                    f"{loop}_kp: must be > 0 (or {loop}_kd > 0) with {loop}_ki > 0 and "
                    "back_calculation: the tracking time comes from Ti = kp / ki"
                )
        if self.forward_beta < 1.0 and self.forward_ki == 0.0:
            raise ValueError(
                "forward_beta: must be 1 when forward_ki is 0 (proportional on measurement "
                "without an integrator cannot hold the stand-off setpoint)"
            )


def make_frame_core(
    config: FrameCoreConfig,
    backend: str | ModuleType = "rust",
    *,
    camera_matrix: F64,
    dist_coeffs: F64,
    marker_length_m: float,
    lens_model: str | None = None,
) -> Any:
    """A `FrameCore` of `backend` ("rust", "python" or a loaded backend module) built from
    `config` and the camera (lens_model: "brown5", "rational", "fisheye" or None, the count of
    dist_coeffs deciding) and marker: one `process(corners_px, t_capture_s, t_now_s,
    enable_forward)` call per frame."""
    core = load_backend(backend) if isinstance(backend, str) else backend
    return core.FrameCore(
        config,
        camera_matrix=np.asarray(camera_matrix, dtype=np.float64),
        dist_coeffs=np.asarray(dist_coeffs, dtype=np.float64).reshape(-1),
        marker_length_m=marker_length_m,
        lens_model=lens_model,
    )
