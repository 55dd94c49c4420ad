"""Bundle adjustment of a map of markers: every marker's pose in the map frame and every
view's camera pose, refined together by Levenberg-Marquardt on the corner reprojection
residuals in pixels (through the calibration's distortion), the origin marker held fixed.

Poses are updated on the left, T <- Exp(d) T with Exp(d) = (exp([d_r]x), d_t), so no update
meets the Rodrigues vector's singularity at a half turn (a camera facing a marker is half a
turn from it). `cv2.projectPoints` of the camera-frame points at the identity pose gives the
Jacobians of exactly that update: its rvec columns are d px / d d_r and its tvec columns
d px / d X_C (with an identity camera matrix, the full K with its skew applied after). The
uncertainty is the inverse of the normal equations scaled by the residual variance (Hartley
& Zisserman, Multiple View Geometry, 2nd ed., ch. 5 and A6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

MAX_ITERATIONS = 100
# Stop when a step lowers the cost by less than this fraction of it.
RELATIVE_TOLERANCE = 1e-10
INITIAL_DAMPING = 1e-3


@dataclass(frozen=True)
class Observation:
    """The four corners (4, 2) px of marker `marker` in view `view`, OpenCV order."""

    view: int
    marker: int
    corners: F64


@dataclass
class Pose:
    """A rigid transform (R, t): x_to = R x_from + t."""

    R: F64
    t: F64

    def apply(self, X: F64) -> F64:
        return np.asarray(X @ self.R.T + self.t, dtype=np.float64)

    def left_update(self, d: F64) -> Pose:
        dR = _exp(d[:3])
        return Pose(dR @ self.R, dR @ self.t + d[3:])


@dataclass(frozen=True)
class BundleResult:
    markers: dict[int, Pose]  # T_map_O of each marker
    cameras: dict[int, Pose]  # T_C_map of each view
    rms_px: float
    iterations: int
    sigma_t_m: dict[int, F64]  # 1-sigma of each marker's position per map axis
    sigma_angle_deg: dict[int, float]  # 1-sigma of each marker's rotation angle
    per_view_rms_px: dict[int, float]


def project(points_C: F64, K: F64, D: F64) -> tuple[F64, F64]:
    """Pixels (N, 2) of camera-frame points (N, 3) through the full K (skew included: OpenCV's
    point functions drop K[0, 1], `vision.calibration`) and the distortion D (brown5 or
    rational), and their Jacobian (2N, 6) with respect to a left update (d_r, d_t) of the
    points' frame (columns d_t are also d px / d X_C)."""
    n = points_C.shape[0]
    xd, dxd = cv2.projectPoints(points_C.reshape(-1, 1, 3), _ZERO, _ZERO, _EYE, D)
    A = K[:2, :2]
    px = xd.reshape(n, 2) @ A.T + K[:2, 2]
    J = np.einsum("ij,njk->nik", A, dxd[:, :6].reshape(n, 2, 6)).reshape(2 * n, 6)
    return px, J


_ZERO = np.zeros(3)
_EYE = np.eye(3)


def _exp(r: F64) -> F64:
    R, _ = cv2.Rodrigues(np.asarray(r, dtype=np.float64).reshape(3, 1))
    return np.asarray(R, dtype=np.float64)


def _skew(v: F64) -> F64:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def square_corners(length_m: float) -> F64:
    h = length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass
class _Normal:
    """The normal equations J^T J d = -J^T r in blocks (c: cameras, m: free markers)."""

    U: dict[int, F64]  # (6, 6) per view
    g_c: dict[int, F64]
    V: F64  # (6 n_m, 6 n_m)
    g_m: F64
    W: dict[tuple[int, int], F64]  # (6, 6) per (view, free marker) seen in it


class _Problem:
    def __init__(
        self,
        observations: list[Observation],
        lengths: dict[int, float],
        origin: int,
        K: F64,
        D: F64,
    ) -> None:
        self.obs = observations
        self.K, self.D = K, D
        self.corners_O = {m: square_corners(lengths[m]) for m in {o.marker for o in observations}}
        self.free_markers = sorted(m for m in self.corners_O if m != origin)
        self.views = sorted({o.view for o in observations})
        self.col_marker = {m: 6 * k for k, m in enumerate(self.free_markers)}
        base = 6 * len(self.free_markers)
        self.col_view = {v: base + 6 * k for k, v in enumerate(self.views)}
        self.n_params = base + 6 * len(self.views)

    def residuals(
        self, markers: dict[int, Pose], cameras: dict[int, Pose], jacobian: bool
    ) -> tuple[F64, list[tuple[F64, F64 | None]] | None]:
        """The residuals (8 per observation) and, if asked, each observation's Jacobian blocks:
        (8, 6) of its camera's update and (8, 6) of its marker's (None for the origin)."""
        n = len(self.obs)
        r = np.empty(8 * n)
        blocks: list[tuple[F64, F64 | None]] | None = [] if jacobian else None
        for k, o in enumerate(self.obs):
            X_map = markers[o.marker].apply(self.corners_O[o.marker])
            cam = cameras[o.view]
            px, dpx = project(cam.apply(X_map), self.K, self.D)
            r[8 * k : 8 * k + 8] = (px - o.corners).reshape(8)
            if blocks is None:
                continue
            J_m: F64 | None = None
            if o.marker in self.col_marker:
                J_tR = dpx[:, 3:6] @ cam.R
                J_m = np.empty((8, 6))
                for p in range(4):
                    rows = slice(2 * p, 2 * p + 2)
                    J_m[rows, :3] = -J_tR[rows] @ _skew(X_map[p])
                    J_m[rows, 3:] = J_tR[rows]
            blocks.append((dpx, J_m))
        return r, blocks

    def normal_equations(self, r: F64, blocks: list[tuple[F64, F64 | None]]) -> _Normal:
        """J^T J and J^T r in blocks: each camera's (6, 6) alone (cameras share no
        observation), the free markers' together, and the camera-marker couplings."""
        nm = 6 * len(self.free_markers)
        ne = _Normal(
            U={v: np.zeros((6, 6)) for v in self.views},
            g_c={v: np.zeros(6) for v in self.views},
            V=np.zeros((nm, nm)),
            g_m=np.zeros(nm),
            W={},
        )
        for k, (o, (J_c, J_m)) in enumerate(zip(self.obs, blocks, strict=True)):
            rk = r[8 * k : 8 * k + 8]
            ne.U[o.view] += J_c.T @ J_c
            ne.g_c[o.view] += J_c.T @ rk
            if J_m is None:
                continue
            c = self.col_marker[o.marker]
            ne.V[c : c + 6, c : c + 6] += J_m.T @ J_m
            ne.g_m[c : c + 6] += J_m.T @ rk
            key = (o.view, o.marker)
            ne.W[key] = ne.W.get(key, np.zeros((6, 6))) + J_c.T @ J_m
        return ne

    def solve(self, ne: _Normal, damping: float) -> tuple[F64, F64]:
        """The damped step (camera blocks eliminated by their Schur complement, the markers'
        reduced system solved, the cameras back-substituted) and the reduced matrix."""
        S = ne.V + damping * np.diag(np.maximum(np.diag(ne.V), 1e-9))
        b = -ne.g_m.copy()
        U_inv: dict[int, F64] = {}
        by_view: dict[int, list[tuple[int, F64]]] = {}
        for (v, m), W in ne.W.items():
            by_view.setdefault(v, []).append((self.col_marker[m], W))
        for v in self.views:
            U = ne.U[v] + damping * np.diag(np.maximum(np.diag(ne.U[v]), 1e-9))
            U_inv[v] = np.linalg.inv(U)
            for ca, Wa in by_view.get(v, []):
                T = Wa.T @ U_inv[v]
                b[ca : ca + 6] += T @ ne.g_c[v]
                for cb, Wb in by_view[v]:
                    S[ca : ca + 6, cb : cb + 6] -= T @ Wb
        step = np.zeros(self.n_params)
        d_m = np.linalg.solve(S, b) if S.size else np.zeros(0)
        step[: d_m.size] = d_m
        for v in self.views:
            rhs = -ne.g_c[v].copy()
            for ca, W in by_view.get(v, []):
                rhs -= W @ d_m[ca : ca + 6]
            c = self.col_view[v]
            step[c : c + 6] = U_inv[v] @ rhs
        return step, S

    def updated(
        self, markers: dict[int, Pose], cameras: dict[int, Pose], step: F64
    ) -> tuple[dict[int, Pose], dict[int, Pose]]:
        new_markers = dict(markers)
        for m, c in self.col_marker.items():
            new_markers[m] = markers[m].left_update(step[c : c + 6])
        new_cameras = {v: cameras[v].left_update(step[c : c + 6]) for v, c in self.col_view.items()}
        return new_markers, new_cameras


def adjust(
    observations: list[Observation],
    lengths: dict[int, float],
    origin: int,
    markers: dict[int, Pose],
    cameras: dict[int, Pose],
    K: F64,
    D: F64,
) -> BundleResult:
    """Refines `markers` (T_map_O, the origin's held at the identity) and `cameras` (T_C_map
    per view) on `observations`, and gives the uncertainty of each marker's pose."""
    K = np.asarray(K, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64).reshape(-1)
    problem = _Problem(observations, lengths, origin, K, D)
    markers = {m: markers[m] for m in problem.corners_O}
    markers[origin] = Pose(np.eye(3), np.zeros(3))
    cameras = {v: cameras[v] for v in problem.views}
    r, blocks = problem.residuals(markers, cameras, jacobian=True)
    assert blocks is not None
    ne = problem.normal_equations(r, blocks)
    cost = float(r @ r)
    damping = INITIAL_DAMPING
    iterations = 0
    while iterations < MAX_ITERATIONS:
        iterations += 1
        improved = False
        while damping < 1e12:
            try:
                step, _ = problem.solve(ne, damping)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            new_markers, new_cameras = problem.updated(markers, cameras, step)
            new_r, _ = problem.residuals(new_markers, new_cameras, jacobian=False)
            new_cost = float(new_r @ new_r)
            if math.isfinite(new_cost) and new_cost < cost:
                improved = True
                break
            damping *= 10.0
        if not improved:
            break
        gain = (cost - new_cost) / max(cost, 1e-300)
        markers, cameras, cost = new_markers, new_cameras, new_cost
        damping = max(damping / 10.0, 1e-12)
        r, blocks = problem.residuals(markers, cameras, jacobian=True)
        assert blocks is not None
        ne = problem.normal_equations(r, blocks)
        if gain < RELATIVE_TOLERANCE:
            break
    return _result(problem, markers, cameras, r, ne, iterations)


def _result(
    problem: _Problem,
    markers: dict[int, Pose],
    cameras: dict[int, Pose],
    r: F64,
    ne: _Normal,
    iterations: int,
) -> BundleResult:
    n_res = r.size
    dof = max(n_res - problem.n_params, 1)
    variance = float(r @ r) / dof
    # The markers' block of (J^T J)^-1 is the inverse of the cameras' Schur complement.
    _, S = problem.solve(ne, 0.0)
    cov = variance * np.linalg.pinv(S) if S.size else np.zeros((0, 0))
    sigma_t: dict[int, F64] = {}
    sigma_angle: dict[int, float] = {}
    for m in markers:
        if m not in problem.col_marker:
            sigma_t[m], sigma_angle[m] = np.zeros(3), 0.0
            continue
        c = problem.col_marker[m]
        block = cov[c : c + 6, c : c + 6]
        # The marker's position moves by -[t]x d_r + d_t under a left update.
        A = np.hstack([-_skew(markers[m].t), np.eye(3)])
        sigma_t[m] = np.sqrt(np.maximum(np.diag(A @ block @ A.T), 0.0))
        sigma_angle[m] = math.degrees(math.sqrt(max(float(np.trace(block[:3, :3])), 0.0)))
    per_view: dict[int, list[float]] = {}
    for k, o in enumerate(problem.obs):
        per_view.setdefault(o.view, []).extend(r[8 * k : 8 * k + 8].tolist())
    return BundleResult(
        markers=markers,
        cameras=cameras,
        rms_px=math.sqrt(float(r @ r) / (n_res / 2)),
        iterations=iterations,
        sigma_t_m=sigma_t,
        sigma_angle_deg=sigma_angle,
        per_view_rms_px={
            v: math.sqrt(float(np.mean(np.square(e))) * 2.0) for v, e in per_view.items()
        },
    )
