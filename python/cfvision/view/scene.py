"""What the view shows, entity by entity, on the `mission` timeline (seconds of the mission
clock, the flight log's `t_s`), so a live view and a replay of its log line up.

    camera/image                 the camera frame (gray)
    camera/image/marker          the detected marker's outline, labelled with its id
    camera/image/axes            the marker's axes (x red, y green, z blue) from its pose
    world                        the marker frame M (docs/frames.md): x out of the face, z up
    world/marker                 the marker's square, at the origin
    world/target                 the landing spot at the stand-off
    world/vehicle                the filtered vehicle pose in M (translation, yaw)
    world/vehicle/body           a box the size of a Crazyflie
    world/trajectory             the filtered positions so far
    errors                       filtered lateral, forward (from the stand-off) and yaw errors
    setpoints                    the setpoint sent: vx, vy (body), yaw rate, height
    filter/nis                   normalised innovation squared of the Kalman filter
    loop/rate_hz                 frames processed per second (over RATE_WINDOW_FRAMES)
    loop/latency_ms              frame arrival to setpoint, processing, the video link's delay
    telemetry/battery_v
    mission/state                the state as it changes (a text log line per transition)

A row is a flight log row (`flightlog.writer.COLUMNS`): live from the runner (missing keys,
None) or read back from flight.csv (NaN), both taken the same way.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import rerun as rr

from cfvision.frames import yaw_in_marker_from_relative
from cfvision.vision import lens_models
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

TIMELINE = "mission"
IMAGE = "camera/image"
MARKER_2D = "camera/image/marker"
AXES_2D = "camera/image/axes"
WORLD = "world"
MARKER_3D = "world/marker"
TARGET = "world/target"
VEHICLE = "world/vehicle"
BODY = "world/vehicle/body"
TRAJECTORY = "world/trajectory"
STATE = "mission/state"

OUTLINE_RGB = (0, 255, 0)
AXES_RGB = ((255, 0, 0), (0, 255, 0), (0, 0, 255))  # x red, y green, z blue
TRAJECTORY_RGB = (255, 170, 0)
# The Crazyflie 2.x: 92 mm motor to motor, about 30 mm high with the decks.
BODY_HALF_SIZES_M = (0.046, 0.046, 0.015)
JPEG_QUALITY = 80
# The loop rate is taken over this many frames (as in the flight report).
RATE_WINDOW_FRAMES = 10
# The trajectory is sent again after this many new points (each send carries it all).
TRAJECTORY_EVERY = 5

# Time series, a plot each: entity -> its series (name, column, offset subtracted, scale). A
# value the row lacks is logged as NaN (a takeoff has a height setpoint but no velocities).
# One log call per plot: the worker shares the interpreter with the control thread.
SERIES: dict[str, tuple[tuple[str, str, str, float], ...]] = {
    "errors": (
        ("lateral_m", "est_lateral_m", "", 1.0),
        ("forward_m (from the stand-off)", "est_forward_m", "standoff", 1.0),
        ("yaw_deg", "est_yaw_rad", "", 180.0 / math.pi),
    ),
    "setpoints": (
        ("vx_body_mps", "cmd_vx_body_mps", "", 1.0),
        ("vy_body_mps", "cmd_vy_body_mps", "", 1.0),
        ("yaw_rate_deg_s", "cmd_yaw_rate_deg_s", "", 1.0),
        ("z_m", "cmd_z_m", "", 1.0),
    ),
    "filter/nis": (("nis", "nis", "", 1.0),),
    "loop/latency_ms": (
        ("frame to setpoint", "loop_latency_ms", "", 1.0),
        ("processing", "processing_ms", "", 1.0),
        ("video link", "video_latency_ms", "", 1.0),
    ),
    "telemetry/battery_v": (("battery_v", "battery_v", "", 1.0),),
}
RATE = "loop/rate_hz"


def number(row: Mapping[str, Any], key: str) -> float:
    """A row's number, NaN where it has none (missing, None, empty, NaN, text)."""
    value = row.get(key)
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, int | float):
        return float(value)
    return math.nan


def camera_image(image: U8) -> rr.EncodedImage:
    """A frame as JPEG (a raw 640x480 frame is 300 kB, a flight's worth hundreds of MB),
    encoded by OpenCV, which lets go of the GIL meanwhile: the control thread runs on."""
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError(f"cannot encode a {image.shape} frame as JPEG")
    return rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg")


def marker_pose_from_corners(
    corners_px: F64, calibration: CameraCalibration, length_m: float
) -> tuple[F64, F64] | None:
    """(R_C_O, t_C_O) of a marker from its four corners (OpenCV order), or None: OpenCV's
    square solver, for drawing the marker's axes."""
    h = length_m / 2.0
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    # undistorted to convergence first (any of the lens models, the skew included):
    # solvePnP's own few iterations leave a close marker's corners (far out in a strongly
    # distorting lens) pixels off
    norm = lens_models.undistort(
        calibration.model, calibration.camera_matrix, calibration.dist_coeffs, corners_px
    ).reshape(4, 1, 2)
    found, rvec, tvec = cv2.solvePnP(obj, norm, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not found:
        return None
    R, _ = cv2.Rodrigues(rvec)
    return np.asarray(R, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3)


def log_marker_2d(
    rec: rr.RecordingStream,
    corners_px: F64,
    marker_id: int,
    pose: tuple[F64, F64] | None,
    calibration: CameraCalibration | None,
    length_m: float,
    base: str = IMAGE,
) -> None:
    """One marker on the image at `base`: its closed outline with its id, and its axes."""
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    rec.log(
        f"{base}/marker",
        rr.LineStrips2D([np.vstack([c, c[:1]])], colors=[OUTLINE_RGB], labels=[f"id {marker_id}"]),
    )
    strips = []
    if pose is not None and calibration is not None:
        R, t = pose
        axes_O = np.vstack([np.zeros(3), np.eye(3) * (length_m / 2.0)])
        if bool(np.all((axes_O @ R.T + t)[:, 2] > 0.0)):
            px = lens_models.project(
                calibration.model,
                calibration.camera_matrix,
                calibration.dist_coeffs,
                axes_O @ R.T + t,
            )
            strips = [np.vstack([px[0], px[k + 1]]) for k in range(3)]
    if strips:
        rec.log(f"{base}/axes", rr.LineStrips2D(strips, colors=list(AXES_RGB)))
    else:
        rec.log(f"{base}/axes", rr.Clear(recursive=False))


class FlightScene:
    """Logs one flight's frames and rows into a recording (one thread at a time)."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        calibration: CameraCalibration | None,
        marker_id: int,
        marker_length_m: float,
        standoff_m: float,
    ) -> None:
        self.rec = rec
        self.calibration = calibration
        self.marker_id = marker_id
        self.marker_length_m = marker_length_m
        self.standoff_m = standoff_m
        self.frames = 0
        self.rows = 0
        self._state = ""
        self._arrivals: deque[float] = deque(maxlen=RATE_WINDOW_FRAMES + 1)
        self._last_seq = math.nan
        self._trajectory: list[tuple[float, float, float]] = []
        self._t_last = 0.0
        self._log_static()

    def _log_static(self) -> None:
        rec, h = self.rec, self.marker_length_m / 2.0
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        square = np.array([[0.0, -h, h], [0.0, h, h], [0.0, h, -h], [0.0, -h, -h], [0.0, -h, h]])
        rec.log(
            MARKER_3D,
            rr.LineStrips3D(
                [square], colors=[(255, 255, 255)], labels=[f"marker {self.marker_id}"]
            ),
            static=True,
        )
        rec.log(
            TARGET,
            rr.Points3D([[self.standoff_m, 0.0, 0.0]], radii=[0.01], labels=["stand-off"]),
            static=True,
        )
        rec.log(BODY, rr.Boxes3D(half_sizes=[BODY_HALF_SIZES_M]), static=True)
        for entity, series in SERIES.items():
            rec.log(entity, rr.SeriesLines(names=[name for name, *_ in series]), static=True)

    def _time(self, t_s: float) -> None:
        # Rerun's time is per thread: each call sets it for the thread that logs.
        self.rec.set_time(TIMELINE, duration=t_s)
        self._t_last = t_s

    def frame(self, t_s: float, image: U8, corners_px: F64 | None) -> None:
        """A camera frame and the target marker's outline (None: not detected)."""
        self._time(t_s)
        self.frames += 1
        self.rec.log(IMAGE, camera_image(image))
        if corners_px is None:
            self.rec.log(MARKER_2D, rr.Clear(recursive=False))
            self.rec.log(AXES_2D, rr.Clear(recursive=False))
            return
        pose = None
        if self.calibration is not None:
            pose = marker_pose_from_corners(corners_px, self.calibration, self.marker_length_m)
        log_marker_2d(
            self.rec, corners_px, self.marker_id, pose, self.calibration, self.marker_length_m
        )

    def tick(self, row: Mapping[str, Any]) -> None:
        """One flight log row: the pose in 3-D, the time series, the state."""
        t_s = number(row, "t_s")
        if not math.isfinite(t_s):
            return
        self._time(t_s)
        self.rows += 1
        rec = self.rec
        state = str(row.get("state") or "")
        if state and state != self._state:
            event = str(row.get("event") or "")
            text = f"{state} ({event})" if event else state
            rec.log(STATE, rr.TextLog(text, level=rr.TextLogLevel.INFO))
            self._state = state
        for entity, series in SERIES.items():
            values = [
                (number(row, column) - (self.standoff_m if offset else 0.0)) * scale
                for _, column, offset, scale in series
            ]
            if any(math.isfinite(v) for v in values):
                rec.log(entity, rr.Scalars(values))
        self._rate(row)
        self._vehicle(row)

    def _rate(self, row: Mapping[str, Any]) -> None:
        seq, arrival = number(row, "frame_seq"), number(row, "t_arrival_s")
        if not (math.isfinite(seq) and math.isfinite(arrival)) or seq == self._last_seq:
            return
        self._last_seq = seq
        self._arrivals.append(arrival)
        if len(self._arrivals) >= 2:
            span = self._arrivals[-1] - self._arrivals[0]
            if span > 0.0:
                self.rec.log(RATE, rr.Scalars((len(self._arrivals) - 1) / span))

    def _vehicle(self, row: Mapping[str, Any]) -> None:
        p = [number(row, k) for k in ("est_forward_m", "est_lateral_m", "est_up_m")]
        yaw_rel = number(row, "est_yaw_rad")
        if not all(math.isfinite(v) for v in (*p, yaw_rel)):
            return
        yaw = yaw_in_marker_from_relative(yaw_rel)
        self.rec.log(
            VEHICLE,
            rr.Transform3D(
                translation=p,
                quaternion=rr.Quaternion(xyzw=[0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]),
            ),
        )
        self._trajectory.append((p[0], p[1], p[2]))
        if len(self._trajectory) % TRAJECTORY_EVERY == 1:
            self.rec.log(TRAJECTORY, rr.LineStrips3D([self._trajectory], colors=[TRAJECTORY_RGB]))

    def end(self) -> None:
        """The whole trajectory, at the last time logged."""
        if self._trajectory:
            self._time(self._t_last)
            self.rec.log(TRAJECTORY, rr.LineStrips3D([self._trajectory], colors=[TRAJECTORY_RGB]))


def rows_from_columns(
    data: Mapping[str, Sequence[float] | F64], text: Mapping[str, Sequence[str]]
) -> list[dict[str, Any]]:
    """Rows (dicts) of a flight log read as columns (`flightlog.plot.FlightLog`)."""
    n = len(next(iter(data.values()))) if data else 0
    rows: list[dict[str, Any]] = [{} for _ in range(n)]
    for name, values in data.items():
        for row, v in zip(rows, values, strict=True):
            row[name] = float(v)
    for name, strings in text.items():
        for row, s in zip(rows, strings, strict=True):
            row[name] = s
    return rows
