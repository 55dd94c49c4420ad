"""`cfvision detect --view`: each frame of each input with every marker found on it (outline,
id, and axes with a calibration), on a `frame` timeline counting the frames shown."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import rerun as rr

from cfvision.view.recording import ViewRecording
from cfvision.view.scene import IMAGE, camera_image, log_marker_2d
from cfvision.vision.calibration import CameraCalibration

TIMELINE = "frame"
DETECTIONS = f"{IMAGE}/detections"
SOURCE = "source"


class DetectionView:
    """Logs frames and their detections (`vision.detector.Detection`) in order."""

    def __init__(
        self,
        recording: ViewRecording,
        calibration: CameraCalibration | None,
        marker_length_m: float,
    ) -> None:
        self.recording = recording
        self.rec = recording.stream
        self.calibration = calibration
        self.marker_length_m = marker_length_m
        self.frames = 0
        self._shown = 0  # markers drawn on the last frame

    def frame(
        self, label: str, index: int, gray: npt.NDArray[np.uint8], detections: Sequence[Any]
    ) -> None:
        rec = self.rec
        rec.set_time(TIMELINE, sequence=self.frames)
        self.frames += 1
        rec.log(SOURCE, rr.TextLog(f"{label} [{index}]: {len(detections)} marker(s)"))
        rec.log(IMAGE, camera_image(gray))
        for k in range(len(detections), self._shown):  # markers of the frame before, gone
            rec.log(f"{DETECTIONS}/{k}/marker", rr.Clear(recursive=False))
            rec.log(f"{DETECTIONS}/{k}/axes", rr.Clear(recursive=False))
        self._shown = len(detections)
        for k, det in enumerate(detections):
            pose = None
            if det.pose is not None:
                R, _ = cv2.Rodrigues(np.asarray(det.pose.rvec, dtype=np.float64).reshape(3))
                t = np.asarray(det.pose.tvec, dtype=np.float64).reshape(3)
                pose = (np.asarray(R, dtype=np.float64), t)
            log_marker_2d(
                rec,
                det.corners,
                det.id,
                pose,
                self.calibration,
                self.marker_length_m,
                base=f"{DETECTIONS}/{k}",
            )

    def close(self) -> None:
        self.recording.close()
