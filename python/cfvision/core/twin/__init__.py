"""The pure-Python/numpy twin of the Rust core: same names, same answers (see _cfcore.pyi)."""

BACKEND = "python"
__version__ = "0.1.0"

# --- Kalman filter, PID, per-frame core (twin/kalman.py, pid.py, frame.py) ---
from cfvision.core.twin.frame import FrameCore as FrameCore  # noqa: E402
from cfvision.core.twin.frame import FrameOutput as FrameOutput  # noqa: E402
from cfvision.core.twin.kalman import PoseKalman as PoseKalman  # noqa: E402
from cfvision.core.twin.kalman import UpdateResult as UpdateResult  # noqa: E402
from cfvision.core.twin.pid import Pid as Pid  # noqa: E402

# --- quad refinement (twin/refine.py) ---
from cfvision.core.twin.refine import RefineResult, refine_quad  # noqa: E402

# --- geometry, homography and pose (twin/geometry.py, twin/pose.py) ---
# isort: split
from cfvision.core.twin.geometry import distort_points as distort_points  # noqa: E402
from cfvision.core.twin.geometry import euler_zyx_from_matrix as euler_zyx_from_matrix  # noqa: E402
from cfvision.core.twin.geometry import matrix_from_euler_zyx as matrix_from_euler_zyx  # noqa: E402
from cfvision.core.twin.geometry import matrix_from_rodrigues as matrix_from_rodrigues  # noqa: E402
from cfvision.core.twin.geometry import rodrigues_from_matrix as rodrigues_from_matrix  # noqa: E402
from cfvision.core.twin.geometry import undistort_points as undistort_points  # noqa: E402
from cfvision.core.twin.geometry import wrap_angle as wrap_angle  # noqa: E402
from cfvision.core.twin.pose import PoseSolution as PoseSolution  # noqa: E402
from cfvision.core.twin.pose import homography_dlt as homography_dlt  # noqa: E402
from cfvision.core.twin.pose import pose_from_homography as pose_from_homography  # noqa: E402
from cfvision.core.twin.pose import select_pose as select_pose  # noqa: E402
from cfvision.core.twin.pose import solve_square_pose as solve_square_pose  # noqa: E402
