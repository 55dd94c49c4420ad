"""pytest-benchmark of the geometry, homography and pose stage on both backends.

CI runs these once with --benchmark-disable (quick mode), so each also checks its result;
`pytest benches/bench_pose.py --benchmark-enable` gives the timings."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from cfvision.core import load_backend

# The thesis camera and a 0.2 m marker 1.2 m away, tilted 20 deg, seen off-centre.
K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
LENGTH_M = 0.2
_REF = load_backend("rust")
R_TRUE = _REF.matrix_from_euler_zyx(0.1, 0.35, -0.05) @ np.diag([1.0, -1.0, -1.0])
T_TRUE = np.array([0.12, -0.05, 1.2])
_OBJ = np.array([[-0.1, 0.1, 0.0], [0.1, 0.1, 0.0], [0.1, -0.1, 0.0], [-0.1, -0.1, 0.0]])
_CAM = (R_TRUE @ _OBJ.T).T + T_TRUE
NORM = _CAM[:, :2] / _CAM[:, 2:]
CORNERS = _REF.distort_points(NORM, K, D) + np.array(
    [[0.2, -0.1], [-0.15, 0.05], [0.1, 0.2], [-0.05, -0.2]]
)
RVEC = np.array([0.3, -0.8, 2.1])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(a.T @ b)) - 1.0) / 2.0)))


def test_bench_wrap_angle(benchmark: Any, core: ModuleType) -> None:
    assert benchmark(core.wrap_angle, 7.0) == pytest.approx(7.0 - 2 * math.pi)


def test_bench_matrix_from_rodrigues(benchmark: Any, core: ModuleType) -> None:
    r = benchmark(core.matrix_from_rodrigues, RVEC)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)


def test_bench_rodrigues_from_matrix(benchmark: Any, core: ModuleType) -> None:
    rot = _REF.matrix_from_rodrigues(RVEC)
    np.testing.assert_allclose(benchmark(core.rodrigues_from_matrix, rot), RVEC, atol=1e-12)


def test_bench_euler_zyx_from_matrix(benchmark: Any, core: ModuleType) -> None:
    rot = _REF.matrix_from_euler_zyx(0.4, -0.3, 1.2)
    np.testing.assert_allclose(benchmark(core.euler_zyx_from_matrix, rot), (0.4, -0.3, 1.2))


def test_bench_matrix_from_euler_zyx(benchmark: Any, core: ModuleType) -> None:
    r = benchmark(core.matrix_from_euler_zyx, 0.4, -0.3, 1.2)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_bench_undistort_corners(benchmark: Any, core: ModuleType) -> None:
    exact = _REF.distort_points(NORM, K, D)
    np.testing.assert_allclose(benchmark(core.undistort_points, exact, K, D), NORM, atol=1e-12)


def test_bench_distort_corners(benchmark: Any, core: ModuleType) -> None:
    px = benchmark(core.distort_points, NORM, K, D)
    assert np.abs(px - CORNERS).max() < 0.3


def test_bench_homography_dlt(benchmark: Any, core: ModuleType) -> None:
    h = benchmark(core.homography_dlt, _OBJ[:, :2], CORNERS)
    p = (h @ np.column_stack([_OBJ[:, :2], np.ones(4)]).T).T
    np.testing.assert_allclose(p[:, :2] / p[:, 2:], CORNERS, atol=1e-8)


def test_bench_solve_square_pose(benchmark: Any, core: ModuleType) -> None:
    best, other = benchmark(core.solve_square_pose, CORNERS, K, D, LENGTH_M)
    assert best.reprojection_error_px < 0.3 < other.reprojection_error_px
    assert angle_between(best.rotation, R_TRUE) < 0.05
    assert np.linalg.norm(best.tvec - T_TRUE) < 0.01


def test_bench_pose_from_homography(benchmark: Any, core: ModuleType) -> None:
    sol = benchmark(core.pose_from_homography, CORNERS, K, D, LENGTH_M)
    assert angle_between(sol.rotation, R_TRUE) < 0.1
    assert np.linalg.norm(sol.tvec - T_TRUE) < 0.03


def test_bench_select_pose(benchmark: Any, core: ModuleType) -> None:
    sols = core.solve_square_pose(CORNERS, K, D, LENGTH_M)
    index, ambiguous = benchmark(core.select_pose, sols, R_TRUE)
    assert angle_between(sols[index].rotation, R_TRUE) < 0.05
    assert not ambiguous
