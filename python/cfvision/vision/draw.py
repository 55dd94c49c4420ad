"""Drawing detections on frames: marker outline, id, and the pose's axes."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.detector import Detection

U8 = npt.NDArray[np.uint8]

OUTLINE_BGR = (0, 255, 0)
FIRST_CORNER_BGR = (0, 0, 255)
TEXT_BGR = (255, 0, 0)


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
            cv2.drawFrameAxes(
                out,
                camera.camera_matrix,
                camera.dist_coeffs,
                det.pose.rvec,
                det.pose.tvec,
                marker_length_m / 2,
            )
    return out
