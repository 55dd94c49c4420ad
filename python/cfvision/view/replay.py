"""A recorded flight into the same view: `flight.csv` row by row, on the flight's own mission
clock, and the frames of `flight.avi` when the flight was recorded (`cfvision fly --record`).

The video holds the frames the recorder was handed, already annotated, in order: the k-th
video frame is taken as the k-th row that looked at a new frame. The log keeps no corners, so
the replayed image shows the recorder's own drawing, not a new outline.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.flightlog.plot import (
    DEFAULT_MARKER_LENGTH_M,
    DEFAULT_STANDOFF_M,
    FlightLog,
    load_flight_log,
)
from cfvision.flightlog.writer import VIDEO_NAME
from cfvision.view.recording import ViewRecording
from cfvision.view.scene import FlightScene, number, rows_from_columns

U8 = npt.NDArray[np.uint8]
DEFAULT_MARKER_ID = 24


def _config_value(log: FlightLog, section: str, key: str, default: float) -> float:
    value = (log.summary.get("config") or {}).get(section, {}).get(key)
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return default


def frame_rows(rows: Sequence[dict[str, Any]]) -> list[int]:
    """Indices of the rows that looked at a new frame (a new frame_seq with a detection
    verdict), in order: the rows the recorder was handed a frame with."""
    out: list[int] = []
    last = math.nan
    for i, row in enumerate(rows):
        seq = number(row, "frame_seq")
        if math.isfinite(seq) and seq != last and math.isfinite(number(row, "detected")):
            out.append(i)
        if math.isfinite(seq):
            last = seq
    return out


def _video_frames(path: Path) -> Iterator[U8]:
    cap = cv2.VideoCapture(str(path))
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            yield np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    finally:
        cap.release()


def replay(log_dir: str | Path, recording: ViewRecording) -> FlightScene:
    """Logs the flight in `log_dir` (flightlog.plot.FlightLogError if it is not one)."""
    log = load_flight_log(log_dir)
    scene = FlightScene(
        recording.stream,
        calibration=None,
        marker_id=int(_config_value(log, "marker", "id", DEFAULT_MARKER_ID)),
        marker_length_m=_config_value(log, "marker", "length_m", DEFAULT_MARKER_LENGTH_M),
        standoff_m=_config_value(log, "approach", "standoff_m", DEFAULT_STANDOFF_M),
    )
    rows = rows_from_columns(log.data, log.text)
    video = Path(log_dir) / VIDEO_NAME
    frames = iter(_video_frames(video)) if video.is_file() else iter(())
    with_frame = set(frame_rows(rows)) if video.is_file() else set()
    for i, row in enumerate(rows):
        if i in with_frame:
            image = next(frames, None)
            if image is not None:
                scene.frame(number(row, "t_s"), image, None)
        scene.tick(row)
    scene.end()
    return scene
