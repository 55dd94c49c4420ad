"""What the runner needs from vision and the per-frame core, as two small Protocols.

`Detector.locate(gray)` finds the target marker's corners (and, with a marker map, the other
mapped markers'); `Core.process(...)` turns corners (or none) into the filtered relative pose
at the send time and the velocity command. The runner depends only on these;
`cfvision.mission.build` adapts the real detector and FrameCore (Rust or Python backend) to
them, and tests substitute fakes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from cfvision.mission.states import Estimate

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Sighting:
    """The target marker in one frame: (4, 2) corners in distorted pixels, OpenCV's order;
    None when only other mapped markers were seen."""

    corners_px: F64 | None
    quality: float = math.nan
    candidates: int = 1
    """Markers of the target id in the frame (the one flown to is `centre_px`)."""
    centre_px: tuple[float, float] | None = None
    others: tuple[tuple[int, F64], ...] = ()
    """The other markers of the map in the frame: (id, (4, 2) corners)."""


class Detector(Protocol):
    def locate(self, gray: U8) -> Sighting | None: ...


@dataclass(frozen=True)
class Measured:
    """The relative pose measured from one frame (docs/frames.md), before filtering."""

    yaw_rel_rad: float
    lateral_m: float
    forward_m: float
    up_m: float


@dataclass(frozen=True)
class CoreResult:
    measured: Measured | None
    estimate: Estimate | None  # None while the filter has never been initialised
    up_mps: float = 0.0
    nis: float = math.nan
    accepted: bool = False
    lost: bool = True
    ambiguous: bool = False  # the two planar pose solutions were too close to tell apart
    reprojection_px: float = math.nan
    markers_used: int = 0  # how many markers the measurement rests on
    # (p, i, d) of the yaw, lateral and forward loops
    pid: dict[str, tuple[float, float, float]] = field(default_factory=dict)


class Core(Protocol):
    def process(
        self,
        corners_px: F64 | None,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool,
        others: Sequence[tuple[int, F64]] = (),
        *,
        servo: bool = True,
        standoff_m: float | None = None,
    ) -> CoreResult:
        """One frame: `corners_px` None when the marker was not seen; `others` the other
        mapped markers seen (id, corners); `servo` False holds every loop (the estimate
        alone); `standoff_m` the forward setpoint (None: the configured one). The estimate
        is predicted to `t_now_s` (the moment the setpoint goes out)."""
        ...
