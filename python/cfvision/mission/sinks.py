"""Where the runner hands what each tick did: a log row, and a camera frame with what to draw.

The runner knows only these shapes; the flight log (`flightlog.writer.FlightLogWriter`, a
`TickSink`; `VideoRecorder`, a `FrameSink`) implements them, and the layer that wires a flight
plugs them in. Neither call may block the loop: a sink queues and writes on its own thread.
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
