"""Rust core vs pure-Python twin on random cases (hypothesis): geometry, lens model, DLT,
IPPE, the homography decomposition and select_pose agree to 1e-9 relative (with an absolute
floor for values near 0), and fail on the same inputs with the same kind of error.

Edge cases are drawn on purpose: near-fronto-parallel and strongly tilted markers, tiny and
far markers, the high-distortion thesis lens (120-140 deg, with skew), lenses drawn at random
(some fold inside the image), rotations near 0 and pi, gimbal lock."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from cfvision.core import load_backend

RUST = load_backend("rust")
PY = load_backend("python")

RTOL = 1e-9


def examples(n: int) -> settings:
    """Hypothesis settings for n examples (no deadline: timing is not what is tested)."""
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
FIXED_LENSES = [
    (THESIS_K, THESIS_D),
    (np.array([[248.1442, 0.0, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]]), THESIS_D),
    (np.array([[600.0, 0.0, 320.0], [0.0, 590.0, 240.0], [0.0, 0.0, 1.0]]), np.zeros(5)),
    (
        np.array([[450.0, 0.3, 330.0], [0.0, 452.0, 236.0], [0.0, 0.0, 1.0]]),
        np.array([-0.28, 0.09, 0.0012, -0.0009, -0.012]),
    ),
]


def outcome(fn: Callable[..., Any], *args: Any) -> Any:
    """The result, or the ValueError/TypeError raised (anything else propagates)."""
    try:
        return fn(*args)
    except (ValueError, TypeError) as err:
        return err


def assert_same_failure(a: Any, b: Any) -> bool:
    """True if both failed, after checking they failed alike (kind and argument named)."""
    failed_a, failed_b = isinstance(a, Exception), isinstance(b, Exception)
    assert failed_a == failed_b, (a, b)
    if failed_a:
        assert isinstance(a, ValueError) == isinstance(b, ValueError), (a, b)
        assert str(a).split(":")[0] == str(b).split(":")[0], (a, b)
    return failed_a


def close(a: Any, b: Any, floor: float) -> None:
    """1e-9 relative, with an absolute floor `floor` for entries near 0."""
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=RTOL, atol=floor)


def same_solution(a: Any, b: Any) -> None:
    close(a.rotation, b.rotation, 1e-12)
    close(a.rvec, b.rvec, 1e-12)
    close(a.tvec, b.tvec, 1e-12 * max(1.0, float(np.linalg.norm(a.tvec))))
    close(a.reprojection_error_px, b.reprojection_error_px, 1e-9)


# --- strategies -------------------------------------------------------------------------------
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def rvecs(draw: st.DrawFn) -> np.ndarray:
    axis = np.array(draw(st.tuples(*[st.floats(-1, 1)] * 3)))
    assume(np.linalg.norm(axis) > 1e-3)
    axis /= np.linalg.norm(axis)
    angle = draw(
        st.one_of(
            st.floats(0, math.pi),
            st.floats(0, 1e-5),
            st.floats(math.pi - 1e-5, math.pi),
            st.sampled_from([0.0, 1e-4, math.pi / 2, math.pi]),
        )
    )
    return axis * angle


@st.composite
def lenses(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    if draw(st.booleans()):
        return draw(st.sampled_from(FIXED_LENSES))
    fx = draw(st.floats(150, 900))
    k = np.array(
        [
            [fx, draw(st.floats(-1, 1)), draw(st.floats(280, 360))],
            [0.0, fx * draw(st.floats(0.95, 1.05)), draw(st.floats(200, 280))],
            [0.0, 0.0, 1.0],
        ]
    )
    d = np.array(
        [
            draw(st.floats(-0.4, 0.3)),
            draw(st.floats(-0.3, 0.3)),
            draw(st.floats(-0.005, 0.005)),
            draw(st.floats(-0.005, 0.005)),
            draw(st.floats(-0.1, 0.1)),
        ]
    )
    return k, d


TILT = st.one_of(
    st.floats(-1.3, 1.3),  # up to about 75 deg
    st.floats(-1e-4, 1e-4),  # near fronto-parallel
    st.sampled_from([0.0, 1e-9, -1e-7]),
    st.floats(1.2, 1.4),  # strong tilt
)


@st.composite
def marker_views(draw: st.DrawFn) -> dict[str, Any]:
    """A square marker in front of a lens, its (noisy) distorted corners and a reference."""
    k, d = draw(lenses())
    length = draw(st.one_of(st.floats(0.05, 0.5), st.floats(0.01, 0.05), st.just(0.2)))
    z = draw(st.one_of(st.floats(0.15, 3.0), st.floats(3.0, 6.0)))
    u, v = draw(st.floats(-0.6, 0.6)), draw(st.floats(-0.45, 0.45))
    yaw, pitch, roll = draw(TILT), draw(TILT), draw(st.floats(-math.pi, math.pi))
    # The marker faces the camera (its z toward it), turned by roll about the optical axis.
    r = RUST.matrix_from_euler_zyx(roll, yaw, pitch) @ np.diag([1.0, -1.0, -1.0])
    t = np.array([u * z, v * z, z])
    h = length / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    cam = (r @ obj.T).T + t
    assume(bool(np.all(cam[:, 2] > 1e-3)))
    corners = RUST.distort_points(cam[:, :2] / cam[:, 2:], k, d)
    noise = draw(st.one_of(st.just(0.0), st.floats(0.0, 1.0)))
    offsets = np.array(draw(st.lists(st.floats(-1, 1), min_size=8, max_size=8))).reshape(4, 2)
    reference = RUST.matrix_from_rodrigues(draw(rvecs())) if draw(st.booleans()) else r
    return {
        "corners": corners + noise * offsets,
        "k": k,
        "d": d,
        "length": length,
        "reference": reference if draw(st.booleans()) else None,
        "threshold": draw(st.sampled_from([0.0, 0.3, 0.6, 0.9, 1.0])),
    }


# --- tests ------------------------------------------------------------------------------------
@examples(600)
@given(rvec=rvecs(), angle=st.one_of(finite, st.floats(-1e12, 1e12)))
def test_rotation_parity(rvec: np.ndarray, angle: float) -> None:
    assert RUST.wrap_angle(angle) == PY.wrap_angle(angle)
    rot_rust, rot_py = RUST.matrix_from_rodrigues(rvec), PY.matrix_from_rodrigues(rvec)
    close(rot_rust, rot_py, 1e-15)
    close(RUST.rodrigues_from_matrix(rot_rust), PY.rodrigues_from_matrix(rot_rust), 1e-12)
    close(RUST.euler_zyx_from_matrix(rot_rust), PY.euler_zyx_from_matrix(rot_rust), 1e-12)
    yaw, pitch, roll = (float(a) for a in rvec)
    close(
        RUST.matrix_from_euler_zyx(yaw, pitch, roll),
        PY.matrix_from_euler_zyx(yaw, pitch, roll),
        1e-15,
    )
    # Exactly at gimbal lock.
    locked = RUST.matrix_from_euler_zyx(yaw, math.copysign(math.pi / 2, pitch), roll)
    close(RUST.euler_zyx_from_matrix(locked), PY.euler_zyx_from_matrix(locked), 1e-12)


@examples(600)
@given(
    lens=lenses(),
    pts=st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-0.9, 0.9)), min_size=1, max_size=12),
)
def test_lens_parity(lens: tuple[np.ndarray, np.ndarray], pts: list[tuple[float, float]]) -> None:
    k, d = lens
    norm = np.array(pts)
    px_rust, px_py = RUST.distort_points(norm, k, d), PY.distort_points(norm, k, d)
    close(px_rust, px_py, 1e-9)
    back_rust = outcome(RUST.undistort_points, px_rust, k, d)
    back_py = outcome(PY.undistort_points, px_rust, k, d)
    if not assert_same_failure(back_rust, back_py):
        close(back_rust, back_py, 1e-12)


def _dlt_conditioning(src: npt.NDArray[np.float64], dst: npt.NDArray[np.float64]) -> float:
    """sv[0] / sv[7] of the Hartley-normalised DLT matrix of the pairs: how far a rounding in
    it moves the homography (two SVDs agree to about eps times this)."""

    def normalised(p: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        d = p - p.mean(axis=0)
        out: npt.NDArray[np.float64] = d * (
            math.sqrt(2.0) / float(np.mean(np.hypot(d[:, 0], d[:, 1])))
        )
        return out

    rows = []
    for (x, y), (u, v) in zip(normalised(src), normalised(dst), strict=True):
        rows += [[0, 0, 0, -x, -y, -1, v * x, v * y, v], [x, y, 1, 0, 0, 0, -u * x, -u * y, -u]]
    sv = np.linalg.svd(np.asarray(rows, dtype=np.float64), compute_uv=False)
    return float(sv[0] / sv[7])


@examples(500)
@given(
    n=st.integers(4, 12),
    seed=st.integers(0, 2**32 - 1),
    spread=st.sampled_from([1.0, 50.0, 500.0]),
    noise=st.sampled_from([0.0, 0.01, 1.0]),
    degenerate=st.sampled_from(["none", "none", "collinear", "three-collinear", "repeated"]),
)
# Four nearly collinear points (found by CI's run): a fixed 1e-12 tolerance failed there.
@example(n=4, seed=7495, spread=1.0, noise=0.0, degenerate="none")
def test_homography_parity(n: int, seed: int, spread: float, noise: float, degenerate: str) -> None:
    rng = np.random.default_rng(seed)
    src = rng.uniform(0, spread, size=(n, 2))
    if degenerate == "collinear":
        src[:, 1] = 0.5 * src[:, 0] + 3.0
    elif degenerate == "three-collinear":
        src[2] = 0.5 * (src[0] + src[1])
    elif degenerate == "repeated":
        src[1] = src[0]
    # A random homography with entries scaled to the point spread.
    units = np.array([[1, 1, spread], [1, 1, spread], [1 / spread, 1 / spread, 0]])
    h = np.eye(3) + rng.normal(0, 0.2, size=(3, 3)) * units
    p = (h @ np.column_stack([src, np.ones(n)]).T).T
    assume(bool(np.all(np.abs(p[:, 2]) > 0.1)))
    dst = p[:, :2] / p[:, 2:] + rng.normal(0, noise, size=(n, 2))
    h_rust, h_py = outcome(RUST.homography_dlt, src, dst), outcome(PY.homography_dlt, src, dst)
    if not assert_same_failure(h_rust, h_py):
        # Two SVD implementations: compare against the scale of each row (rows mix units),
        # within what a rounding moves the solution by (four nearly collinear points make the
        # null vector sensitive: seed 7495 differed by 0.4 eps times the conditioning).
        scale = np.abs(h_rust).max(axis=1, keepdims=True)
        atol = max(1e-12, 4.0 * np.finfo(float).eps * _dlt_conditioning(src, dst))
        np.testing.assert_allclose(h_rust / scale, h_py / scale, rtol=RTOL, atol=atol)


@examples(1500)
@given(view=marker_views())
def test_square_pose_parity(view: dict[str, Any]) -> None:
    args = (view["corners"], view["k"], view["d"], view["length"])
    sols_rust, sols_py = (
        outcome(RUST.solve_square_pose, *args),
        outcome(PY.solve_square_pose, *args),
    )
    if assert_same_failure(sols_rust, sols_py):
        return
    assert len(sols_rust) == len(sols_py) == 2
    for a, b in zip(sols_rust, sols_py, strict=True):
        same_solution(a, b)
    ref, thr = view["reference"], view["threshold"]
    assert RUST.select_pose(sols_rust, ref, thr) == PY.select_pose(sols_py, ref, thr)
    classic_rust = outcome(RUST.pose_from_homography, *args)
    classic_py = outcome(PY.pose_from_homography, *args)
    assert not assert_same_failure(classic_rust, classic_py)
    # The nearest rotation comes from two SVD implementations: 1e-9 relative still holds.
    close(classic_rust.rotation, classic_py.rotation, 1e-11)
    close(classic_rust.tvec, classic_py.tvec, 1e-11 * float(np.linalg.norm(classic_py.tvec)))
    close(classic_rust.reprojection_error_px, classic_py.reprojection_error_px, 1e-8)


@examples(300)
@given(
    rvs=st.lists(rvecs(), min_size=1, max_size=4),
    errors=st.lists(
        st.one_of(st.floats(0, 10), st.sampled_from([0.0, 1.0, math.inf])), min_size=4, max_size=4
    ),
    reference=st.one_of(st.none(), rvecs()),
    threshold=st.one_of(st.floats(0, 1), st.sampled_from([0.0, 0.6, 1.0, 1.5, -0.1])),
)
def test_select_pose_parity(
    rvs: list[np.ndarray], errors: list[float], reference: np.ndarray | None, threshold: float
) -> None:
    def solutions(core: Any) -> list[Any]:
        return [
            core.PoseSolution(rv, np.array([0.0, 0.0, 1.0]), RUST.matrix_from_rodrigues(rv), e)
            for rv, e in zip(rvs, errors, strict=False)
        ]

    ref = None if reference is None else RUST.matrix_from_rodrigues(reference)
    a = outcome(RUST.select_pose, solutions(RUST), ref, threshold)
    b = outcome(PY.select_pose, solutions(PY), ref, threshold)
    if not assert_same_failure(a, b):
        assert a == b
