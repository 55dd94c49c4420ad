"""Type stub of the Rust core `cfvision._cfcore`.

The pure-Python twin `cfvision.core.twin` has exactly these names and signatures; pick one with
`cfvision.core.load_backend("rust" | "python")`. Units: metres, seconds, radians; image points
in pixels unless named `_norm` (normalised, undistorted camera coordinates x/z, y/z).
Arguments, the same rules in both backends (crates/cfcore/src/py/checks.rs and
cfvision/core/twin/checks.py):
- real numbers: int, float, bool or a numpy scalar, never a str, bytes or array; integers: int
  or a numpy integer, never bool or float; booleans: bool or numpy.bool_; arrays: float64
  numpy arrays of the stated shape (lists are not converted). A defaulted argument given as
  None takes its default.
- Errors: `TypeError` for a wrong type or dtype, `ValueError` for a wrong shape, a non-finite
  value, an out-of-range number or degenerate geometry, `MemoryError` if a copy of an input
  cannot be allocated; nothing else (no panic, no abort, no ZeroDivisionError or
  OverflowError). Every message starts with the argument's name ("n_axes: ...").
- Sizes are bounded before anything is allocated: (N, 2) point arrays N <= 2**20
  (homography_dlt: N <= 100000 pairs), PoseKalman n_axes in [1, 64], counts (max_rejections,
  n_max) <= 2**32 - 1, refine_quad images at most 65536 px a side, select_pose at most 65536
  solutions.

Non-finite policy: inputs must be finite (NaN and inf are refused with a ValueError naming the
argument) unless a docstring says inf is allowed (Pid limits, gate_nis, a reprojection error).
Outputs are finite too: when finite inputs overflow (e.g. marker_length_m = 1e308, a Kalman dt
of 1e100, a huge PID gain), both backends refuse the call with a ValueError naming the
argument that drove it there ("...: the pose ... overflows the float64 range") and a stateful
object is left unchanged. The documented NaN readouts (last_nis before an update, FrameOutput
fields without a measurement) and inf (a reprojection error behind the camera, gates with
gating off) are the only non-finite results.
Arrays are float64 unless stated.
"""

from typing import Any, ClassVar, Self, final

import numpy as np
import numpy.typing as npt
from typing_extensions import disjoint_base

from cfvision.core.frame import FrameCoreConfig

_F64 = npt.NDArray[np.float64]
_F32 = npt.NDArray[np.float32]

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

__version__: str
BACKEND: str

# --- geometry ------------------------------------------------------------------------------
def wrap_angle(angle_rad: float) -> float:
    """Wraps a finite angle to [-pi, pi). ValueError for a non-finite angle."""

def matrix_from_rodrigues(rvec: _F64) -> _F64:
    """(3,) rotation vector (axis times angle, rad) -> (3, 3) rotation matrix (as cv2.Rodrigues).
    ValueError if |rvec|^2 overflows (the angle would be inf)."""

def rodrigues_from_matrix(rotation: _F64) -> _F64:
    """(3, 3) rotation matrix -> (3,) rotation vector with angle in [0, pi], accurate near 0 and
    near pi (via the quaternion). ValueError unless max |R^T R - I| and |det R - 1| <= 1e-6."""

def euler_zyx_from_matrix(rotation: _F64) -> tuple[float, float, float]:
    """(3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll): pitch in [-pi/2, pi/2], yaw
    and roll in [-pi, pi) (thesis eq. 3.17, first solution). At gimbal lock (cos(pitch) < 1e-9)
    only roll - yaw (pitch = pi/2) or roll + yaw (pitch = -pi/2) is observable: as in the
    thesis (eqs. 3.18, 3.19) yaw is set to 0 and roll carries the rotation. Same rotation
    check as rodrigues_from_matrix."""

def matrix_from_euler_zyx(yaw_rad: float, pitch_rad: float, roll_rad: float) -> _F64:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (thesis eq. 3.12); finite angles of any size."""

def undistort_points(
    points_px: _F64, camera_matrix: _F64, dist_coeffs: _F64, *, lens_model: str | None = None
) -> _F64:
    """(N, 2) distorted pixels -> (N, 2) normalised undistorted points (x/z, y/z).

    Lens model (the same argument pair everywhere a camera is taken): lens_model "brown5"
    (OpenCV's default, dist_coeffs (5,) = (k1, k2, p1, p2, k3), or (4,) with k3 = 0),
    "rational" (CALIB_RATIONAL_MODEL, (8,) = (k1, k2, p1, p2, k3, k4, k5, k6) in OpenCV's
    distCoeffs order; where its denominator is not positive there is no lens) or "fisheye"
    (cv2.fisheye's equidistant model, (4,) = (k1, k2, k3, k4)); None: the count decides, 4 or
    5 Brown, 8 rational. A wrong count, an unknown name or a non-finite coefficient is a
    ValueError naming dist_coeffs or lens_model.
    camera_matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 and optional skew s
    (u = fx xd + s yd + cx; OpenCV ignores s, so with s = 0 this matches cv2.undistortPoints
    run to convergence). Inverted per point by Newton's method to convergence (residual below
    1e-12 normalised), not a fixed iteration count. A point the model cannot reach, or whose
    only preimage lies beyond the fold of the radial polynomial (for the thesis calibration:
    distorted radius above about 0.89, i.e. ~220 px from the principal point), is a
    ValueError naming the point."""

def distort_points(
    points_norm: _F64, camera_matrix: _F64, dist_coeffs: _F64, *, lens_model: str | None = None
) -> _F64:
    """(N, 2) normalised undistorted points -> (N, 2) distorted pixels (the forward model, as
    cv2.projectPoints or cv2.fisheye.projectPoints for s = 0; lens model as for
    undistort_points). ValueError naming points_norm if a distorted point
    overflows."""

# --- homography and pose -------------------------------------------------------------------
def homography_dlt(src: _F64, dst: _F64) -> _F64:
    """Hartley-normalised DLT (SVD) from N >= 4 point pairs, (N, 2) each -> (3, 3) with
    H[2, 2] = 1, dst ~ H src (algebraic least squares for N > 4); N <= 100000. ValueError for
    coincident or collinear points, a non-unique or singular solution, H[2, 2] = 0, or
    coordinates so large that their centroid or H overflows."""

@final
class PoseSolution:
    """One planar pose of the marker in the camera frame (x right, y down, z forward).
    Immutable; the getters return new float64 arrays."""

    def __new__(
        cls, rvec: _F64, tvec: _F64, rotation: _F64, reprojection_error_px: float
    ) -> PoseSolution:
        """Checks shapes, finiteness, that rotation is a rotation, and the error is >= 0
        (inf allowed); rvec is not checked against rotation."""
    @property
    def rvec(self) -> _F64:
        """Rotation vector of `rotation` (angle in [0, pi])."""
    @property
    def tvec(self) -> _F64:
        """t_cam_marker: the marker centre in the camera frame, metres."""
    @property
    def rotation(self) -> _F64:
        """R_cam_marker, (3, 3)."""
    @property
    def reprojection_error_px(self) -> float:
        """sqrt(mean over the 4 corners of |observed - reprojected|^2), in distorted pixels
        (sqrt(2) times OpenCV's per-coordinate RMS); inf if a corner would lie behind the
        camera."""

def solve_square_pose(
    corners_px: _F64,
    camera_matrix: _F64,
    dist_coeffs: _F64,
    marker_length_m: float,
    *,
    lens_model: str | None = None,
) -> list[PoseSolution]:
    """IPPE (Collins & Bartoli 2014) for a square marker: both solutions, lowest reprojection
    error first. corners_px: (4, 2) distorted pixels in OpenCV's order, matching object points
    (-L/2, L/2, 0), (L/2, L/2, 0), (L/2, -L/2, 0), (-L/2, -L/2, 0). The corners are undistorted
    (see undistort_points), the homography is formed in closed form, the translation of each
    rotation by linear least squares (as OpenCV's IPPE_SQUARE). ValueError for
    marker_length_m <= 0 and for corners that coincide, are collinear or do not form a convex
    quadrilateral (in pixels or after undistortion), and for a pose that overflows (e.g.
    marker_length_m = 1e308: "marker_length_m: the pose ... overflows")."""

def solve_marker_set_pose(
    ids: list[int] | tuple[int, ...] | npt.NDArray[np.integer],
    corners_px: _F64,
    half_lengths: _F64,
    rotations: _F64,
    translations: _F64,
    camera_matrix: _F64,
    dist_coeffs: _F64,
    *,
    lens_model: str | None = None,
) -> tuple[list[PoseSolution], int]:
    """The pose (R_C_T, t_C_T) of the target frame T from N observed markers: ids (N,),
    corners_px (N, 4, 2) distorted pixels in OpenCV's order, and each marker's placement in T
    (half_lengths (N,) in m, rotations (N, 3, 3) R_T_O, translations (N, 3) t_T_O, as
    cfvision.vision.marker_map.MarkerMap.relative_to(target) gives them). Each usable marker's
    two IPPE solutions, mapped into T, are the starts; the one with the lowest reprojection
    error over all corners is refined by Levenberg-Marquardt over all 4N corners (normalised
    undistorted coordinates). With three or more, a marker is dropped (and the rest refitted)
    while the RMS error of the fit of all exceeds max(2 px, 3 x that of the best fit without
    one marker); with two none can be blamed. Returns
    (solutions, markers used): with one usable marker its two IPPE solutions in T, lowest
    error first (for the target at the identity exactly solve_square_pose's), with several
    the one joint fit, its reprojection_error_px the RMS over the used corners. Quads that
    give no pose (degenerate, not undistortable) are skipped; ValueError if none is usable
    (the first one's error), for N = 0, non-finite values, a half length <= 0, a rotation
    that is not one, or an id outside [0, 2**31 - 1]; N <= 4096."""

def pose_from_homography(
    corners_px: _F64,
    camera_matrix: _F64,
    dist_coeffs: _F64,
    marker_length_m: float,
    *,
    lens_model: str | None = None,
) -> PoseSolution:
    """The classic decomposition H = K^-1 H~ = [r1 r2 t] (thesis eq. 3.38) on undistorted
    corners: scale lambda = 2 / (|h1| + |h2|), signed so that t_z > 0 (marker in front),
    r3 = r1 x r2, R the nearest rotation by SVD; for comparison with IPPE. Same checks as
    solve_square_pose (an infinite scale lambda counts as an overflowing pose)."""

def select_pose(
    solutions: list[PoseSolution],
    reference_rotation: _F64 | None = None,
    ratio_threshold: float = 0.6,
) -> tuple[int, bool]:
    """Resolves the planar pose ambiguity: returns (index of the chosen solution, ambiguous).

    ambiguous = err_best / err_second > ratio_threshold (errors too close to trust; equal
    errors count as ratio 1). If ambiguous and reference_rotation (e.g. the previous or
    predicted R_cam_marker) is given, the solution nearest to it in geodesic angle among those
    within the ratio wins; otherwise the lowest error (first on ties). One solution gives
    (0, False). ValueError for an empty list, ratio_threshold outside [0, 1] or a
    reference_rotation that is not a rotation or more than 65536 solutions; TypeError for a
    non-iterable or an element that is not this backend's PoseSolution."""

# --- Kalman filter -------------------------------------------------------------------------
@final
class UpdateResult:
    @property
    def accepted(self) -> bool: ...
    @property
    def forced(self) -> bool:
        """Accepted only because max_rejections consecutive updates had been gated out."""
    @property
    def nis(self) -> float:
        """Normalised innovation squared of the measured subset."""

@final
class PoseKalman:
    """Constant-velocity filter over `n_axes` independent axes; state [p0, v0, p1, v1, ...]
    (the thesis order: yaw, yaw_rate, tx, tx_rate, tz, tz_rate, ty, ty_rate). Every step that
    fails (a bad argument, a singular S, a state that would overflow) leaves the filter as it
    was."""

    def __new__(
        cls,
        n_axes: int,
        accel_noise: list[float],
        meas_noise: list[float],
        angular: list[bool],
        gate_nis: float = 16.0,
        max_rejections: int = 3,
        decay_alpha: float = 0.85,
        n_max: int = 25,
        initial_var: float = 1.0,
    ) -> PoseKalman:
        """n_axes in [1, 64]; accel_noise, meas_noise: lists (or tuples, 1-D arrays) of n_axes
        real numbers, angular of n_axes bools;
        accel_noise: white-noise acceleration variance per axis ((unit/s^2)^2);
        meas_noise: measurement variance per axis; angular: axes whose position wraps to
        [-pi, pi) (innovation too); gate_nis: chi-square gate on the NIS of an update (inf turns
        gating off); decay_alpha: velocity multiplier per prediction without a measurement, for
        at most n_max predictions, after which `coasting` is False and `lost` True."""
    def reset(self, z: _F64 | None = None) -> None:
        """Clears the state and sets P = initial_var * I; with z (n_axes,), positions start at
        z (velocities 0) and the filter is initialized, else it waits for its first update."""
    def predict(self, dt_s: float) -> None:
        """Propagates by dt_s > 0: x = F x, P = F P F' + Q, with F = [[1, dt], [0, 1]] and
        Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis (white-noise acceleration).
        ValueError naming dt_s if the state or covariance would overflow."""
    def update(self, z: _F64, mask: npt.NDArray[np.bool_] | None = None) -> UpdateResult:
        """Measurement of the axes where mask is True (all if None; an all-False mask is a
        ValueError: use mark_missed). z: finite, length n_axes (masked-out entries are
        ignored). Angular axes wrap in the innovation and the state. The NIS of the measured
        subset is gated against the chi-square quantile for its size at the tail probability
        that gate_nis has for all axes (`gates`); a gated-out update changes nothing but
        `rejections`, and after max_rejections in a row the next one is accepted (`forced`).
        The first update of an uninitialized filter is never gated. Joseph-form covariance
        update. A singular innovation covariance S ("z: singular matrix: ...") or an
        innovation or state that would overflow raises ValueError. mask: a list, tuple or
        1-D array of n_axes bools."""
    def mark_missed(self) -> None:
        """Records a frame without a measurement: velocities times decay_alpha for the first
        n_max such frames; after that the filter is lost and its velocities are 0."""
    def predicted_state(self, dt_s: float) -> _F64:
        """The state dt_s >= 0 ahead, without changing the filter (latency compensation).
        ValueError naming dt_s if it would overflow."""
    @property
    def x(self) -> _F64:
        """(2 n_axes,) state [p0, v0, p1, v1, ...] (a copy)."""
    @property
    def P(self) -> _F64:
        """(2 n_axes, 2 n_axes) covariance (a copy)."""
    @property
    def initialized(self) -> bool: ...
    @property
    def lost(self) -> bool:
        """More than n_max consecutive frames without a measurement."""
    @property
    def coasting(self) -> bool:
        """Some frames without a measurement, but not yet lost."""
    @property
    def missed(self) -> int:
        """Consecutive mark_missed calls since the last accepted update."""
    @property
    def rejections(self) -> int:
        """Consecutive gated-out updates."""
    @property
    def last_nis(self) -> float:
        """NIS of the last update (NaN before the first)."""
    @property
    def n_axes(self) -> int: ...
    @property
    def gates(self) -> list[float]:
        """NIS thresholds for 1..n_axes measured axes (Wilson-Hilferty chi-square quantiles)."""

# --- PID -----------------------------------------------------------------------------------
@final
class Pid:
    """PID for the outer loops (thesis 4.8, 5.3). One step at time t, e = r - y,
    dt = t - t_prev:  P = kp (beta r - y);  I = I_prev + ki e dt;
    D = D_prev + dt / (tau + dt) (-kd (y - y_prev) / dt - D_prev);  v = P + I + D + ff;
    u = output limits of (rate limit of (output limits of v)). The integral is kept in output
    units. Gains must be >= 0 (for a reverse-acting plant negate setpoint and measurement)."""

    def __new__(
        cls,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        beta: float = 1.0,
        derivative_tau_s: float = 0.0,
        output_min: float = float("-inf"),
        output_max: float = float("inf"),
        rate_limit: float = float("inf"),
        anti_windup: str = "clamp",
        tracking_time_s: float = 0.0,
    ) -> Pid:
        """beta in [0, 1]: setpoint weight on P (0 = proportional on measurement: with ki = 0
        the loop then cannot hold a non-zero setpoint); derivative on measurement through a
        first-order low-pass of time constant derivative_tau_s (0 = none); anti_windup 'clamp'
        (conditional integration: a step's integration is dropped when the output saturates
        and the error pushes further) or 'back_calculation' (I += (u - v) min(dt / Tt, 1);
        Tt = tracking_time_s, or sqrt(Ti Td), or Ti = kp / ki without D); rate_limit in output
        units per second. ValueError naming the argument for a negative gain, beta outside
        [0, 1], NaN, output_min >= output_max, rate_limit <= 0 or an unknown anti_windup."""
    def step(
        self,
        setpoint: float,
        measurement: float,
        t_s: float,
        feedforward: float = 0.0,
        *,
        integrate: bool = True,
    ) -> float:
        """One update at time t_s (dt from the previous call; the first call after
        construction or reset has no I/D history and no rate limit). feedforward is added to
        the output (thesis eq. 5.2). integrate False: the integrator keeps its value (and
        still adds to the output) this step, a conditional integration whose condition the
        caller knows. Raises ValueError if t_s does not increase or a value is
        not finite, or if the output or the integrator would overflow (huge gains or values,
        a tiny dt; the error names measurement); the controller is then unchanged."""
    def hold(self, measurement: float, t_s: float) -> None:
        """A step with the loop switched off: output 0, integrator frozen; time, measurement
        and derivative filter keep tracking, so the next step is rate-limited from 0."""
    def reset(self) -> None: ...
    @property
    def components(self) -> tuple[float, float, float, float]:
        """(p, i, d, feedforward) contributions of the last output, before saturation."""
    @property
    def last_output(self) -> float: ...
    @property
    def integral(self) -> float:
        """The integrator as it enters the next step (output units)."""
    @property
    def tracking_time_s(self) -> float:
        """Back-calculation tracking time in use (inf without an integrator)."""

# --- quad refinement ----------------------------------------------------------------------
@final
class RefineResult:
    @property
    def corners(self) -> _F64:
        """(4, 2) refined corners in distorted pixels, same order as given; the rough corners
        unchanged when not `ok`."""
    @property
    def ok(self) -> bool: ...
    @property
    def edge_rms_px(self) -> _F64:
        """(4,) RMS distance in pixels of each edge's inlier points from its fitted line (NaN
        for an edge never fitted); edge i runs from corner i to corner i + 1."""
    @property
    def edge_points(self) -> npt.NDArray[np.int64]:
        """(4,) inlier points of each edge's final fit (both arms of a curved edge)."""
    @property
    def method(self) -> str:
        """Either "lines" (straight lines along whole edges, in undistorted coordinates with a lens
        model) or "curves" (a parabola along each edge near each corner, in image pixels: used
        when a rough corner lies beyond the lens model's fold, where nothing can be undistorted,
        or close to it, where the model has squeezed the image to less than half its area)."""
    @property
    def reason(self) -> str:
        """Either "ok" or why the refinement was refused (edge cut by the image border or without
        contrast, edge not straight, corner moved too far...)."""

def refine_quad(
    image: npt.NDArray[np.uint8],
    corners_px: _F64,
    camera_matrix: _F64 | None = None,
    dist_coeffs: _F64 | None = None,
    search_px: float = 2.0,
    curved: bool = False,
    *,
    lens_model: str | None = None,
) -> RefineResult:
    """Sub-pixel corners of a dark-bordered quad on a brighter background from rough corners
    (4, 2) in either winding. image: (H, W) uint8 C-contiguous, borrowed (never copied), the
    GIL released meanwhile. Along each whole edge the profile across the edge is sampled
    (bilinear, pixel centres at integer coordinates) and the edge located (first cycle: the
    derivative's centroid; second: the crossing of the midpoint between the quad's dark level
    and the local bright level), a weighted line is fitted per edge with outliers removed,
    neighbouring lines are intersected; two cycles. With
    camera_matrix (3, 3) and dist_coeffs (and lens_model, as for undistort_points) the lines are
    fitted in undistorted normalised coordinates, where a straight border stays straight; when
    a rough corner lies beyond or close to the model's fold (the determinant of the distortion
    Jacobian below 0.5), each corner comes instead from the two curved
    edges meeting there, fitted as parabolas in the image over up to 24 px and located by the
    profile's integral (method "curves"; beyond the fold the corners have no undistortion,
    so no pose).
    search_px: half-width of the first search across each edge, in [0.5, 16] px (about the
    rough corners' error: decimation factor + 1); image sides at most 65536 px.
    curved=True (no camera_matrix): the corners from curved edges near each corner in the
    image (method "curves"), for a lens that bends the border with no calibration to
    straighten it."""

def sample_quad(image: npt.NDArray[np.uint8], corners_px: _F64, points_uv: _F64) -> _F64 | None:
    """(N,) bilinear grey levels of image (as for refine_quad) at the (N, 2) points of the unit
    square mapped onto the quad corners_px (4, 2), whose corners stand for (0, 0), (1, 0),
    (1, 1), (0, 1): the square-to-quad homography in closed form. None when three corners are
    collinear or a point falls outside the image's pixel centres."""

# --- the simulated camera's renderer (cfvision.sim.camera.surfaces) ---------------------
def trace_room(
    rays: _F32,
    R_W_C: _F64,
    p_W_C: _F64,
    atlas: _F32,
    room: tuple[float, float, float, float, float, float],
    face_rows: tuple[float, float, float, float, float, float],
    out_size: tuple[int, int],
) -> _F32:
    """(height, width) float32 radiance of the room box for an image of out_size (width,
    height), from the camera at p_W_C (finite; clamped into the room) turned by R_W_C (a
    rotation matrix): traced on the grid of
    rays ((h, w, 2) float32 normalised rays, finite), each ray reading the float32 atlas where it
    leaves the box (bilinear, edge texels repeated), then scaled up linearly (OpenCV's
    half-pixel rule). room: (back_x, front_x, half_width, height, wall texel, floor texel)
    in metres; face_rows: atlas rows of the back, front, left, right, floor and ceiling
    textures; out_size at most 2**26 pixels. The atlas's values are not checked (the
    renderer's own texture)."""

def blend_plane(
    image: _F32,
    rays: _F32,
    box_px: tuple[int, int, int, int],
    homography: _F64,
    texture: _F32,
    supersample: int,
    v_max: float | None = None,
) -> None:
    """Composites a plane's premultiplied (radiance * coverage, coverage) float32 texture
    (th, tw, 2) into the float32 image (H, W), in place, over box_px (x0, y0, x1, y1): each
    pixel's texture coordinates are homography (3, 3) of its ray (rays: (H, W, 2) float32,
    finite in the box), none where the ray meets the plane behind the camera or beyond texture
    row v_max; scaled up supersample (1..8) times linearly, read bilinearly at 1/32 texel
    (outside the texture: nothing) and averaged back over each pixel. The texture's values
    are not checked (the renderer's own)."""

def bowed_plane_uv(
    rays: _F32,
    box_px: tuple[int, int, int, int],
    R_O_C: _F64,
    p_O_C: _F64,
    sag_m: float,
    half_width_m: float,
    steps: int,
    homography: _F64,
) -> _F32:
    """Texture coordinates (h, w, 2) float32 where the rays of box_px (x0, y0, x1, y1) of the
    image's rays (H, W, 2) float32 meet a bowed sheet: the marker frame O's plane bowed by
    sag_m (1 - (X / half_width_m)^2) out of its face, the camera at p_O_C (3,) turned by
    R_O_C (3, 3). From the plane's hit the point moves along its ray to the bow's height
    `steps` times (0..64); homography (3, 3) maps O's (X, Y, 1) to texture coordinates. A ray
    along the plane lands beyond float32's range (inf) or reads NaN."""

def quantize_frame(
    radiance: _F32,
    gain: float,
    noise: _F32 | None = None,
    noise_sigma: float | None = 0.0,
) -> npt.NDArray[np.uint8]:
    """(H, W) uint8 frame of the float32 radiance (H, W): radiance * gain + noise_sigma * noise
    (float32 (H, W) standard normal draws, or None) + 0.5, clamped to 0..255 and truncated, in
    float32 (NaN gives 0). The radiance's and noise's values are not checked."""

# --- the per-frame core -------------------------------------------------------------------
@final
class FrameOutput:
    """The result of one FrameCore.process call. Velocities are the command to send now."""

    @property
    def has_measurement(self) -> bool:
        """Corners were given and a pose was solved from them."""
    @property
    def accepted(self) -> bool:
        """The measurement entered the filter (or started it)."""
    @property
    def forced(self) -> bool:
        """Accepted only after max_rejections consecutive gate rejections."""
    @property
    def nis(self) -> float:
        """NIS of the update; NaN without one or when the measurement started the filter."""
    @property
    def ambiguous(self) -> bool:
        """The IPPE solutions' errors were too close; the one nearest the prediction won."""
    @property
    def reprojection_error_px(self) -> float:
        """Of the chosen solution; NaN without a measurement."""
    @property
    def markers_used(self) -> int:
        """How many markers the measurement rests on (0 without one; process: 0 or 1)."""
    @property
    def measured(self) -> _F64:
        """(4,) relative pose of this frame: yaw_rel_rad, lateral_m, forward_m, up_m
        (docs/frames.md); NaN without a measurement."""
    @property
    def state(self) -> _F64:
        """(8,) filtered state predicted to t_now: [yaw_rel, yaw_rate, lateral, lateral_rate,
        forward, forward_rate, up, up_rate]; NaN before the filter has started."""
    @property
    def vx_marker_mps(self) -> float:
        """Velocity command along x of the marker frame M (after the speed clamp)."""
    @property
    def vy_marker_mps(self) -> float: ...
    @property
    def vx_body_mps(self) -> float:
        """Velocity command, body x (forward)."""
    @property
    def vy_body_mps(self) -> float:
        """Velocity command, body y (left)."""
    @property
    def yaw_rate_rad_s(self) -> float:
        """Yaw-rate command (positive increases yaw_rel)."""
    @property
    def pid(self) -> _F64:
        """(3, 4): rows yaw, lateral, forward; columns p, i, d, feedforward."""
    @property
    def lost(self) -> bool:
        """No estimate to servo on (never started, or more than n_max frames without the
        marker); the commands are then 0 and the loops are reset."""
    @property
    def pose_error(self) -> str:
        """Why the given corners gave no pose (degenerate quad, ...); empty otherwise."""

@final
class FrameCore:
    """One call per frame: corners -> pose (ambiguity resolved against the filter) ->
    Kalman -> PID setpoints. Build it with cfvision.core.frame.make_frame_core, where the
    configuration and its defaults are documented (FrameCoreConfig)."""

    def __new__(
        cls,
        config: FrameCoreConfig,
        *,
        camera_matrix: _F64,
        dist_coeffs: _F64,
        marker_length_m: float,
        lens_model: str | None = None,
    ) -> FrameCore:
        """config: the settings, read by attribute name (any object with FrameCoreConfig's
        attributes will do; each is checked again, and an error names the attribute). The
        loops' outputs are limited to +-max_yaw_rate_rad_s and +-max_speed_mps, their rates
        to max_yaw_accel_rad_s2 and max_accel_mps2 (inf = none). The lens: dist_coeffs and
        lens_model as for undistort_points."""
    def process(
        self,
        corners_px: _F64 | None,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool = True,
        *,
        servo: bool = True,
    ) -> FrameOutput:
        """One frame: corners_px (4, 2) distorted pixels in OpenCV's order, or None when the
        marker was not seen. The filter is predicted to t_capture_s and updated (or the frame
        marked missed; on first sight or after being lost it restarts from the measurement);
        the IPPE solution nearest the pose a level body at the predicted yaw would see is
        used when ambiguous. The loops act on the state predicted to t_now_s (video latency
        compensation): yaw to 0, lateral to 0, forward to standoff_m (output 0, integrator
        held while enable_forward is False; with servo False every loop outputs 0 with its
        integrator held and only the estimate is updated, so that a caller not acting on the
        commands does not wind the integrators up); the velocity in M is clamped to
        max_speed_mps in norm and turned into body vx, vy. ValueError if t_capture_s or
        t_now_s does not increase, or t_now_s < t_capture_s, or if a step of the filter or
        the loops would overflow (e.g. times of 1e308; the error names t_capture_s,
        corners_px or t_now_s); nothing changes then. Corners that give no pose (including a
        pose that overflows) count as a frame without a measurement (see pose_error)."""
    def process_markers(
        self,
        ids: list[int] | tuple[int, ...] | npt.NDArray[np.integer],
        corners_px: _F64,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool = True,
        *,
        servo: bool = True,
    ) -> FrameOutput:
        """One frame from every marker seen: ids (N,) and corners_px (N, 4, 2) (N = 0 is a
        frame without a measurement). Ids not in the map (set_marker_map) are ignored; the
        others give one pose of the target frame (solve_marker_set_pose). When it rests on a
        single marker the planar ambiguity is resolved against the filter as in process;
        everything after the pose is process's (process is the case of the target alone).
        ValueError for an id given twice, a count of quads other than of ids, and process's
        errors (nothing changes then); see markers_used."""
    def set_marker_map(
        self,
        ids: list[int] | tuple[int, ...] | npt.NDArray[np.integer],
        half_lengths: _F64,
        rotations: _F64,
        translations: _F64,
    ) -> None:
        """The markers process_markers localises against, placed in the target frame T:
        ids (N,), half_lengths (N,) m, rotations (N, 3, 3) R_T_O, translations (N, 3) t_T_O
        (MarkerMap.relative_to(target)). Replaces the previous map (initially empty).
        ValueError for a repeated id, a half length <= 0, a rotation that is not one or a
        non-finite value; the map is then unchanged."""
    def set_standoff(self, standoff_m: float) -> None:
        """The forward loop's setpoint from the next frame on (the configuration's standoff_m
        until set): a caller that holds farther off a marker on the move. ValueError unless
        positive and finite (nothing changes then)."""
    @property
    def standoff_m(self) -> float:
        """The forward setpoint in use (the configuration's until set_standoff)."""
    @property
    def marker_ids(self) -> list[int]:
        """The map's ids, in the order set_marker_map was given them."""
    def reset(self) -> None:
        """Forgets the filter, the loops and the time history (not the marker map)."""
    @property
    def config(self) -> FrameCoreConfig:
        """The configuration it was built from (the same object)."""

# --- the simulator's vehicle --------------------------------------------------------------
_Bounds = tuple[float, float, float, float, float, float]
_Box = tuple[_Bounds, tuple[float, float, float, float] | None]

@disjoint_base
class VehicleCore:
    """The simulated vehicle's state and physics step (crates/cfcore/src/vehicle.rs), the
    base class of `cfvision.sim.physics.vehicle.Vehicle`, which configures it; the twin's
    is the same step in Python, to the bit. Its arguments come from that class, not from
    users: `_configure` checks the parameters and the step, the rest is taken as given.
    A vehicle at rest at the origin until configured (the constructor's arguments are the
    subclass's, ignored here)."""

    MAX_DRAWS_PER_STEP: ClassVar[int]
    """Normal draws one step may take: `_step` refuses with fewer left."""
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float
    yaw_rate: float
    _yaw_acc: float
    on_ground: bool
    crashed: bool
    t_s: float
    _ax_c: float
    _ay_c: float
    _vi_bx: float
    _vi_by: float
    thrust_n: float
    motor_command: float
    _az_c: float
    _z_integral: float
    _gyro_bias: float
    _flow_bias_x: float
    _flow_bias_y: float
    _flow_nx: float
    _flow_ny: float
    _range_timer: float
    range_m: float
    roll: float
    pitch: float
    roll_rate: float
    pitch_rate: float
    _f_last: tuple[float, float, float]
    _flow_drift: tuple[float, float]
    specific_force_body: tuple[float, float, float]
    def __new__(cls, *_args: Any, **_kwargs: Any) -> Self: ...
    @property
    def dt_s(self) -> float:
        """The step (s), as configured."""
    @property
    def _noise_left(self) -> int:
        """Standard normal draws pushed and not taken yet."""
    def _configure(
        self,
        params: dict[str, float],
        dt_s: float,
        velocity_delay_steps: int,
        yaw_delay_steps: int,
    ) -> None:
        """The vehicle's parameters (`sim.physics.vehicle.core_params`: every key required),
        the step (s, positive) and the transport delays in whole steps."""
    def _set_geometry(
        self,
        room: tuple[float, float, float, float],
        obstacles: list[_Box],
        surfaces: list[_Box],
    ) -> None:
        """What it can touch: the room (back_x, front_x, half_width, height) and boxes
        ((x_min, x_max, y_min, y_max, z_min, z_max), a moved stand's placement (dx, dy, dz,
        dyaw_deg) or None)."""
    def _push_noise(self, values: list[float]) -> None:
        """Standard normal draws for the steps to come, in order."""
    def _draw(self) -> float:
        """The next draw; RuntimeError when none is left."""
    def _step(
        self,
        estimate: Any,
        setpoint: Any,
        motors_allowed: bool,
        t_s: float,
        wind_mps: tuple[float, float, float],
        voltage_v: float,
    ) -> tuple[
        float,
        tuple[float, float, float, float, float, float] | None,
        tuple[str, int, float] | None,
    ]:
        """One step ending at `t_s` under `setpoint` (a `Setpoint`), the controllers acting
        on `estimate` (an `OnboardEstimate`, updated in place); `voltage_v`: the battery's
        terminal voltage. (power drawn W, touchdown (t, x, y, z, vertical and horizontal
        speed) or None, crash ("wall" | "ceiling" | "obstacle" with its index | "ground" with
        its speed) or None). RuntimeError before `_configure` or with fewer than 5 draws
        left (a step takes at most 5)."""
    def height_above_ground_m(self) -> float:
        """Height of the body above the surface below it (m)."""
