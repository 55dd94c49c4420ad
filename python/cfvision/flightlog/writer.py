"""The flight log: one CSV row per tick, a summary JSON, and an optional annotated video.

The control thread only hands a row (a dict) to a queue; a background thread writes and
flushes it, so neither disk nor formatting ever delays a setpoint, and a crash of the mission
leaves every row up to the last tick on disk. The video is drawn and encoded on its own
thread too; when it falls behind, frames are skipped (counted) rather than queued without
bound.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

CSV_NAME = "flight.csv"
SUMMARY_NAME = "summary.json"
VIDEO_NAME = "flight.avi"

# The per-tick columns, in order (docs/mission-config.md describes them).
COLUMNS: tuple[str, ...] = (
    # times (mission clock, seconds since the mission started) and the loop's own timing
    "tick", "t_s", "state", "event",
    "frame_seq", "t_capture_s", "t_arrival_s", "t_send_s",
    "video_latency_ms", "loop_latency_ms", "processing_ms",
    # vision: detection and the raw (measured) relative pose
    "detected", "quality",
    # markers of the target id in the frame (when more than one) and the one flown to
    "candidates", "chosen_x_px", "chosen_y_px",
    "meas_yaw_rad", "meas_lateral_m", "meas_forward_m", "meas_up_m",
    # the filter, predicted to the send time
    "est_yaw_rad", "est_lateral_m", "est_forward_m", "est_up_m",
    "est_yaw_rate_rad_s", "est_lateral_mps", "est_forward_mps", "est_up_mps",
    "nis", "accepted", "lost", "ambiguous", "reprojection_px",
    # PID terms and the setpoint sent
    "pid_yaw_p", "pid_yaw_i", "pid_yaw_d",
    "pid_lateral_p", "pid_lateral_i", "pid_lateral_d",
    "pid_forward_p", "pid_forward_i", "pid_forward_d",
    "forward_enabled",
    "cmd_vx_body_mps", "cmd_vy_body_mps", "cmd_yaw_rate_deg_s", "cmd_z_m",
    # telemetry
    "battery_v", "roll_deg", "pitch_deg", "yaw_deg", "odo_x_m", "odo_y_m", "odo_z_m",
    "telemetry_age_s",
)  # fmt: skip

_STOP = object()


def new_log_dir(root: str | Path = "flights") -> Path:
    """A fresh timestamped folder under `root` (never reuses an existing one)."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) / stamp
    path, n = base, 1
    while path.exists():
        path = base.with_name(f"{stamp}-{n}")
        n += 1
    path.mkdir(parents=True)
    return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


class FlightLogWriter:
    """Writes rows with the columns above into `log_dir/flight.csv` from a background thread."""

    def __init__(self, log_dir: str | Path, columns: Sequence[str] = COLUMNS) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self._known = frozenset(self.columns)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._file = open(self.log_dir / CSV_NAME, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._file)
        self._csv.writerow(self.columns)
        self._file.flush()
        self.rows_written = 0
        self.error = ""
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="cfvision-log", daemon=True)
        self._thread.start()

    @property
    def csv_path(self) -> Path:
        return self.log_dir / CSV_NAME

    def write(self, row: Mapping[str, Any]) -> None:
        """Queues one row (keys from `columns`; missing ones are left empty). Never blocks."""
        if self._closed:
            raise RuntimeError("flight log: write after close")
        unknown = row.keys() - self._known
        if unknown:
            raise ValueError(f"row: unknown flight log columns {sorted(unknown)}")
        self._queue.put(dict(row))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            batch = [item]
            # Drain what is waiting, write it all, then flush once.
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            stop = False
            written = 0
            for row in batch:
                if row is _STOP:
                    stop = True
                    continue
                try:
                    self._csv.writerow([_cell(row.get(c)) for c in self.columns])
                    written += 1
                except (OSError, ValueError) as exc:
                    self.error = self.error or f"{type(exc).__name__}: {exc}"
            try:
                self._file.flush()
                # Counted only once flushed: rows_written is what a crash now would leave.
                self.rows_written += written
            except OSError as exc:
                self.error = self.error or f"OSError: {exc}"
            if stop:
                return

    def close(self, timeout_s: float = 5.0) -> None:
        """Writes out everything queued and closes the file; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
        self._file.close()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_summary(log_dir: str | Path, summary: Mapping[str, Any]) -> Path:
    """Writes summary.json atomically (a reader never sees half a file)."""
    path = Path(log_dir) / SUMMARY_NAME
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


@dataclass(frozen=True)
class Overlay:
    """What to draw on one video frame."""

    state: str
    t_s: float
    corners_px: npt.NDArray[np.float64] | None = None
    distance_m: float = math.nan
    yaw_deg: float = math.nan
    lateral_m: float = math.nan
    battery_v: float = math.nan


class VideoRecorder:
    """Annotates and encodes frames on its own thread (MJPG in an AVI, gray in, colour out)."""

    def __init__(self, path: str | Path, fps: float, max_queue: int = 8) -> None:
        if not (math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"fps: must be positive, got {fps}")
        self.path = Path(path)
        self._fps = float(fps)
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=max_queue)
        self._writer: Any = None
        self.frames_written = 0
        self.frames_skipped = 0
        self.error = ""
        self._thread = threading.Thread(target=self._run, name="cfvision-video", daemon=True)
        self._thread.start()

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        """Queues a frame; if the encoder is behind, the frame is skipped. Never blocks."""
        try:
            self._queue.put_nowait((image, overlay))
        except queue.Full:
            self.frames_skipped += 1

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                break
            image, overlay = item
            try:
                self._write(image, overlay)
            except (cv2.error, ValueError) as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"
        if self._writer is not None:
            self._writer.release()

    def _write(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
        h, w = bgr.shape[:2]
        if self._writer is None:
            fourcc = cv2.VideoWriter.fourcc(*"MJPG")
            self._writer = cv2.VideoWriter(str(self.path), fourcc, self._fps, (w, h))
            if not self._writer.isOpened():
                raise ValueError(f"video: cannot open {self.path} for writing")
        if overlay.corners_px is not None:
            pts = np.round(overlay.corners_px).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(bgr, [pts], True, (0, 255, 0), 2)
        lines = [f"{overlay.state}  t={overlay.t_s:6.2f}s"]
        if math.isfinite(overlay.distance_m):
            lines.append(
                f"fwd {overlay.distance_m:5.2f} m  lat {overlay.lateral_m:+5.2f} m"
                f"  yaw {overlay.yaw_deg:+5.1f} deg"
            )
        if math.isfinite(overlay.battery_v):
            lines.append(f"battery {overlay.battery_v:4.2f} V")
        for i, text in enumerate(lines):
            y = h - 12 - 20 * (len(lines) - 1 - i)
            cv2.putText(bgr, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        self._writer.write(bgr)
        self.frames_written += 1

    def close(self, timeout_s: float = 10.0) -> None:
        # Bounded wait: an encoder that died leaves the queue full, and the end of a flight
        # must not hang on its video.
        try:
            self._queue.put(_STOP, timeout=timeout_s)
        except queue.Full:
            self.error = self.error or "encoder stopped; the video is incomplete"
            return
        self._thread.join(timeout_s)
