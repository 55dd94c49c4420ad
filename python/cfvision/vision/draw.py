"""Drawing detections on frames: marker outline, id, and the pose's axes."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.detections import Detection

U8 = npt.NDArray[np.uint8]

OUTLINE_BGR = (0, 255, 0)
FIRST_CORNER_BGR = (0, 0, 255)
TEXT_BGR = (255, 0, 0)
AXES_BGR = ((0, 0, 255), (0, 255, 0), (255, 0, 0))  # x red, y green, z blue
AXIS_THICKNESS_PX = 3


def annotate(
    frame: U8,
    detections: list[Detection],
    camera: CameraCalibration | None = None,
    marker_length_m: float = 0.2,
) -> U8:
    """A BGR copy of `frame` (gray or BGR) with each marker's outline, its first corner, its
    id and, with a calibration and a pose, the marker's axes (x red, y green, z blue)."""
    out: U8 = np.asarray(
        cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2 else frame.copy(),
        dtype=np.uint8,
    )
    for det in detections:
        pts = np.round(det.corners * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, OUTLINE_BGR, 1, cv2.LINE_AA, shift=4)
        c0 = tuple(int(v) for v in np.round(det.corners[0] * 16))
        cv2.circle(out, c0, 3 * 16, FIRST_CORNER_BGR, 1, cv2.LINE_AA, shift=4)
        org = tuple(int(v) for v in det.corners.mean(axis=0))
        cv2.putText(out, str(det.id), org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT_BGR, 1, cv2.LINE_AA)
        if camera is not None and det.pose is not None:
            _draw_axes(out, camera, det.pose.rvec, det.pose.tvec, marker_length_m / 2)
    return out


def _draw_axes(
    out: U8, camera: CameraCalibration, rvec: npt.ArrayLike, tvec: npt.ArrayLike, length_m: float
) -> None:
    """The marker's axes through the calibration's own model (cv2.drawFrameAxes would drop the
    camera matrix's skew, see `vision.calibration`)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    pts_C = np.vstack([np.zeros(3), np.eye(3) * length_m]) @ R.T + t
    if np.any(pts_C[:, 2] <= 0.0):
        return  # an axis reaches behind the camera: no line to draw
    px = np.round(camera.project(pts_C) * 16).astype(np.int64)
    origin = (int(px[0, 0]), int(px[0, 1]))
    for k in range(3):
        end = (int(px[k + 1, 0]), int(px[k + 1, 1]))
        cv2.line(out, origin, end, AXES_BGR[k], AXIS_THICKNESS_PX, cv2.LINE_AA, shift=4)
