"""The whole loop, frame in -> setpoint out, timed on rendered frames in one thread.

Three loops see the same frames (an approach from 1.6 m to 0.3 m at a yaw that shrinks from
30 deg, with sensor noise), one after the other, each with `cv2.setNumThreads(1)`:

- `rust` and `python`: cfvision's own per-tick work, the detector (decimated search, then a
  tracking ROI, quad refinement at full resolution) and the per-frame core (pose, filter, PID)
  of that backend, then the state machine's command, exactly as `MissionRunner` calls them.
- `thesis_baseline`: the thesis's loop (appendix A) without its sleeps, blocking cflib calls,
  display and video writing: full-frame `cv2.undistort`, full-resolution `detectMarkers`,
  `solvePnP`, Euler angles, the 10-sample moving average, filterpy's `KalmanFilter` (8 states,
  update then predict) and simple-pid's `PID` for yaw and lateral, with the thesis's gains,
  limits and sample times.

Rate is frames per second back to back; latency is per frame from the frame's hand-over to
the setpoint.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.benchmarks.extras import baseline_skip_reason, missing_baseline_modules
from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.sim.camera.scene import MarkerSpec
from cfvision.vision.calibration import CameraCalibration

U8 = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]

# The speed targets the bench reports as met or not.
TARGET_RUST_RATE_HZ = 300.0
TARGET_RATIO_VS_BASELINE = 5.0
# The rendered approach: frames, and how often each is fed through the loop.
FRAMES_FULL, REPEATS_FULL = 120, 5
FRAMES_QUICK, REPEATS_QUICK = 30, 1
FRAME_PERIOD_S = 1.0 / 30.0
NOISE_SIGMA = 2.0

# The thesis's loop (appendix A): gains, limits, filter and averaging.
THESIS_KP_PSI, THESIS_KI_PSI, THESIS_KD_PSI = 1.0, 0.1, 0.045
THESIS_KP_X, THESIS_KI_X, THESIS_KD_X = 5.1, 5.40, 0.62
THESIS_PID_X_SAMPLE_S = 0.05
THESIS_PSI_LIMITS = (-60.0, 60.0)
THESIS_X_LIMITS = (-20.0, 20.0)
THESIS_KF_UNCERTAINTY = 0.04
THESIS_SAMPLES_MAX = 10
THESIS_NF_MAX = 8
THESIS_ALPHA = 0.91


@dataclass(frozen=True)
class BenchFrame:
    image: U8
    t_capture_s: float


def render_approach(n: int, seed: int = 3) -> tuple[list[BenchFrame], CameraCalibration]:
    """`n` frames of an approach toward the default marker with the thesis calibration."""
    calibration = CameraCalibration.thesis_default()
    marker = MarkerSpec()
    effects = Effects(noise_sigma=NOISE_SIGMA)
    frames: list[BenchFrame] = []
    for k in range(n):
        s = k / max(n - 1, 1)
        distance = 1.6 - 1.3 * s
        yaw = 30.0 * (1.0 - s)
        offset = (0.12 * (1.0 - s) * math.cos(7.0 * s), 0.03)
        R_C_O, t_C_O = marker_pose_facing(distance, yaw_deg=yaw, offset_C_m=offset)
        image, _ = render_marker_view(
            R_C_O, t_C_O, calibration=calibration, marker=marker, effects=effects, seed=seed
        )
        frames.append(BenchFrame(image, k * FRAME_PERIOD_S))
    return frames, calibration


def _sequence(frames: Sequence[BenchFrame], passes: int) -> list[BenchFrame]:
    """The approach flown back and forth `passes` times, stamped at the frame rate: the pose
    stays continuous and capture times keep increasing, as in flight."""
    out: list[BenchFrame] = []
    for p in range(passes):
        ordered = frames if p % 2 == 0 else frames[::-1]
        for f in ordered:
            out.append(BenchFrame(f.image, len(out) * FRAME_PERIOD_S))
    return out


def _time_loop(
    step: Callable[[BenchFrame], bool], frames: Sequence[BenchFrame], repeats: int
) -> dict[str, Any]:
    """Runs `step` (True when it saw the marker) over the approach `repeats` times after a
    few warm-up frames."""
    warm = min(5, len(frames))
    sequence = _sequence(frames, repeats)
    # the warm-up frames come first and are stamped before the timed ones
    shifted = [BenchFrame(f.image, f.t_capture_s + warm * FRAME_PERIOD_S) for f in sequence]
    for k in range(warm):
        step(BenchFrame(frames[k].image, k * FRAME_PERIOD_S))
    latencies: list[float] = []
    detected = 0
    t0 = time.perf_counter()
    for f in shifted:
        t_in = time.perf_counter()
        detected += bool(step(f))
        latencies.append(time.perf_counter() - t_in)
    total = time.perf_counter() - t0
    lat_ms = 1000.0 * np.asarray(latencies)
    return {
        "rate_hz": len(latencies) / total,
        "latency_ms": {
            "p50": float(np.percentile(lat_ms, 50)),
            "p99": float(np.percentile(lat_ms, 99)),
        },
        "frames": len(latencies),
        "detected": detected,
    }


# --- the thesis-style baseline --------------------------------------------------------------
def _euler_zyx_deg(R: F64) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in degrees, ZYX, as the thesis's angleFromAruco computes them."""
    sy = math.hypot(R[0, 0], R[1, 0])
    if sy > 1e-6:
        roll = math.atan2(R[2, 1], R[2, 2])
        pitch = math.atan2(-R[2, 0], sy)
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:
        roll = math.atan2(-R[1, 2], R[1, 1])
        pitch = math.atan2(-R[2, 0], sy)
        yaw = 0.0
    return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)


class ThesisLoop:
    """The thesis's per-frame processing (appendix A), without sleeps or blocking I/O."""

    def __init__(self, calibration: CameraCalibration, marker: MarkerSpec) -> None:
        from filterpy.kalman import KalmanFilter
        from simple_pid import PID

        self.K = np.asarray(calibration.camera_matrix, dtype=np.float64)
        self.dist = np.asarray(calibration.dist_coeffs, dtype=np.float64)
        self.marker_id = marker.marker_id
        h = marker.size_m / 2.0
        self.obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        self.detector = cv2.aruco.ArucoDetector(marker.aruco(), cv2.aruco.DetectorParameters())
        f = KalmanFilter(dim_x=8, dim_z=4)
        f.x = np.zeros((8, 1))
        f.F = np.eye(8)
        for i in (0, 2, 4, 6):
            f.F[i, i + 1] = 1.0
        f.H = np.zeros((4, 8))
        for row, col in enumerate((0, 2, 4, 6)):
            f.H[row, col] = 1.0
        f.R *= THESIS_KF_UNCERTAINTY
        f.Q *= THESIS_KF_UNCERTAINTY * 0.1
        self.kf = f
        self.pid = PID(0, 0, 0, setpoint=0.0)
        self.pid_x = PID(0, 0, 0, setpoint=0.0)
        # The thesis passes (Kp, Kd, Ki) to `tunings`, which simple-pid reads as (Kp, Ki, Kd):
        # kept, since this is the loop as it flew.
        self.pid.tunings = (THESIS_KP_PSI, THESIS_KD_PSI, THESIS_KI_PSI)
        self.pid_x.tunings = (THESIS_KP_X, THESIS_KD_X, THESIS_KI_X)
        self.pid_x.sample_time = THESIS_PID_X_SAMPLE_S
        self.pid.output_limits = THESIS_PSI_LIMITS
        self.pid_x.output_limits = THESIS_X_LIMITS
        self.zs: F64 = np.array([])
        self.ds: F64 = np.array([])
        self.xs: F64 = np.array([])
        self.ys: F64 = np.array([])
        self.nf = THESIS_NF_MAX + 1
        self.measured = False
        self.command = (0.0, 0.0)  # (yaw, lateral) PID outputs of the last frame

    def step(self, frame: BenchFrame) -> bool:
        """One frame through the thesis loop; True when the marker was measured."""
        self.command = self._step(frame)
        return self.measured

    def _step(self, frame: BenchFrame) -> tuple[float, float]:
        img = cv2.undistort(frame.image, self.K, self.dist)
        corners, ids, _ = self.detector.detectMarkers(img)
        meas: tuple[float, float, float, float] | None = None
        if ids is not None and self.marker_id in ids.ravel():
            idx = int(np.flatnonzero(ids.ravel() == self.marker_id)[0])
            c = np.asarray(corners[idx], dtype=np.float64).reshape(4, 2)
            ok, rvec, tvec = cv2.solvePnP(self.obj, c, self.K, self.dist)
            if ok:
                R, _ = cv2.Rodrigues(rvec)
                yaw, _, _ = _euler_zyx_deg(np.asarray(R, dtype=np.float64))
                # the thesis's angCor: fold the marker-facing yaw to around 0
                psi = 180.0 - yaw if yaw > 0 else abs(yaw) - 180.0
                tx, ty, tz = (float(v) for v in np.asarray(tvec).ravel())
                meas = (psi, tz, tx, ty)
        self.measured = meas is not None
        if meas is not None:
            self.zs = np.append(self.zs, meas[0])
            self.ds = np.append(self.ds, meas[1])
            self.xs = np.append(self.xs, meas[2])
            self.ys = np.append(self.ys, meas[3])
            psi = float(np.average(self.zs))
            dist_z, dist_x = float(np.average(self.ds)), float(np.average(self.xs))
            dist_y = float(np.average(self.ys))
            if np.size(self.zs) >= THESIS_SAMPLES_MAX:
                self.zs, self.ds = np.delete(self.zs, 0), np.delete(self.ds, 0)
                self.xs, self.ys = np.delete(self.xs, 0), np.delete(self.ys, 0)
            self.kf.update(np.array([psi, dist_z, dist_x, dist_y]))
            self.kf.predict()
            self.nf = 0
            yaw_cmd, x_cmd = psi, round(dist_x, 2)
        else:
            self.kf.update(None)
            self.kf.predict()
            if self.nf < THESIS_NF_MAX:
                for i in (1, 3, 5, 7):
                    self.kf.x[i, 0] *= THESIS_ALPHA
                yaw_cmd, x_cmd = float(self.kf.x[0, 0]), round(float(self.kf.x[4, 0]), 2)
                self.nf += 1
            else:
                yaw_cmd, x_cmd = 0.0, 0.0
        # simple-pid gives None until its first sample time has passed
        u_psi, u_x = self.pid(yaw_cmd), self.pid_x(x_cmd)
        return (0.0 if u_psi is None else float(u_psi)), (0.0 if u_x is None else float(u_x))


# --- cfvision's loop ------------------------------------------------------------------------
def _cfvision_step(backend: str, calibration: CameraCalibration) -> Callable[[BenchFrame], bool]:
    """Detector -> core -> state machine command, as `MissionRunner._tick` calls them."""
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector  # the runner's own
    from cfvision.mission.config import MissionConfig
    from cfvision.mission.states import Estimate, FrameEvent, Mission, TickInputs

    config = MissionConfig()
    detector = VisionDetector(config, calibration, backend)
    core = FrameCoreAdapter(config, calibration, backend)
    mission = Mission(config)
    mission.start(0.0)
    t0 = time.perf_counter()

    def step(frame: BenchFrame) -> bool:
        sighting = detector.locate(frame.image)
        now = time.perf_counter() - t0
        result = core.process(
            None if sighting is None else sighting.corners_px,
            frame.t_capture_s,
            frame.t_capture_s + 0.1,
            mission.forward_enabled,
        )
        est: Estimate | None = result.estimate
        mission.step(
            TickInputs(
                t_s=now,
                frame=FrameEvent.NEW,
                detected=sighting is not None,
                accepted=result.accepted,
                estimate=est,
                filter_lost=result.lost,
            )
        )
        return sighting is not None

    return step


def run_loop_bench(quick: bool = False) -> dict[str, Any]:
    """{"loop": {"rust": {...}, "python": {...}, "thesis_baseline": {...}, ratios}}."""
    n, repeats = (FRAMES_QUICK, REPEATS_QUICK) if quick else (FRAMES_FULL, REPEATS_FULL)
    frames, calibration = render_approach(n)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        loop: dict[str, Any] = {}
        for backend in ("rust", "python"):
            loop[backend] = _time_loop(_cfvision_step(backend, calibration), frames, repeats)
        missing = missing_baseline_modules()
        if missing:
            loop["thesis_baseline"] = {"skipped": baseline_skip_reason(missing)}
        else:
            try:
                baseline = ThesisLoop(calibration, MarkerSpec())
                # the baseline is slow: one pass is plenty to time it
                timed = _time_loop(baseline.step, frames, max(1, repeats // 2))
            except Exception as exc:  # a fault of the thesis's libraries: keep our numbers
                timed = {"skipped": f"failed: {type(exc).__name__}: {exc}"}
            loop["thesis_baseline"] = timed
    finally:
        cv2.setNumThreads(threads)
    rust, py = loop["rust"]["rate_hz"], loop["python"]["rate_hz"]
    base = loop["thesis_baseline"].get("rate_hz")
    loop["rust_vs_python"] = rust / py
    met: bool | None = None  # unknown without the baseline
    if base is not None:
        loop["rust_vs_baseline"] = rust / base
        loop["python_vs_baseline"] = py / base
        met = bool(rust >= TARGET_RUST_RATE_HZ and rust / base >= TARGET_RATIO_VS_BASELINE)
    loop["targets"] = {
        "rust_rate_hz_min": TARGET_RUST_RATE_HZ,
        "rust_vs_baseline_min": TARGET_RATIO_VS_BASELINE,
        "met": met,
    }
    return {"loop": loop}
