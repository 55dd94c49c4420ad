"""The pure-Python/numpy twin of the Rust core: same names, same answers (see _cfcore.pyi)."""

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
from cfvision.core.twin.pid import Pid
from cfvision.core.twin.pose import (
    PoseSolution,
    homography_dlt,
    pose_from_homography,
    select_pose,
    solve_square_pose,
)
from cfvision.core.twin.refine import RefineResult, refine_quad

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
    "__version__",
    "distort_points",
    "euler_zyx_from_matrix",
    "homography_dlt",
    "matrix_from_euler_zyx",
    "matrix_from_rodrigues",
    "pose_from_homography",
    "refine_quad",
    "rodrigues_from_matrix",
    "select_pose",
    "solve_square_pose",
    "undistort_points",
    "wrap_angle",
]
