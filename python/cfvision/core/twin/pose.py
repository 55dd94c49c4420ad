"""Pure-Python twin of `crates/cfcore/src/homography.rs` and `pose.rs`: the normalised DLT,
IPPE for a square marker (both solutions), the classic H = K^-1 H~ = [r1 r2 t] decomposition
and the choice between the two IPPE solutions.

The IPPE chain is written in the same scalar operations and order as the Rust core, so the
two backends agree to the last bits even near the fronto-parallel pose, where IPPE's square
root amplifies rounding; the DLT and the orthonormalisation use numpy's SVD (LAPACK), which
differs from nalgebra's only at the 1e-15 level on the well-conditioned inputs they see.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cfvision.core.twin import checks
from cfvision.core.twin.geometry import (
    F64,
    CameraModel,
    check_rotation,
    f64_array,
    finite_scalar,
    rotation_angle_between,
    rvec_from_rotation,
)

# Same constants as homography.rs / pose.rs.
COLLINEAR_TOL = 1e-10
NULLSPACE_TOL = 1e-10
SINGULAR_H_TOL = 1e-12
MIN_H22 = 1e-12
MIN_CORNER_SINE = 1e-6
MIN_EDGE_FRACTION = 1e-9
MIN_IPPE_GAMMA = 1e-12
DEFAULT_AMBIGUITY_RATIO = 0.6

Quad = list[tuple[float, float]]


# --- homography -------------------------------------------------------------------------------
def _hartley(name: str, pts: F64) -> tuple[float, float, float]:
    """(scale, cx, cy) moving the centroid to 0 and the mean distance to sqrt(2)."""
    with np.errstate(all="ignore"):  # an overflow is refused just below
        c = pts.mean(axis=0)
        cx, cy = float(c[0]), float(c[1])
        d = pts - c
        mean_dist = float(np.mean(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])))
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(mean_dist)):
        raise ValueError(
            f"{name}: coordinates too large: their centroid or spread overflows the float64 range"
        )
    if mean_dist <= np.finfo(float).eps * max(abs(cx) + abs(cy), np.finfo(float).tiny):
        raise ValueError(f"{name}: degenerate input: all points coincide")
    scale = math.sqrt(2.0) / mean_dist
    dn = d * scale
    cxx = float(np.mean(dn[:, 0] * dn[:, 0]))
    cxy = float(np.mean(dn[:, 0] * dn[:, 1]))
    cyy = float(np.mean(dn[:, 1] * dn[:, 1]))
    lambda_min = 0.5 * (cxx + cyy) - math.sqrt(0.25 * (cxx - cyy) ** 2 + cxy * cxy)
    if lambda_min < COLLINEAR_TOL:
        raise ValueError(
            f"{name}: degenerate input: points are collinear (normalised scatter eigenvalue "
            f"{lambda_min:.3e})"
        )
    return scale, cx, cy


def homography_dlt(src: F64, dst: F64) -> F64:
    """Normalised DLT from N >= 4 point pairs, (N, 2) each -> (3, 3) with H[2, 2] = 1,
    dst ~ H src."""
    s = f64_array("src", src, (None, 2), checks.MAX_DLT_POINTS)
    d = f64_array("dst", dst, (None, 2), checks.MAX_DLT_POINTS)
    if s.shape[0] != d.shape[0]:
        raise ValueError(f"dst: expected as many points as src ({s.shape[0]}), got {d.shape[0]}")
    n = s.shape[0]
    if n < 4:
        raise ValueError(f"src: need at least 4 point pairs, got {n}")
    s_src, cx_src, cy_src = _hartley("src", s)
    s_dst, cx_dst, cy_dst = _hartley("dst", d)
    x = (s[:, 0] - cx_src) * s_src
    y = (s[:, 1] - cy_src) * s_src
    u = (d[:, 0] - cx_dst) * s_dst
    v = (d[:, 1] - cy_dst) * s_dst
    a = np.zeros((max(2 * n, 9), 9))
    zero, one = np.zeros(n), np.ones(n)
    a[0 : 2 * n : 2] = np.stack([zero, zero, zero, -x, -y, -one, v * x, v * y, v], axis=1)
    a[1 : 2 * n : 2] = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u], axis=1)
    # Thin SVD: the full U of a (2 N, 9) matrix would be (2 N, 2 N).
    _, sv, vt = np.linalg.svd(a, full_matrices=False)
    if sv[7] <= NULLSPACE_TOL * sv[0]:
        raise ValueError(
            "src: degenerate input: the homography is not unique (singular value ratio "
            f"{sv[7] / sv[0]:.3e})"
        )
    hn = vt[8].reshape(3, 3)
    norm = float(np.linalg.norm(hn))
    if abs(float(np.linalg.det(hn))) <= SINGULAR_H_TOL * norm**3:
        raise ValueError(
            "src: degenerate input: the best homography is singular (three points collinear "
            "on one side only?)"
        )
    t_src = np.array([[s_src, 0.0, -s_src * cx_src], [0.0, s_src, -s_src * cy_src], [0, 0, 1]])
    t_dst_inv = np.array([[1.0 / s_dst, 0.0, cx_dst], [0.0, 1.0 / s_dst, cy_dst], [0, 0, 1]])
    with np.errstate(all="ignore"):  # an overflow is refused below, as by the Rust core
        full = t_dst_inv @ hn @ t_src
        h22 = float(full[2, 2])
        if abs(h22) <= MIN_H22 * float(np.linalg.norm(full)):
            raise ValueError(
                "src: degenerate input: the homography maps the origin of src to infinity "
                "(H[2, 2] = 0)"
            )
        out: F64 = full / h22
    checks.finite_result("src", "homography", out)
    return out


def _homography_from_square(quad: Quad, half_length: float) -> list[list[float]]:
    """Closed-form map of the centred square (-h, h), (h, h), (h, -h), (-h, -h) onto `quad`,
    H[2, 2] = 1 (unit square -> quad composed with centred square -> unit square)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = quad
    sx = x0 - x1 + x2 - x3
    sy = y0 - y1 + y2 - y3
    dx1 = x1 - x2
    dx2 = x3 - x2
    dy1 = y1 - y2
    dy2 = y3 - y2
    den = dx1 * dy2 - dx2 * dy1
    if den == 0.0:
        raise ValueError("corners_px: degenerate input: corners 1, 2, 3 are collinear")
    g = (sx * dy2 - dx2 * sy) / den
    h = (dx1 * sy - sx * dy1) / den
    a = x1 - x0 + g * x1
    b = x3 - x0 + h * x3
    d = y1 - y0 + g * y1
    e = y3 - y0 + h * y3
    # A subnormal length halves to 0: infinite here as in the Rust core (IEEE division), so the
    # overflow check after it refuses it with the same message.
    inv_len = 1.0 / (2.0 * half_length) if half_length else math.inf
    m20 = g * inv_len
    m21 = -h * inv_len
    m22 = 0.5 * g + 0.5 * h + 1.0
    if m22 == 0.0:
        raise ValueError("corners_px: degenerate input: the marker centre maps to infinity")
    m02 = 0.5 * a + 0.5 * b + x0
    m12 = 0.5 * d + 0.5 * e + y0
    return [
        [a * inv_len / m22, -b * inv_len / m22, m02 / m22],
        [d * inv_len / m22, -e * inv_len / m22, m12 / m22],
        [m20 / m22, m21 / m22, 1.0],
    ]


# --- pose -------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PoseSolution:
    """One planar pose of the marker in the camera frame (x right, y down, z forward).

    rvec: rotation vector of `rotation`; tvec: t_cam_marker, the marker centre in the camera
    frame (m); rotation: R_cam_marker (3, 3); reprojection_error_px: RMS over the 4 corners,
    in distorted pixels (inf if a corner would lie behind the camera)."""

    rvec: F64
    tvec: F64
    rotation: F64
    reprojection_error_px: float

    def __post_init__(self) -> None:
        # The same checks as the Rust constructor; arrays are copied and frozen.
        rvec = f64_array("rvec", self.rvec, (3,)).copy()
        tvec = f64_array("tvec", self.tvec, (3,)).copy()
        rotation = f64_array("rotation", self.rotation, (3, 3)).copy()
        check_rotation("rotation", rotation)
        err = checks.real("reprojection_error_px", self.reprojection_error_px)
        if math.isnan(err) or err < 0.0:
            raise ValueError(f"reprojection_error_px: must be >= 0 (or inf), got {err}")
        for arr in (rvec, tvec, rotation):
            arr.flags.writeable = False
        object.__setattr__(self, "rvec", rvec)
        object.__setattr__(self, "tvec", tvec)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "reprojection_error_px", float(err))


def _square_model(half: float) -> Quad:
    return [(-half, half), (half, half), (half, -half), (-half, -half)]


def _ieee_div(a: float, b: float) -> float:
    """a / b as IEEE 754 (and Rust) divide: +-inf or NaN for b = 0, not ZeroDivisionError."""
    if b != 0.0:
        return a / b
    if a == 0.0 or math.isnan(a):
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _check_convex_quad(name: str, quad: Quad) -> None:
    edges = []
    lengths = []
    for i in range(4):
        (px, py), (qx, qy) = quad[i], quad[(i + 1) % 4]
        ex, ey = qx - px, qy - py
        edges.append((ex, ey))
        lengths.append(math.sqrt(ex * ex + ey * ey))
    perimeter = lengths[0] + lengths[1] + lengths[2] + lengths[3]
    for i, length in enumerate(lengths):
        if length <= MIN_EDGE_FRACTION * perimeter:
            raise ValueError(f"{name}: degenerate input: corners {i} and {(i + 1) % 4} coincide")
    sign = 0.0
    for i in range(4):
        a, b = edges[(i + 3) % 4], edges[i]
        sine = _ieee_div(a[0] * b[1] - a[1] * b[0], lengths[(i + 3) % 4] * lengths[i])
        if abs(sine) <= MIN_CORNER_SINE:
            raise ValueError(
                f"{name}: degenerate input: corners {(i + 3) % 4}, {i}, {(i + 1) % 4} are "
                f"collinear (|sin| = {abs(sine):.3e})"
            )
        if sign == 0.0:
            sign = math.copysign(1.0, sine)
        elif math.copysign(1.0, sine) != sign:
            raise ValueError(
                f"{name}: degenerate input: the corners do not form a convex quadrilateral "
                "(self-intersecting or out of order)"
            )


def _mul3(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    return [
        [a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3)]
        for i in range(3)
    ]


def _ippe_rotations(h: list[list[float]]) -> tuple[list[list[float]], list[list[float]]]:
    """The two IPPE rotations from the plane-to-normalised-image homography (H[2, 2] = 1),
    from its Jacobian J at the marker centre and the ray v to the centre."""
    v0, v1 = h[0][2], h[1][2]
    j00 = h[0][0] - h[2][0] * v0
    j01 = h[0][1] - h[2][1] * v0
    j10 = h[1][0] - h[2][0] * v1
    j11 = h[1][1] - h[2][1] * v1
    # Rv turns the optical axis onto the unit ray p through the centre.
    n = math.sqrt(v0 * v0 + v1 * v1 + 1.0)
    px, py, c = v0 / n, v1 / n, 1.0 / n
    k = 1.0 / (1.0 + c)
    rv = [
        [1.0 - px * px * k, -px * py * k, px],
        [-px * py * k, 1.0 - py * py * k, py],
        [-px, -py, 1.0 - (px * px + py * py) * k],
    ]
    # A = B^-1 J with B = [I | -v] Rv[:, :2] is a rotation's 2x2 block over the depth.
    b00 = rv[0][0] - v0 * rv[2][0]
    b01 = rv[0][1] - v0 * rv[2][1]
    b10 = rv[1][0] - v1 * rv[2][0]
    b11 = rv[1][1] - v1 * rv[2][1]
    det_b = b00 * b11 - b01 * b10
    a00 = (b11 * j00 - b01 * j10) / det_b
    a01 = (b11 * j01 - b01 * j11) / det_b
    a10 = (b00 * j10 - b10 * j00) / det_b
    a11 = (b00 * j11 - b10 * j01) / det_b
    ata00 = a00 * a00 + a10 * a10
    ata01 = a00 * a01 + a10 * a11
    ata11 = a01 * a01 + a11 * a11
    diff = ata00 - ata11
    gamma = math.sqrt(0.5 * (ata00 + ata11 + math.sqrt(diff * diff + 4.0 * ata01 * ata01)))
    if math.isnan(gamma) or gamma < MIN_IPPE_GAMMA:
        raise ValueError(
            "corners_px: degenerate input: IPPE: the homography has no usable Jacobian "
            f"(gamma = {gamma:.3e})"
        )
    r00 = a00 / gamma
    r01 = a01 / gamma
    r10 = a10 / gamma
    r11 = a11 / gamma
    # Unit columns with b0 b1 = -(c0 . c1); the clamp absorbs rounding when b -> 0.
    b0 = math.sqrt(max(1.0 - r00 * r00 - r10 * r10, 0.0))
    b1 = math.sqrt(max(1.0 - r01 * r01 - r11 * r11, 0.0))
    if r00 * r01 + r10 * r11 > 0.0:
        b1 = -b1
    c0 = r10 * b1 - b0 * r11
    c1 = b0 * r01 - r00 * b1
    c2 = r00 * r11 - r10 * r01
    first = [[r00, r01, c0], [r10, r11, c1], [b0, b1, c2]]
    second = [[r00, r01, -c0], [r10, r11, -c1], [-b0, -b1, c2]]
    return _mul3(rv, first), _mul3(rv, second)


def _translation(r: list[list[float]], model: Quad, image: Quad) -> list[float]:
    """Least-squares t for rotation r: t0 - u t2 = u rz - rx, t1 - v t2 = v rz - ry."""
    bx, by = [], []
    su = sv = sbx = sby = 0.0
    for (mx, my), (u, v) in zip(model, image, strict=True):
        rx = r[0][0] * mx + r[0][1] * my
        ry = r[1][0] * mx + r[1][1] * my
        rz = r[2][0] * mx + r[2][1] * my
        bx.append(u * rz - rx)
        by.append(v * rz - ry)
        su += u
        sv += v
        sbx += bx[-1]
        sby += by[-1]
    mu, mv = su / 4.0, sv / 4.0
    num = den = 0.0
    for i in range(4):
        du = image[i][0] - mu
        dv = image[i][1] - mv
        num += du * bx[i] + dv * by[i]
        den += du * du + dv * dv
    t2 = -num / den
    return [sbx / 4.0 + mu * t2, sby / 4.0 + mv * t2, t2]


def _reprojection_error_px(
    r: list[list[float]], t: list[float], model: Quad, corners: Quad, cam: CameraModel
) -> float:
    total = 0.0
    for (mx, my), (cu, cv) in zip(model, corners, strict=True):
        x = r[0][0] * mx + r[0][1] * my + t[0]
        y = r[1][0] * mx + r[1][1] * my + t[1]
        z = r[2][0] * mx + r[2][1] * my + t[2]
        if z <= 0.0:
            return math.inf
        pu, pv = cam.distort(x / z, y / z)
        dx = pu - cu
        dy = pv - cv
        total += dx * dx + dy * dy
    return math.sqrt(total / 4.0)


_OVERFLOW_NAME = "marker_length_m"
_OVERFLOW_WHAT = "pose from corners_px, camera_matrix and marker_length_m"


def _overflow() -> ValueError:
    return ValueError(
        f"{_OVERFLOW_NAME}: the {_OVERFLOW_WHAT} overflows the float64 range (inputs too extreme)"
    )


def _solution(
    r: list[list[float]], t: list[float], model: Quad, corners: Quad, cam: CameraModel
) -> PoseSolution:
    rotation = np.array(r)
    # Finite inputs can still overflow (e.g. marker_length_m = 1e308): such a pose is
    # refused, as by the Rust core, rather than handed on with inf or NaN in it.
    if not (np.all(np.isfinite(rotation)) and all(math.isfinite(v) for v in t)):
        raise _overflow()
    return PoseSolution(
        rvec=rvec_from_rotation(rotation),
        tvec=np.array(t),
        rotation=rotation,
        reprojection_error_px=_reprojection_error_px(r, t, model, corners, cam),
    )


def _prepare(
    corners_px: F64,
    camera_matrix: F64,
    dist_coeffs: F64,
    marker_length_m: float,
    lens_model: str | None,
) -> tuple[Quad, Quad, Quad, list[list[float]], CameraModel]:
    c = f64_array("corners_px", corners_px, (4, 2))
    cam = CameraModel.from_arrays(camera_matrix, dist_coeffs, lens_model)
    length = finite_scalar("marker_length_m", marker_length_m, positive=True)
    corners: Quad = [(u, v) for u, v in c.tolist()]
    # Convex in pixels (what the detector saw) and after undistortion (what H uses).
    _check_convex_quad("corners_px", corners)
    norm = [cam.undistort_checked("corners_px", i, u, v) for i, (u, v) in enumerate(corners)]
    _check_convex_quad("corners_px", norm)
    half = 0.5 * length
    return _square_model(half), corners, norm, _homography_from_square(norm, half), cam


def solve_square_pose(
    corners_px: F64,
    camera_matrix: F64,
    dist_coeffs: F64,
    marker_length_m: float,
    *,
    lens_model: str | None = None,
) -> list[PoseSolution]:
    """IPPE for a square marker: both solutions, lowest reprojection error first.
    corners_px: (4, 2) distorted pixels in OpenCV's order, matching object points
    (-L/2, L/2, 0), (L/2, L/2, 0), (L/2, -L/2, 0), (-L/2, -L/2, 0)."""
    model, corners, norm, h, cam = _prepare(
        corners_px, camera_matrix, dist_coeffs, marker_length_m, lens_model
    )
    try:
        r_a, r_b = _ippe_rotations(h)
        a = _solution(r_a, _translation(r_a, model, norm), model, corners, cam)
        b = _solution(r_b, _translation(r_b, model, norm), model, corners, cam)
    except (ZeroDivisionError, OverflowError):
        # Where the Rust core's IEEE arithmetic gives inf or NaN (and so the same refusal).
        raise _overflow() from None
    return [b, a] if b.reprojection_error_px < a.reprojection_error_px else [a, b]


def pose_from_homography(
    corners_px: F64,
    camera_matrix: F64,
    dist_coeffs: F64,
    marker_length_m: float,
    *,
    lens_model: str | None = None,
) -> PoseSolution:
    """The classic decomposition (thesis eq. 3.38): [r1 r2 t] = lambda K^-1 H~ with
    lambda = 2 / (|h1| + |h2|) signed so that t_z > 0, r3 = r1 x r2, R the nearest rotation."""
    model, corners, _, hl, cam = _prepare(
        corners_px, camera_matrix, dist_coeffs, marker_length_m, lens_model
    )
    h = np.array(hl)
    with np.errstate(all="ignore"):  # an overflow is refused below, as by the Rust core
        norms = float(np.linalg.norm(h[:, 0])) + float(np.linalg.norm(h[:, 1]))
        lam = 2.0 / norms if norms != 0.0 else math.inf
        if h[2, 2] * lam < 0.0:
            lam = -lam
        r1 = h[:, 0] * lam
        r2 = h[:, 1] * lam
        m = np.stack([r1, r2, np.cross(r1, r2)], axis=1)
        t_lam = h[:, 2] * lam
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(t_lam))):
        raise _overflow()
    u, _, vt = np.linalg.svd(m)
    d = math.copysign(1.0, float(np.linalg.det(u @ vt)))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    try:
        return _solution(rotation.tolist(), t_lam.tolist(), model, corners, cam)
    except (ZeroDivisionError, OverflowError):
        raise _overflow() from None


def _error_ratio(best: float, other: float) -> float:
    return 1.0 if best == other else best / other


def select_pose(
    solutions: Iterable[PoseSolution],
    reference_rotation: F64 | None = None,
    ratio_threshold: float | None = DEFAULT_AMBIGUITY_RATIO,
) -> tuple[int, bool]:
    """Resolves the planar ambiguity: (index of the chosen solution, ambiguous). Ambiguous
    when err_best / err_second > ratio_threshold; then the solution nearest (geodesic angle)
    to reference_rotation among those within the ratio, if given; else the lowest error."""
    try:
        iterator = iter(solutions)
    except TypeError:
        raise TypeError("solutions: expected a list of PoseSolution") from None
    items: list[PoseSolution] = []
    for i, s in enumerate(iterator):
        if i >= checks.MAX_SOLUTIONS:
            raise ValueError(f"solutions: at most {checks.MAX_SOLUTIONS} are accepted")
        if not isinstance(s, PoseSolution):
            raise TypeError(
                f"solutions: element {i} is not a cfvision.core.twin.PoseSolution, got "
                f"{type(s).__name__}"
            )
        items.append(s)
    reference = None
    if reference_rotation is not None:
        reference = f64_array("reference_rotation", reference_rotation, (3, 3))
    threshold = checks.or_default(
        "ratio_threshold", ratio_threshold, DEFAULT_AMBIGUITY_RATIO, checks.finite
    )
    if not items:
        raise ValueError("solutions: need at least one pose solution")
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"ratio_threshold: must be in [0, 1], got {threshold}")
    if reference is not None:
        check_rotation("reference_rotation", reference)
    errors = [s.reprojection_error_px for s in items]
    best = 0
    for i, e in enumerate(errors):
        if e < errors[best]:
            best = i
    if len(items) == 1:
        return 0, False
    err_best = errors[best]
    err_second = min(e for i, e in enumerate(errors) if i != best)
    ambiguous = _error_ratio(err_best, err_second) > threshold
    if not (ambiguous and reference is not None):
        return best, ambiguous
    chosen = best
    chosen_angle = rotation_angle_between(reference, items[best].rotation)
    for i, s in enumerate(items):
        if i == best or _error_ratio(err_best, errors[i]) <= threshold:
            continue
        angle = rotation_angle_between(reference, s.rotation)
        if angle < chosen_angle or (angle == chosen_angle and errors[i] < errors[chosen]):
            chosen, chosen_angle = i, angle
    return chosen, True
