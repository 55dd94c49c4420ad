"""The view of a flight as it flies: a `TickSink` and `FrameSink` (`mission.sinks`) that the
runner hands each row and frame to, like the flight log.

A `mission.sinks.QueuedSink`: the control thread only queues, a worker thread logs to Rerun.
When the worker falls behind, the oldest item waiting is dropped (counted) rather than the
loop waiting or the queue growing: the view shows the newest, and a setpoint is never late.
A lockstep flight (`block`) waits for a worker that is working instead, so that its view holds
every row whatever the machine's load, and drops only past a stalled one.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.mission.config import MissionConfig
from cfvision.mission.sinks import Overlay, QueuedSink
from cfvision.view.recording import ViewRecording, open_recording
from cfvision.view.scene import FlightScene
from cfvision.vision.calibration import CameraCalibration

# Items waiting for the worker: about two seconds of a 30 Hz flight's rows and frames.
MAX_QUEUE = 128
CLOSE_TIMEOUT_S = 10.0


class ViewSink(QueuedSink):
    """Takes rows (`write`) and frames (`submit`) from the control loop; never blocks it
    unless asked to (`block`, see `QueuedSink`)."""

    def __init__(
        self,
        recording: ViewRecording,
        scene: FlightScene,
        max_queue: int = MAX_QUEUE,
        *,
        block: bool = False,
    ) -> None:
        self.recording = recording
        self.scene = scene
        super().__init__("cfvision-view", max_queue=max_queue, block=block)

    # --- the worker -----------------------------------------------------------------------
    def _row(self, row: Mapping[str, Any]) -> None:
        self.scene.tick(row)

    def _frame(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        self.scene.frame(overlay.t_s, image, overlay.corners_px)

    def _finish(self) -> None:
        self.scene.end()

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Logs what is queued, then closes the recording; a worker that hangs is left."""
        first = not self._closing
        done = super().close(timeout_s)
        if first:
            self.recording.close()
        return done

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
    block: bool = False,
) -> ViewSink:
    """A view of the flight `config` flies, served and/or saved (see `open_recording`);
    `block` for a lockstep flight (see `ViewSink`)."""
    recording = open_recording(name, serve=serve, save=save)
    scene = FlightScene(
        recording.stream,
        calibration=calibration,
        marker_id=config.marker.id,
        marker_length_m=config.marker.length_m,
        standoff_m=config.approach.standoff_m,
    )
    return ViewSink(recording, scene, block=block)
