"""Pure-Python twin of `crates/cfcore/src/marker_set.rs`: one pose of the target frame T
from every mapped marker in view.

Each usable marker's two IPPE solutions, mapped into T, are the starts; the one with the
lowest reprojection error over all corners is refined by Levenberg-Marquardt over all 4N
corners in normalised undistorted coordinates; with three or more markers one whose absence
fits the others far better is dropped. With a single usable marker its two IPPE solutions
are handed back (mapped into T) for the caller to resolve the planar ambiguity. The same
scalar operations in the same order as the Rust core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfvision.core.twin import checks
from cfvision.core.twin.geometry import (
    F64,
    CameraModel,
    _rotation_from_rvec,
    check_rotation,
    rvec_from_rotation,
)
from cfvision.core.twin.pose import PoseSolution, _square_model, solve_square_pose

# Same constants as marker_set.rs.
MAX_ITERATIONS = 30
OUTLIER_FLOOR_PX = 2.0
OUTLIER_FACTOR = 3.0
_LAMBDA_START = 1e-3
_LAMBDA_MAX = 1e10
_COST_RTOL = 1e-12
# As py/marker_set.rs.
MAX_MARKERS = 4096
MAX_ID = 2**31 - 1

M3 = list[list[float]]
V3 = list[float]
Quad = list[tuple[float, float]]


# A marker's half side beyond this is no marker (and twice it could overflow).
MAX_HALF_LENGTH_M = 50.0


@dataclass(frozen=True, eq=False)
class MarkerPlacement:
    """Where a marker sits in the target frame T: p_T = R_T_O p_O + t_T_O."""

    marker_id: int
    half_length_m: float
    r_t_o: F64
    t_t_o: F64

    @staticmethod
    def target(marker_id: int, length_m: float) -> MarkerPlacement:
        return MarkerPlacement(marker_id, 0.5 * length_m, np.eye(3), np.zeros(3))

    def check(self) -> None:
        """As marker_set.rs: an error names the map array at fault."""
        h = self.half_length_m
        if not (0.0 < h <= MAX_HALF_LENGTH_M):
            raise ValueError(
                f"half_lengths: marker {self.marker_id}: must be in (0, {MAX_HALF_LENGTH_M}] m,"
                f" got {h}"
            )
        try:
            check_rotation("rotations", self.r_t_o)
        except ValueError:
            raise ValueError(f"rotations: marker {self.marker_id}: not a rotation matrix") from None
        if not bool(np.all(np.isfinite(self.t_t_o))):
            raise ValueError(f"translations: marker {self.marker_id}: must be finite")

    def is_identity(self) -> bool:
        return bool(np.all(self.r_t_o == np.eye(3)) and np.all(self.t_t_o == 0.0))


@dataclass(frozen=True)
class MarkerSetPose:
    """Poses of T in the camera (two IPPE solutions with one marker, the joint fit with
    several), how many markers were used, and why each skipped one was skipped."""

    solutions: list[PoseSolution]
    markers_used: int
    skipped: list[tuple[int, str]]


def _mul(a: M3, b: M3) -> M3:
    return [
        [a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3)]
        for i in range(3)
    ]


def _mul_t(a: M3, b: M3) -> M3:
    return [
        [a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2] for j in range(3)]
        for i in range(3)
    ]


def _apply(r: M3, p: V3) -> V3:
    return [
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
    ]


def _to_target(r_c_o: M3, t_c_o: V3, place: MarkerPlacement) -> tuple[M3, V3]:
    """R_C_T = R_C_O R_T_O^T, t_C_T = t_C_O - R_C_T t_T_O (the target itself untouched)."""
    if place.is_identity():
        return r_c_o, t_c_o
    r = _mul_t(r_c_o, place.r_t_o.tolist())
    rt = _apply(r, place.t_t_o.tolist())
    return r, [t_c_o[0] - rt[0], t_c_o[1] - rt[1], t_c_o[2] - rt[2]]


def _corners_in_target(place: MarkerPlacement) -> list[V3]:
    r = place.r_t_o.tolist()
    t = place.t_t_o.tolist()
    out = []
    for mx, my in _square_model(place.half_length_m):
        p = _apply(r, [mx, my, 0.0])
        out.append([p[0] + t[0], p[1] + t[1], p[2] + t[2]])
    return out


def _marker_sq_error_px(r: M3, t: V3, points: list[V3], corners: Quad, cam: CameraModel) -> float:
    total = 0.0
    for p, (cu, cv) in zip(points, corners, strict=True):
        q = _apply(r, p)
        x, y, z = q[0] + t[0], q[1] + t[1], q[2] + t[2]
        if z <= 0.0:
            return math.inf
        du, dv = cam.distort(x / z, y / z)
        dx, dy = du - cu, dv - cv
        total += dx * dx + dy * dy
    return total


@dataclass
class _Fit:
    points: list[list[V3]]
    norm: list[Quad]
    pixels: list[Quad]
    views: list[int]

    def without(self, k: int) -> _Fit:
        keep = [i for i in range(len(self.views)) if i != k]
        return _Fit(
            [self.points[i] for i in keep],
            [self.norm[i] for i in keep],
            [self.pixels[i] for i in keep],
            [self.views[i] for i in keep],
        )

    def rms_px(self, r: M3, t: V3, cam: CameraModel) -> float:
        total = 0.0
        for p, c in zip(self.points, self.pixels, strict=True):
            total += _marker_sq_error_px(r, t, p, c, cam)
        return math.sqrt(total / float(4 * len(self.points)))

    def cost(self, r: M3, t: V3) -> float:
        total = 0.0
        for pts, obs in zip(self.points, self.norm, strict=True):
            for p, (ou, ov) in zip(pts, obs, strict=True):
                q = _apply(r, p)
                x, y, z = q[0] + t[0], q[1] + t[1], q[2] + t[2]
                if z <= 0.0:
                    return math.inf
                ex, ey = x / z - ou, y / z - ov
                total += ex * ex + ey * ey
        return total

    def normal_equations(self, r: M3, t: V3) -> tuple[list[list[float]], list[float]]:
        h = [[0.0] * 6 for _ in range(6)]
        g = [0.0] * 6
        for pts, obs in zip(self.points, self.norm, strict=True):
            for p, (ou, ov) in zip(pts, obs, strict=True):
                q = _apply(r, p)
                x, y, z = q[0] + t[0], q[1] + t[1], q[2] + t[2]
                iz = 1.0 / z
                u, v = x * iz, y * iz
                ex, ey = u - ou, v - ov
                ju, jv = _jacobian_rows(q, iz, u, v)
                for a in range(6):
                    g[a] += ju[a] * ex + jv[a] * ey
                    for b in range(a, 6):
                        h[a][b] += ju[a] * ju[b] + jv[a] * jv[b]
        return h, g


def _jacobian_rows(q: V3, iz: float, u: float, v: float) -> tuple[list[float], list[float]]:
    """d(u, v)/d(w, t) for the rotated point q = R p (d(R p)/dw = -[q]x)."""
    qx, qy, qz = q
    ju = [iz * (0.0 - u * qy), iz * (qz + u * qx), iz * (-qy), iz, 0.0, -u * iz]
    jv = [iz * (-qz - v * qy), iz * (0.0 + v * qx), iz * qx, 0.0, iz, -v * iz]
    return ju, jv


def _damped_step(h: list[list[float]], g: list[float], lam: float) -> list[float] | None:
    """(H + lambda diag(H)) d = -g by Cholesky; None if not positive definite."""
    a = [[0.0] * 6 for _ in range(6)]
    for i in range(6):
        for j in range(i, 6):
            a[i][j] = h[i][j]
            a[j][i] = h[i][j]
        a[i][i] = h[i][i] * (1.0 + lam)
    L = [[0.0] * 6 for _ in range(6)]
    for i in range(6):
        for j in range(i + 1):
            s = a[i][j]
            for k in range(j):
                s -= L[i][k] * L[j][k]
            if i == j:
                if math.isnan(s) or s <= 0.0:
                    return None
                L[i][i] = math.sqrt(s)
            else:
                L[i][j] = s / L[j][j]
    y = [0.0] * 6
    for i in range(6):
        s = -g[i]
        for k in range(i):
            s -= L[i][k] * y[k]
        y[i] = s / L[i][i]
    d = [0.0] * 6
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s -= L[k][i] * d[k]
        d[i] = s / L[i][i]
    return d


def _refine(fit: _Fit, r: M3, t: V3) -> tuple[M3, V3]:
    cost = fit.cost(r, t)
    lam = _LAMBDA_START
    for _ in range(MAX_ITERATIONS):
        h, g = fit.normal_equations(r, t)
        improved = False
        while lam <= _LAMBDA_MAX:
            d = _damped_step(h, g, lam)
            if d is None:
                lam *= 10.0
                continue
            dr = _rotation_from_rvec(d[0], d[1], d[2]).tolist()
            r_new = _mul(dr, r)
            t_new = [t[0] + d[3], t[1] + d[4], t[2] + d[5]]
            cost_new = fit.cost(r_new, t_new)
            if cost_new < cost:
                done = cost - cost_new <= _COST_RTOL * cost
                r, t, cost = r_new, t_new, cost_new
                lam *= 0.1
                improved = not done
                break
            lam *= 10.0
        if not improved:
            break
    return r, t


def _solution(r: M3, t: V3, err: float) -> PoseSolution:
    rotation = np.array(r)
    return PoseSolution(
        rvec=rvec_from_rotation(rotation),
        tvec=np.array(t),
        rotation=rotation,
        reprojection_error_px=err,
    )


def solve_views(views: list[tuple[MarkerPlacement, F64]], cam: CameraModel) -> MarkerSetPose:
    """The pose of T from (placement, (4, 2) corners) views; see marker_set.rs."""
    if not views:
        raise ValueError("corners_px: need at least one observed marker")
    for place, corners in views:
        place.check()
        checks.f64_array("corners_px", corners, (4, 2))
    K = cam.camera_matrix
    dist = cam.lens.dist_coeffs
    skipped: list[tuple[int, str]] = []
    starts: list[tuple[M3, V3]] = []
    fit = _Fit([], [], [], [])
    single: list[PoseSolution] | None = None
    for i, (place, corners) in enumerate(views):
        try:
            sols = solve_square_pose(
                corners, K, dist, 2.0 * place.half_length_m, lens_model=cam.lens.model
            )
        except ValueError as why:
            skipped.append((i, str(why)))
            continue
        pix: Quad = [(u, v) for u, v in corners.tolist()]
        norm = [cam.undistort_checked("corners_px", k, u, v) for k, (u, v) in enumerate(pix)]
        mapped = []
        for s in sols:
            r, t = _to_target(s.rotation.tolist(), s.tvec.tolist(), place)
            starts.append((r, t))
            # One marker's reprojection error does not depend on the frame.
            mapped.append(_solution(r, t, s.reprojection_error_px))
        if single is None:
            single = mapped
        fit.points.append(_corners_in_target(place))
        fit.norm.append(norm)
        fit.pixels.append(pix)
        fit.views.append(i)
    if not fit.views:
        raise ValueError(skipped[0][1])
    if len(fit.views) == 1:
        assert single is not None
        return MarkerSetPose(single, 1, skipped)
    best, best_err = 0, math.inf
    for k, (r, t) in enumerate(starts):
        err = fit.rms_px(r, t, cam)
        if err < best_err:
            best, best_err = k, err
    if not math.isfinite(best_err):
        raise ValueError(
            "corners_px: degenerate input: no marker's pose puts every observed marker in "
            "front of the camera"
        )
    r, t = _refine(fit, *starts[best])
    # Outliers: the one whose absence fits the others best is dropped while the fit of all
    # is much worse than that fit (see marker_set.rs).
    while len(fit.views) >= 3:
        full = fit.rms_px(r, t, cam)
        if math.isnan(full) or full <= OUTLIER_FLOOR_PX:
            break
        found: tuple[int, float, M3, V3] | None = None
        for k in range(len(fit.views)):
            rest = fit.without(k)
            rk, tk = _refine(rest, r, t)
            rest_err = rest.rms_px(rk, tk, cam)
            if found is None or rest_err < found[1]:
                found = (k, rest_err, rk, tk)
        assert found is not None
        k, rest_err, rk, tk = found
        limit = max(OUTLIER_FLOOR_PX, OUTLIER_FACTOR * rest_err)
        if full <= limit:
            break
        view = fit.views[k]
        skipped.append(
            (
                view,
                f"corners_px: marker {views[view][0].marker_id}: an outlier (the fit of all "
                f"reprojects {full:.2f} px RMS, without it {rest_err:.2f} px)",
            )
        )
        fit = fit.without(k)
        r, t = rk, tk
    err = fit.rms_px(r, t, cam)
    if not (all(math.isfinite(v) for row in r for v in row) and all(map(math.isfinite, t))):
        raise ValueError(
            "corners_px: the pose from the observed markers overflows the float64 range "
            "(inputs too extreme)"
        )
    skipped.sort(key=lambda s: s[0])
    return MarkerSetPose([_solution(r, t, err)], len(fit.views), skipped)


def integer_list(name: str, value: object, max_len: int, lo: int, hi: int) -> list[int]:
    """As py/checks.rs integer_list: integers of a list, tuple or 1-D array."""
    if not (isinstance(value, list | tuple) or (isinstance(value, np.ndarray) and value.ndim == 1)):
        raise TypeError(f"{name}: expected a list of integers, got {type(value).__name__}")
    if len(value) > max_len:
        raise ValueError(f"{name}: {len(value)} entries, at most {max_len} are accepted")
    return [checks.integer(f"{name}[{i}]", v, lo, hi) for i, v in enumerate(value)]


def read_ids(name: str, value: object) -> list[int]:
    return integer_list(name, value, MAX_MARKERS, 0, MAX_ID)


def read_quads(name: str, value: object, n: int) -> list[F64]:
    arr = checks.f64_array(name, value, (None, 4, 2), MAX_MARKERS)
    if arr.shape[0] != n:
        raise ValueError(f"{name}: expected one quad per id ({n}), got {arr.shape[0]}")
    return [arr[i].copy() for i in range(n)]


def read_placements(
    ids: object, half_lengths: object, rotations: object, translations: object
) -> list[MarkerPlacement]:
    """As py/marker_set.rs placements: the arrays converted, each placement checked later."""
    id_list = read_ids("ids", ids)
    n = len(id_list)
    h = checks.f64_array("half_lengths", half_lengths, (n,), MAX_MARKERS)
    r = checks.f64_array("rotations", rotations, (n, 3, 3), MAX_MARKERS)
    t = checks.f64_array("translations", translations, (n, 3), MAX_MARKERS)
    return [MarkerPlacement(id_list[i], float(h[i]), r[i].copy(), t[i].copy()) for i in range(n)]


def solve_marker_set_pose(
    ids: object,
    corners_px: object,
    half_lengths: object,
    rotations: object,
    translations: object,
    camera_matrix: F64,
    dist_coeffs: F64,
    *,
    lens_model: str | None = None,
) -> tuple[list[PoseSolution], int]:
    """See _cfcore.pyi."""
    places = read_placements(ids, half_lengths, rotations, translations)
    quads = read_quads("corners_px", corners_px, len(places))
    cam = CameraModel.from_arrays(camera_matrix, dist_coeffs, lens_model)
    out = solve_views(list(zip(places, quads, strict=True)), cam)
    return out.solutions, out.markers_used
