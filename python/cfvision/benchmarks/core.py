"""The core section of `cfvision bench`: the per-frame stages of the Rust core and its
pure-Python twin timed side by side in one run.

Stages: `pose_from_corners` (solve_square_pose: corner undistortion + IPPE, both solutions),
`kalman_step` (PoseKalman predict + update, the thesis's 4 measured axes), `pid_step` (one Pid
step) and `core_frame` (one FrameCore.process call: pose -> filter -> control). Each stage is
called in rounds of n calls; a round's time / n is one sample, the report gives the median of
the samples in microseconds and the speedup python / rust. The inputs are a marker seen by the
thesis camera (calibration 5.1) at 1.2 m, 25 deg off-axis, with 0.3 px corner noise. Where the
thesis's own libraries are installed (the `bench` extra), their equivalent steps are timed as
`baselines` for comparison.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision import frames
from cfvision.benchmarks.extras import baseline_skip_reason
from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig, make_frame_core

F64 = npt.NDArray[np.float64]

# Thesis calibration (5.1; cy as corrected in thesis-figures.json) and marker (4.5).
CAMERA_MATRIX: F64 = np.array(
    [[248.1442, -0.263, 308.4223], [0.0, 244.0496, 255.108], [0.0, 0.0, 1.0]]
)
DIST_COEFFS: F64 = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
MARKER_LENGTH_M = 0.19
STAGES = ("pose_from_corners", "kalman_step", "pid_step", "core_frame")
N_INPUTS = 64  # distinct noisy corner sets, cycled
ROUND_S = 0.004  # target duration of one round
ROUNDS = 31
QUICK_ROUNDS = 3


def marker_corners(rng: np.random.Generator, n: int, noise_px: float = 0.3) -> list[F64]:
    """Distorted corner pixels of the marker seen from 1.2 m, 25 deg off-axis, with noise."""
    twin = load_backend("python")
    mount = frames.CameraMount()
    R_W_B = frames.rotation_zyx(math.pi + math.radians(25.0))
    R_W_C, p_W_C = frames.camera_in_world(np.array([1.2, 0.15, 0.3]), R_W_B, mount)
    R_C_O, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, 0.3)
    h = MARKER_LENGTH_M / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    p_C = obj @ R_C_O.T + t_C_O
    norm = np.ascontiguousarray(p_C[:, :2] / p_C[:, 2:3])
    corners = twin.distort_points(norm, CAMERA_MATRIX, DIST_COEFFS)
    return [corners + rng.normal(0.0, noise_px, corners.shape) for _ in range(n)]


def _median_us(step: Callable[[int], object], rounds: int) -> float:
    """Median over rounds of the per-call time of `step(i)`, with n per round calibrated so
    that a round lasts about ROUND_S."""
    n = 1
    while True:
        t0 = time.perf_counter()
        for i in range(n):
            step(i)
        if time.perf_counter() - t0 > ROUND_S / 4 or n >= 1 << 16:
            break
        n *= 2
    n = max(1, int(n * ROUND_S / max(time.perf_counter() - t0, 1e-9)))
    samples = []
    counter = 0
    for _ in range(rounds):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            step(counter)
            counter += 1
        samples.append((time.perf_counter_ns() - t0) / n / 1e3)
    return statistics.median(samples)


def _stage_steps(backend: str, corners: list[F64]) -> dict[str, Callable[[int], object]]:
    core = load_backend(backend)
    zs = [
        np.array([0.1, 0.05, 1.2, 0.0]) + 0.01 * np.sin([k, 2 * k, 3 * k, 4 * k])
        for k in range(N_INPUTS)
    ]
    kf = core.PoseKalman(
        4, [4.0, 1.0, 1.0, 1.0], [2.5e-3, 1e-4, 9e-4, 1e-4], [True, False, False, False]
    )
    kf.reset(zs[0])
    pid = core.Pid(
        1.0,
        0.1,
        0.045,
        beta=0.0,
        derivative_tau_s=0.05,
        output_min=-1.5,
        output_max=1.5,
        rate_limit=3.0,
    )
    frame_core = make_frame_core(
        FrameCoreConfig(),
        core,
        camera_matrix=CAMERA_MATRIX,
        dist_coeffs=DIST_COEFFS,
        marker_length_m=MARKER_LENGTH_M,
    )
    dt = 1.0 / 30.0

    def pose(i: int) -> object:
        return core.solve_square_pose(
            corners[i % N_INPUTS], CAMERA_MATRIX, DIST_COEFFS, MARKER_LENGTH_M
        )

    def kalman(i: int) -> object:
        kf.predict(dt)
        return kf.update(zs[i % N_INPUTS])

    t_pid = [0.0]

    def pid_step(i: int) -> object:
        t_pid[0] += dt
        return pid.step(0.0, 0.01 * math.sin(i), t_pid[0])

    t_frame = [0.0]

    def frame(i: int) -> object:
        t_frame[0] += dt
        t = t_frame[0]
        return frame_core.process(corners[i % N_INPUTS], t, t + 0.1)

    return {
        "pose_from_corners": pose,
        "kalman_step": kalman,
        "pid_step": pid_step,
        "core_frame": frame,
    }


def _baselines(corners: list[F64], rounds: int) -> dict[str, Any]:
    """The thesis's libraries for the same steps, when installed (cv2 always is)."""
    import cv2

    out: dict[str, Any] = {}
    h = MARKER_LENGTH_M / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def solve_pnp(i: int) -> object:
        return cv2.solvePnP(
            obj, corners[i % N_INPUTS], CAMERA_MATRIX, DIST_COEFFS, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )

    out["opencv_solvepnp_ippe_square"] = _median_us(solve_pnp, rounds)
    try:
        from filterpy.kalman import KalmanFilter
    except ImportError:
        out["filterpy_kalman_step_skipped"] = baseline_skip_reason(["filterpy"])
    else:
        kf = KalmanFilter(dim_x=8, dim_z=4)
        kf.F = np.kron(np.eye(4), np.array([[1.0, 1 / 30], [0.0, 1.0]]))
        kf.H = np.zeros((4, 8))
        kf.H[[0, 1, 2, 3], [0, 2, 4, 6]] = 1.0
        kf.R *= 0.04
        kf.Q *= 0.004
        z = np.array([0.1, 0.05, 1.2, 0.0])

        def filterpy_step(i: int) -> object:
            kf.predict()
            kf.update(z)
            return kf.x

        out["filterpy_kalman_step"] = _median_us(filterpy_step, rounds)
    try:
        from simple_pid import PID
    except ImportError:
        out["simple_pid_step_skipped"] = baseline_skip_reason(["simple-pid"])
    else:
        clock = [0.0]
        spid = PID(1.0, 0.1, 0.045, setpoint=0.0, sample_time=None, time_fn=lambda: clock[0])

        def simple_pid_step(i: int) -> object:
            clock[0] += 1 / 30
            return spid(0.01 * math.sin(i))

        out["simple_pid_step"] = _median_us(simple_pid_step, rounds)
    return out


def run_core_bench(quick: bool) -> dict[str, Any]:
    """Per-stage medians (microseconds) for both backends and the speedups python / rust."""
    rounds = QUICK_ROUNDS if quick else ROUNDS
    corners = marker_corners(np.random.default_rng(0), N_INPUTS)
    stages: dict[str, dict[str, float]] = {}
    for backend in ("rust", "python"):
        steps = _stage_steps(backend, corners)
        stages[backend] = {name: _median_us(steps[name], rounds) for name in STAGES}
    speedup = {name: stages["python"][name] / stages["rust"][name] for name in STAGES}
    return {
        "stages": stages,
        "speedup": speedup,
        "baselines": _baselines(corners, rounds),
    }
