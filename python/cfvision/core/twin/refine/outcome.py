"""Twin of refine/mod.rs's outcome: the result class and the limits every refinement checks."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

PASSES = 2


LATER_SEARCH_PX = 1.5


MIN_SEARCH_PX = 0.5


MAX_SEARCH_PX = 16.0


SHIFT_SLACK_PX = 1.0


MIN_SIDE_PX = 6.0


MIN_STRAIGHTENING_DET = 0.5


class RefineResult:
    """The outcome of `refine_quad` (same properties as the Rust class)."""

    __slots__ = ("_corners", "_edge_points", "_edge_rms_px", "_method", "_ok", "_reason")

    def __init__(
        self,
        corners: F64,
        ok: bool,
        edge_rms_px: F64,
        edge_points: npt.NDArray[np.int64],
        reason: str,
        method: str = "lines",
    ) -> None:
        self._corners = corners
        self._ok = ok
        self._edge_rms_px = edge_rms_px
        self._edge_points = edge_points
        self._reason = reason
        self._method = method

    @property
    def corners(self) -> F64:
        return self._corners.copy()

    @property
    def ok(self) -> bool:
        return self._ok

    @property
    def edge_rms_px(self) -> F64:
        return self._edge_rms_px.copy()

    @property
    def edge_points(self) -> npt.NDArray[np.int64]:
        return self._edge_points.copy()

    @property
    def method(self) -> str:
        return self._method

    @property
    def reason(self) -> str:
        return self._reason

    def __repr__(self) -> str:
        return (
            f"RefineResult(ok={str(self._ok).lower()}, method={self._method!r}, "
            f"reason={self._reason!r}, "
            f"edge_rms_px={self._edge_rms_px.tolist()})"
        )
