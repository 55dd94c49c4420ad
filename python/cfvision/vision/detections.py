"""What the detector reports: each marker's corners, how they were obtained, and its poses."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cfvision.vision.quads import mean_side

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MarkerPose:
    """One planar pose of the marker in the camera frame (x right, y down, z forward)."""

    rvec: F64
    tvec: F64
    rotation: F64
    reprojection_error_px: float

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.tvec))


@dataclass(frozen=True)
class DetectionQuality:
    """How a detection was obtained and how much to trust it."""

    refined: bool
    refine_reason: str
    edge_rms_px: tuple[float, float, float, float]
    decimation: int
    roi: tuple[int, int, int, int] | None
    """(x0, y0, x1, y1) of the tracking region searched, None for a full-frame search."""
    refine_method: str = "lines"
    """Either "lines" (straight whole edges, undistorted with a calibration) or "curves" (curved
    edges near each corner in the image: a corner beyond or close to the calibration's fold,
    where it cannot be trusted to straighten edges; beyond the fold there is no pose)."""
    ambiguous: bool = False
    """The two IPPE solutions were too close in reprojection error to tell apart by it."""
    error_ratio: float = math.nan
    """Reprojection error of the best IPPE solution over the other's (1 = indistinguishable)."""
    resolved_by: str = "none"
    """How the pose was chosen: "error" (lowest reprojection error), "reference" (nearest the
    previous or predicted rotation) or "none" (no pose)."""


@dataclass(frozen=True)
class Detection:
    """One marker: `corners` (4, 2) float64 image pixels in OpenCV's order (top-left,
    top-right, bottom-right, bottom-left of the marker as printed)."""

    id: int
    corners: F64
    rough_corners: F64
    quality: DetectionQuality
    pose: MarkerPose | None = None
    """The chosen pose (with a calibration)."""
    poses: tuple[MarkerPose, ...] = field(default_factory=tuple)
    """Both IPPE solutions, lowest reprojection error first."""

    @property
    def side_px(self) -> float:
        """Mean side length in pixels."""
        return mean_side(self.corners)
