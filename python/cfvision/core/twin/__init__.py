"""The pure-Python/numpy twin of the Rust core: same names, same answers (see _cfcore.pyi)."""

import numpy as np
import numpy.typing as npt

from cfvision.core.twin import checks as _checks
from cfvision.core.twin import refine as _refine
from cfvision.core.twin.frame import FrameCore, FrameOutput
from cfvision.core.twin.geometry import (
    distort_points,
    euler_zyx_from_matrix,
    matrix_from_euler_zyx,
    matrix_from_rodrigues,
    rodrigues_from_matrix,
    undistort_points,
    wrap_angle,
)
from cfvision.core.twin.kalman import PoseKalman, UpdateResult
from cfvision.core.twin.marker_set import solve_marker_set_pose
from cfvision.core.twin.pid import Pid
from cfvision.core.twin.pose import (
    F64,
    PoseSolution,
    homography_dlt,
    pose_from_homography,
    select_pose,
    solve_square_pose,
)
from cfvision.core.twin.refine import RefineResult
from cfvision.core.twin.refine.sampling import sample_quad
from cfvision.core.twin.render import blend_plane, bowed_plane_uv, quantize_frame, trace_room
from cfvision.core.twin.vehicle import VehicleCore


def refine_quad(
    image: npt.NDArray[np.uint8],
    corners_px: F64,
    camera_matrix: F64 | None = None,
    dist_coeffs: F64 | None = None,
    search_px: float | None = 2.0,
    curved: bool | None = False,
    *,
    lens_model: str | None = None,
) -> RefineResult:
    """Sub-pixel corners of a dark-bordered quad from rough corners (see `_cfcore.pyi`).

    The argument checks of the Rust binding (py/vision.rs) come first, then the twin's
    refinement."""
    if isinstance(image, np.ndarray):
        side = max(image.shape, default=0)
        if image.dtype == np.uint8 and image.ndim == 2 and side > _checks.MAX_IMAGE_SIDE:
            raise ValueError(
                f"image: a side of {side} px is above the limit of {_checks.MAX_IMAGE_SIDE} px"
            )
    _checks.f64_array("corners_px", corners_px, (4, 2))
    return _refine.refine_quad(
        image,
        corners_px,
        camera_matrix,
        dist_coeffs,
        _checks.or_default("search_px", search_px, 2.0, _checks.positive),
        _checks.or_default("curved", curved, False, _checks.boolean),
        lens_model,
    )


BACKEND = "python"
__version__ = "0.1.0"

__all__ = [
    "BACKEND",
    "FrameCore",
    "FrameOutput",
    "Pid",
    "PoseKalman",
    "PoseSolution",
    "RefineResult",
    "UpdateResult",
    "VehicleCore",
    "__version__",
    "blend_plane",
    "bowed_plane_uv",
    "distort_points",
    "euler_zyx_from_matrix",
    "homography_dlt",
    "matrix_from_euler_zyx",
    "matrix_from_rodrigues",
    "pose_from_homography",
    "quantize_frame",
    "refine_quad",
    "rodrigues_from_matrix",
    "sample_quad",
    "select_pose",
    "solve_marker_set_pose",
    "solve_square_pose",
    "trace_room",
    "undistort_points",
    "wrap_angle",
]
