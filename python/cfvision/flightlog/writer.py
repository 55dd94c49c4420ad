"""The flight log: one CSV row per tick, a summary JSON, and an optional annotated video.

The control thread only hands a row (a dict) to a queue; a background thread writes and
flushes it, so neither disk nor formatting ever delays a setpoint, and a crash of the mission
leaves every row up to the last tick on disk. The video is drawn and encoded on its own
thread too; when it falls behind, frames are skipped (counted) rather than queued without
bound.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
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

from cfvision.mission.sinks import Overlay as Overlay  # the runner's record of a frame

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
    "nis", "accepted", "lost", "ambiguous", "reprojection_px", "markers_used",
    # PID terms and the setpoint sent
    "pid_yaw_p", "pid_yaw_i", "pid_yaw_d",
    "pid_lateral_p", "pid_lateral_i", "pid_lateral_d",
    "pid_forward_p", "pid_forward_i", "pid_forward_d",
    "forward_enabled",
    "cmd_vx_body_mps", "cmd_vy_body_mps", "cmd_yaw_rate_deg_s", "cmd_z_m",
    # telemetry
    "battery_v", "roll_deg", "pitch_deg", "yaw_deg", "odo_x_m", "odo_y_m", "odo_z_m",
    "telemetry_age_s",
    # the velocity offset the integral terms command (M frame: forward, lateral), the
    # estimate of a steady push (wind) it holds against, with the opposite sign
    "wind_comp_vx_M_mps", "wind_comp_vy_M_mps",
    # `cfvision fly --cycles`: the mission cycle, and the power monitor's pm.state
    "cycle", "pm_state",
    # the marker's own motion, fitted from its track on the odometry (odometry frame)
    "marker_vx_O_mps", "marker_vy_O_mps", "marker_yaw_rate_deg_s",
    # the flow deck's drift as the mission estimates it: a still marker's apparent motion
    # (odometry frame; empty while the marker moves or its motion is unknown)
    "drift_vx_O_mps", "drift_vy_O_mps",
    # a route's leg (0, 1, ...) and the marker it flies to; empty without a route
    "leg", "leg_marker",
)  # fmt: skip

_STOP = object()


class LogDirError(ValueError):
    """The flight log folder cannot be used; the message names it and why."""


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


def prepare_log_dir(path: str | Path | None, root: str | Path = "flights") -> tuple[Path, bool]:
    """(folder, created): the flight's log folder, checked before anything flies.

    None makes a new timestamped folder under `root`. A given folder is made if missing
    (with its parents) or used if it exists and is empty; one that holds anything is refused
    (an earlier flight's log is never overwritten), and so is a path that is a file, lies under
    a file, or cannot be written. `created` says whether the folder is new (for clean-up when
    the flight never starts)."""
    try:
        if path is None:
            folder = new_log_dir(root)
            created = True
        else:
            folder = Path(path)
            created = not folder.exists()
            if created:
                folder.mkdir(parents=True)
            elif not folder.is_dir():
                raise LogDirError(f"--log-dir: {str(folder)!r} is not a folder")
            elif any(folder.iterdir()):
                raise LogDirError(
                    f"--log-dir: {str(folder)!r} is not empty (it may hold an earlier flight);"
                    " give a new or empty folder"
                )
        if not os.access(folder, os.W_OK | os.X_OK):
            raise LogDirError(f"--log-dir: cannot write to {str(folder)!r}")
    except LogDirError:
        raise
    except OSError as exc:
        where = exc.filename if exc.filename is not None else path
        raise LogDirError(
            f"--log-dir: cannot create {str(where)!r}: {exc.strerror or exc}"
        ) from exc
    return folder, created


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


@dataclass(frozen=True)
class LogStatus:
    """What reached flight.csv: `complete` is False once anything was lost."""

    complete: bool
    rows: int  # whole rows on disk, the header not counted
    rows_lost: int  # rows handed to the writer that are not on disk
    error: str  # the first error, "" if none

    def as_dict(self) -> dict[str, Any]:
        return {
            "complete": self.complete,
            "rows": self.rows,
            "rows_lost": self.rows_lost,
            "error": self.error or None,
        }


class FlightLogWriter:
    """Writes rows with the columns above into `log_dir/flight.csv` from a background thread.

    Each row is formatted in full, then written, unbuffered, so flight.csv only ever ends
    after a whole row: a write that fails part-way (a full disk, a file size limit) is cut
    back to the last whole row, and from then on rows are counted as lost rather than
    written. No error on that path reaches the control loop or `close`; `status()` says what
    happened."""

    def __init__(self, log_dir: str | Path, columns: Sequence[str] = COLUMNS) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self._known = frozenset(self.columns)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._buf = io.StringIO()
        self._csv = csv.writer(self._buf)
        # Raw (unbuffered) binary: every write goes to the OS at once and its byte count is
        # known, so a failed write can be cut back exactly to the last whole row.
        self._file: Any = open(self.log_dir / CSV_NAME, "wb", buffering=0)  # noqa: SIM115
        self._size = 0  # bytes of whole lines on disk
        self.rows_written = 0
        self.rows_lost = 0
        self.error = ""
        self._broken = False
        try:
            self._append([self._format(self.columns)])
        except BaseException:
            self._file.close()
            raise
        if self._broken:  # the header itself did not fit: nothing can be logged here
            self._file.close()
            raise OSError(self.error)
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

    def _format(self, cells: Sequence[str]) -> bytes:
        self._buf.seek(0)
        self._buf.truncate()
        self._csv.writerow(cells)
        return self._buf.getvalue().encode("utf-8")

    def _fail(self, what: str, exc: BaseException) -> None:
        self.error = self.error or f"{what}: {type(exc).__name__}: {exc}"

    def _append(self, lines: list[bytes]) -> int:
        """Writes whole lines; returns how many are on disk. On a failed write the file is
        cut back to the last whole line and the writer stops writing."""
        if self._broken:
            return 0
        data = memoryview(b"".join(lines))
        done = 0
        try:
            while done < len(data):
                n = self._file.write(data[done:])
                if not n:  # a raw write that writes nothing would loop for ever
                    raise OSError(errno.EIO, "write wrote nothing")
                done += n
            self._size += done
            return len(lines)
        except Exception as exc:
            whole, kept = 0, 0
            for line in lines:
                if kept + len(line) > done:
                    break
                kept += len(line)
                whole += 1
            self._broken = True
            self._fail(f"{CSV_NAME} write", exc)
            try:
                self._file.truncate(self._size + kept)
                self._file.seek(self._size + kept)
            except Exception as exc2:  # the file may now end mid-row; say so
                self._fail(f"{CSV_NAME} truncate", exc2)
            self._size += kept
            return whole

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            batch = [item]
            # Drain what is waiting and write it in one go.
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            stop = False
            lines: list[bytes] = []
            for row in batch:
                if row is _STOP:
                    stop = True
                    continue
                if self._broken:
                    self.rows_lost += 1
                    continue
                try:
                    lines.append(self._format([_cell(row.get(c)) for c in self.columns]))
                except Exception as exc:  # a row that cannot be formatted is lost, not the log
                    self.rows_lost += 1
                    self._fail("row", exc)
            if lines:
                whole = self._append(lines)
                # Counted once on disk: rows_written is what a crash now would leave.
                self.rows_written += whole
                self.rows_lost += len(lines) - whole
            if stop:
                return

    def status(self) -> LogStatus:
        return LogStatus(not self.error, self.rows_written, self.rows_lost, self.error)

    def close(self, timeout_s: float = 5.0) -> None:
        """Writes out everything queued and closes the file; safe to call twice, never
        raises (a failure is in `status()`)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
        if self._thread.is_alive():  # a write hangs (a dead network drive): leave it
            self.error = self.error or f"{CSV_NAME}: writer still busy after {timeout_s:g} s"
            return
        try:
            self._file.close()
        except Exception as exc:
            self._fail(f"{CSV_NAME} close", exc)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_summary(log_dir: str | Path, summary: Mapping[str, Any]) -> Path:
    """Writes summary.json atomically (a reader never sees half a file); on an OSError
    (a full disk) nothing is left behind and the error is raised."""
    path = Path(log_dir) / SUMMARY_NAME
    tmp = path.with_suffix(".json.tmp")
    text = json.dumps(summary, indent=2, default=_json_default) + "\n"
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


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
