"""The view of a flight as it flies: a `TickSink` and `FrameSink` (`mission.sinks`) that the
runner hands each row and frame to, like the flight log.

The control thread only appends to a bounded queue; a worker thread logs to Rerun. When the
worker falls behind, the oldest item waiting is dropped (counted) rather than the loop
waiting or the queue growing: the view shows the newest, and a setpoint is never late for it.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.mission.config import MissionConfig
from cfvision.mission.sinks import Overlay
from cfvision.view.recording import ViewRecording, open_recording
from cfvision.view.scene import FlightScene
from cfvision.vision.calibration import CameraCalibration

# Items waiting for the worker: about two seconds of a 30 Hz flight's rows and frames.
MAX_QUEUE = 128
CLOSE_TIMEOUT_S = 10.0


class ViewSink:
    """Takes rows (`write`) and frames (`submit`) from the control loop; never blocks it."""

    def __init__(
        self, recording: ViewRecording, scene: FlightScene, max_queue: int = MAX_QUEUE
    ) -> None:
        self.recording = recording
        self.scene = scene
        self._items: deque[tuple[str, Any, Any]] = deque()
        self._max = max_queue
        self._cond = threading.Condition()
        self._closing = False
        self.queued = 0
        self.dropped = 0
        self.error = ""
        self._thread = threading.Thread(target=self._run, name="cfvision-view", daemon=True)
        self._thread.start()

    # --- the control thread ---------------------------------------------------------------
    def write(self, row: Mapping[str, Any]) -> None:
        self._put(("row", row, None))

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        self._put(("frame", image, overlay))

    def _put(self, item: tuple[str, Any, Any]) -> None:
        with self._cond:
            if self._closing:
                return
            if len(self._items) >= self._max:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self.queued += 1
            self._cond.notify()

    # --- the worker -----------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._closing:
                    self._cond.wait()
                if not self._items:
                    return  # closing, and everything queued is logged
                kind, a, b = self._items.popleft()
            try:
                if kind == "row":
                    self.scene.tick(a)
                else:
                    self.scene.frame(b.t_s, a, b.corners_px)
            except Exception as exc:  # the view is not the flight: note it and go on
                self.error = self.error or f"{type(exc).__name__}: {exc}"

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Logs what is queued, then closes the recording; a worker that hangs is left."""
        with self._cond:
            if self._closing:
                return
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.error = self.error or f"view worker still busy after {timeout_s:g} s"
        else:
            try:
                self.scene.end()
            except Exception as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"
        self.recording.close()

    def status(self) -> dict[str, Any]:
        """For the flight's summary: what reached the view and what it dropped."""
        return {
            "uri": self.recording.uri,
            "file": None if self.recording.path is None else str(self.recording.path),
            "queued": self.queued,
            "dropped": self.dropped,
            "rows": self.scene.rows,
            "frames": self.scene.frames,
            "error": self.error or None,
        }


def open_flight_view(
    config: MissionConfig,
    calibration: CameraCalibration | None,
    *,
    serve: bool,
    save: Path | None,
    name: str = "flight",
) -> ViewSink:
    """A view of the flight `config` flies, served and/or saved (see `open_recording`)."""
    recording = open_recording(name, serve=serve, save=save)
    scene = FlightScene(
        recording.stream,
        calibration=calibration,
        marker_id=config.marker.id,
        marker_length_m=config.marker.length_m,
        standoff_m=config.approach.standoff_m,
    )
    return ViewSink(recording, scene)
