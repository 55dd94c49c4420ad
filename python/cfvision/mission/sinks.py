"""Where the runner hands what each tick did: a log row, and a camera frame with what to draw.

The runner knows only these shapes; the flight log (`flightlog.writer.FlightLogWriter`, a
`TickSink`; `VideoRecorder`, a `FrameSink`) and the live view (`view.live.ViewSink`, both)
implement them, and the layer that wires a flight plugs them in, joined when there are
several. Neither call may block the loop: a sink queues and writes on its own thread.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt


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


class TickSink(Protocol):
    """Takes one row per tick (the columns of `flightlog.writer.COLUMNS`)."""

    def write(self, row: Mapping[str, Any]) -> None: ...


class FrameSink(Protocol):
    """Takes a camera frame and what to draw on it; skips it rather than wait."""

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None: ...


class TickSinks:
    """Several tick sinks as one (the flight log and a live view), each handed every row."""

    def __init__(self, *sinks: TickSink) -> None:
        self.sinks = sinks

    def write(self, row: Mapping[str, Any]) -> None:
        for sink in self.sinks:
            sink.write(row)


class FrameSinks:
    """Several frame sinks as one (the video recorder and a live view)."""

    def __init__(self, *sinks: FrameSink) -> None:
        self.sinks = sinks

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        for sink in self.sinks:
            sink.submit(image, overlay)


def joined_ticks(*sinks: TickSink | None) -> TickSink | None:
    """The sinks given (None left out) as one; None if there are none."""
    present = [s for s in sinks if s is not None]
    return None if not present else present[0] if len(present) == 1 else TickSinks(*present)


def joined_frames(*sinks: FrameSink | None) -> FrameSink | None:
    """The sinks given (None left out) as one; None if there are none."""
    present = [s for s in sinks if s is not None]
    return None if not present else present[0] if len(present) == 1 else FrameSinks(*present)
