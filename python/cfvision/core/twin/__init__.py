"""The pure-Python/numpy twin of the Rust core: same names, same answers (see _cfcore.pyi)."""

BACKEND = "python"
__version__ = "0.1.0"

# --- quad refinement (twin/refine.py) ---
from cfvision.core.twin.refine import RefineResult, refine_quad  # noqa: E402

# --- Kalman filter, PID, per-frame core (twin/kalman.py, pid.py, frame.py) ---
from cfvision.core.twin.kalman import PoseKalman as PoseKalman  # noqa: E402
from cfvision.core.twin.kalman import UpdateResult as UpdateResult  # noqa: E402
