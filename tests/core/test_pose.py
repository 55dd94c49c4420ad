"""Homography and planar pose on both backends against OpenCV (findHomography method 0,
solvePnPGeneric with SOLVEPNP_IPPE_SQUARE for both solutions) and against exact synthetic
poses; the ambiguity rule of select_pose; and every kind of bad input."""

from __future__ import annotations

import contextlib
import math
from types import ModuleType

import cv2
import numpy as np
import pytest

from cfvision.core import load_backend

RUST = load_backend("rust")
PY = load_backend("python")

THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
NO_SKEW_K = np.array([[248.1442, 0.0, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
ZERO_D = np.zeros(5)
MARKER_M = 0.2
# Marker corners in OpenCV's IPPE_SQUARE order, and the marker facing the camera.
FACING = np.diag([1.0, -1.0, -1.0])


def object_points(length: float) -> np.ndarray:
    h = length / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def rot(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R_cam_marker of a marker facing the camera, turned by (yaw, pitch, roll) about the
    camera's z, y, x axes."""
    rvec = np.array([roll, 0.0, 0.0])
    rx, _ = cv2.Rodrigues(rvec)
    ry, _ = cv2.Rodrigues(np.array([0.0, pitch, 0.0]))
    rz, _ = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))
    return rz @ ry @ rx @ FACING


def project(r: np.ndarray, t: np.ndarray, k: np.ndarray, d: np.ndarray, length: float):
    cam = (r @ object_points(length).T).T + t
    norm = cam[:, :2] / cam[:, 2:]
    return RUST.distort_points(norm, k, d)


POSES = [
    (rot(0.1, 0.4, -0.2), np.array([0.05, -0.02, 1.0])),
    (rot(-0.3, -0.6, 0.1), np.array([-0.2, 0.1, 2.5])),
    (rot(1.2, 0.2, 0.5), np.array([0.1, 0.15, 0.6])),
    (rot(0.0, 0.05, 0.02), np.array([0.0, 0.0, 3.0])),
    (rot(2.5, -1.0, -0.3), np.array([0.3, -0.2, 1.5])),
]


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


# --- homography -------------------------------------------------------------------------------
def test_homography_matches_find_homography_on_exact_data(core: ModuleType) -> None:
    rng = np.random.default_rng(5)
    truth = np.array([[1.1, 0.2, 40.0], [-0.1, 0.95, 25.0], [4e-4, -3e-4, 1.0]])
    for n in [4, 5, 8, 20]:
        src = rng.uniform(0, 500, size=(n, 2))
        dst_h = (truth @ np.column_stack([src, np.ones(n)]).T).T
        dst = dst_h[:, :2] / dst_h[:, 2:]
        ours = core.homography_dlt(src, dst)
        ref, _ = cv2.findHomography(src, dst, 0)
        assert ours[2, 2] == 1.0
        np.testing.assert_allclose(ours, truth, rtol=1e-9, atol=1e-12)
        # findHomography works in float32 internally: it agrees to about 1e-6 only.
        np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-8)


def transfer_rms(h: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
    p = (h @ np.column_stack([src, np.ones(len(src))]).T).T
    return float(np.sqrt(np.mean(np.sum((p[:, :2] / p[:, 2:] - dst) ** 2, axis=1))))


def test_homography_on_noisy_data_is_close_to_opencv(core: ModuleType) -> None:
    # With N > 4 noisy points findHomography (method 0) refines the DLT by minimising the
    # transfer error; the DLT minimises the algebraic error, so it is close but not better.
    rng = np.random.default_rng(6)
    truth = np.array([[0.9, -0.1, 100.0], [0.15, 1.05, 50.0], [2e-4, 1e-4, 1.0]])
    src = rng.uniform(0, 400, size=(30, 2))
    dst_h = (truth @ np.column_stack([src, np.ones(30)]).T).T
    dst = dst_h[:, :2] / dst_h[:, 2:] + rng.normal(0, 0.5, size=(30, 2))
    ours = core.homography_dlt(src, dst)
    ref, _ = cv2.findHomography(src, dst, 0)
    rms_ours, rms_ref = transfer_rms(ours, src, dst), transfer_rms(ref, src, dst)
    assert rms_ref * (1 - 1e-6) <= rms_ours <= 1.05 * rms_ref
    np.testing.assert_allclose(ours, ref, rtol=2e-2, atol=1e-5)


def test_homography_rejects_degenerate_input(core: ModuleType) -> None:
    quad = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    with pytest.raises(ValueError, match="src: degenerate input: points are collinear"):
        core.homography_dlt(line, quad)
    with pytest.raises(ValueError, match="dst: degenerate input: points are collinear"):
        core.homography_dlt(quad, line)
    with pytest.raises(ValueError, match="src: degenerate input: all points coincide"):
        core.homography_dlt(np.ones((4, 2)), quad)
    three_in_line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="src: degenerate input"):
        core.homography_dlt(three_in_line, quad)
    with pytest.raises(ValueError, match="src: need at least 4 point pairs"):
        core.homography_dlt(quad[:3], quad[:3])
    with pytest.raises(ValueError, match="dst: expected as many points as src"):
        core.homography_dlt(quad, np.vstack([quad, quad]))
    with pytest.raises(ValueError, match="src: expected shape"):
        core.homography_dlt(np.zeros((4, 3)), quad)
    with pytest.raises(TypeError, match="dst"):
        core.homography_dlt(quad, quad.tolist())
    with pytest.raises(ValueError, match="dst: must be finite"):
        core.homography_dlt(quad, quad * np.array([1.0, math.nan]))


# --- IPPE -------------------------------------------------------------------------------------
def opencv_ippe(corners: np.ndarray, k: np.ndarray, d: np.ndarray | None, length: float):
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
        object_points(length), corners, k, d, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    assert n == 2
    return [
        (cv2.Rodrigues(rv)[0], tv.ravel(), float(e))
        for rv, tv, e in zip(rvecs, tvecs, errs.ravel(), strict=True)
    ]


def assert_same_solutions(ours: list, ref: list, atol: float) -> None:
    """Both solution sets agree; the pairing is by rotation (the order may differ when the
    errors are nearly equal)."""
    for r_ref, t_ref, _ in ref:
        match = min(ours, key=lambda s: float(np.abs(s.rotation - r_ref).max()))
        np.testing.assert_allclose(match.rotation, r_ref, rtol=0, atol=atol)
        np.testing.assert_allclose(match.tvec, t_ref, rtol=0, atol=atol)


def test_ippe_matches_opencv_without_distortion(core: ModuleType) -> None:
    rng = np.random.default_rng(7)
    for r, t in POSES:
        corners = project(r, t, NO_SKEW_K, ZERO_D, MARKER_M) + rng.normal(0, 0.3, (4, 2))
        ours = core.solve_square_pose(corners, NO_SKEW_K, ZERO_D, MARKER_M)
        ref = opencv_ippe(corners, NO_SKEW_K, ZERO_D, MARKER_M)
        assert len(ours) == 2
        assert_same_solutions(ours, ref, atol=1e-9)
        # Our error is the RMS corner distance; OpenCV's is per coordinate (a factor sqrt 2).
        for s in ours:
            r_ref = [e for rr, _, e in ref if np.abs(rr - s.rotation).max() < 1e-6]
            assert s.reprojection_error_px == pytest.approx(math.sqrt(2) * r_ref[0], rel=1e-5)
        assert ours[0].reprojection_error_px <= ours[1].reprojection_error_px


def test_ippe_matches_opencv_on_the_thesis_lens(core: ModuleType) -> None:
    # OpenCV undistorts corners with only 5 fixed iterations; give it our (converged)
    # normalised corners with K = I so that the comparison is of the pose math alone.
    rng = np.random.default_rng(8)
    for r, t in POSES:
        corners = project(r, t, THESIS_K, THESIS_D, MARKER_M) + rng.normal(0, 0.3, (4, 2))
        ours = core.solve_square_pose(corners, THESIS_K, THESIS_D, MARKER_M)
        norm = core.undistort_points(corners, THESIS_K, THESIS_D)
        ref = opencv_ippe(norm, np.eye(3), None, MARKER_M)
        assert_same_solutions(ours, ref, atol=1e-9)


def test_ippe_recovers_exact_poses(core: ModuleType) -> None:
    for k in (THESIS_K, NO_SKEW_K):
        for r, t in POSES:
            corners = project(r, t, k, THESIS_D, MARKER_M)
            best, other = core.solve_square_pose(corners, k, THESIS_D, MARKER_M)
            np.testing.assert_allclose(best.rotation, r, atol=1e-9)
            np.testing.assert_allclose(best.tvec, t, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(cv2.Rodrigues(best.rvec)[0], r, atol=1e-9)
            assert best.reprojection_error_px < 1e-8
            assert other.reprojection_error_px > best.reprojection_error_px
            for s in (best, other):
                np.testing.assert_allclose(s.rotation.T @ s.rotation, np.eye(3), atol=1e-12)
                assert np.linalg.det(s.rotation) == pytest.approx(1.0, abs=1e-12)
                assert s.tvec[2] > 0


def test_pose_from_homography_recovers_exact_poses(core: ModuleType) -> None:
    for r, t in POSES:
        corners = project(r, t, THESIS_K, THESIS_D, MARKER_M)
        sol = core.pose_from_homography(corners, THESIS_K, THESIS_D, MARKER_M)
        np.testing.assert_allclose(sol.rotation, r, atol=1e-9)
        np.testing.assert_allclose(sol.tvec, t, rtol=1e-9, atol=1e-12)
        assert sol.reprojection_error_px < 1e-8


def test_pose_from_homography_on_noisy_corners_is_near_ippe(core: ModuleType) -> None:
    rng = np.random.default_rng(9)
    for r, t in POSES[:3]:
        corners = project(r, t, THESIS_K, THESIS_D, MARKER_M) + rng.normal(0, 0.3, (4, 2))
        sol = core.pose_from_homography(corners, THESIS_K, THESIS_D, MARKER_M)
        best = core.solve_square_pose(corners, THESIS_K, THESIS_D, MARKER_M)[0]
        np.testing.assert_allclose(sol.rotation.T @ sol.rotation, np.eye(3), atol=1e-12)
        assert np.linalg.norm(sol.tvec - t) < 0.05 * np.linalg.norm(t)
        assert np.linalg.norm(sol.tvec - best.tvec) < 0.05 * np.linalg.norm(t)
        assert angle_between(sol.rotation, r) < 0.2
        assert sol.tvec[2] > 0


def test_solutions_are_frozen_and_typed(core: ModuleType) -> None:
    r, t = POSES[0]
    sol = core.solve_square_pose(project(r, t, THESIS_K, THESIS_D, 0.2), THESIS_K, THESIS_D, 0.2)
    s = sol[0]
    assert s.rvec.shape == (3,) and s.tvec.shape == (3,) and s.rotation.shape == (3, 3)
    assert all(a.dtype == np.float64 for a in (s.rvec, s.tvec, s.rotation))
    assert isinstance(s.reprojection_error_px, float)
    with pytest.raises(AttributeError):
        s.tvec = np.zeros(3)  # type: ignore[misc]
    # A caller cannot change a solution through the arrays it was given (Rust hands out
    # copies, the twin read-only views).
    with contextlib.suppress(ValueError):
        s.tvec[0] = 5.0
    assert s.tvec[0] == pytest.approx(t[0])


def test_pose_rejects_bad_input(core: ModuleType) -> None:
    good = np.array([[300.0, 240.0], [340.0, 240.0], [340.0, 280.0], [300.0, 280.0]])
    for fn in (core.solve_square_pose, core.pose_from_homography):
        fn(good, THESIS_K, THESIS_D, MARKER_M)
        for length in (0.0, -0.2, math.inf, math.nan):
            with pytest.raises(ValueError, match="marker_length_m"):
                fn(good, THESIS_K, THESIS_D, length)
        with pytest.raises(TypeError, match="marker_length_m"):
            fn(good, THESIS_K, THESIS_D, "0.2")
        with pytest.raises(TypeError, match="corners_px"):
            fn(good.tolist(), THESIS_K, THESIS_D, MARKER_M)
        with pytest.raises(TypeError, match="corners_px"):
            fn(good.astype(np.float32), THESIS_K, THESIS_D, MARKER_M)
        with pytest.raises(ValueError, match="corners_px: expected shape"):
            fn(good[:3], THESIS_K, THESIS_D, MARKER_M)
        with pytest.raises(ValueError, match="corners_px: must be finite"):
            fn(good + np.array([0.0, math.inf]), THESIS_K, THESIS_D, MARKER_M)
        cases = {
            "coincide": np.array([good[0], good[0], good[2], good[3]]),
            "collinear": np.array([[300.0, 240.0], [320.0, 240.0], [340.0, 240.0], good[3]]),
            "convex": np.array([good[0], good[2], good[1], good[3]]),
            "zero-area": np.array([[300.0, 240.0], [310.0, 250.0], [320.0, 260.0], [330, 270]]),
            "all-equal": np.array([good[0]] * 4),
        }
        for why, corners in cases.items():
            expect = "collinear" if why == "zero-area" else why
            expect = "coincide" if why == "all-equal" else expect
            with pytest.raises(ValueError, match=f"corners_px: degenerate input: .*{expect}"):
                fn(corners, THESIS_K, THESIS_D, MARKER_M)
        singular = THESIS_K.copy()
        singular[0, 0] = 0.0
        with pytest.raises(ValueError, match="camera_matrix: singular matrix"):
            fn(good, singular, THESIS_D, MARKER_M)
        with pytest.raises(ValueError, match="dist_coeffs"):
            fn(good, THESIS_K, np.zeros((1, 5)), MARKER_M)
        # A corner in the frame corner of the thesis lens has no undistorted preimage.
        corner = good.copy()
        corner[0] = [2.0, 2.0]
        with pytest.raises(ValueError, match=r"corners_px: point 0 .* cannot be undistorted"):
            fn(corner, THESIS_K, THESIS_D, MARKER_M)
        # Absurd but finite numbers end in a ValueError, not a panic.
        with pytest.raises(ValueError, match="corners_px"):
            fn(good * 1e300, THESIS_K, THESIS_D, MARKER_M)


# --- select_pose ------------------------------------------------------------------------------
def solution(core: ModuleType, r: np.ndarray, err: float):
    return core.PoseSolution(cv2.Rodrigues(r)[0].ravel(), np.array([0.0, 0.0, 1.0]), r, err)


def test_select_pose_rules(core: ModuleType) -> None:
    ra, rb = rot(0.0, 0.3, 0.0), rot(0.0, -0.3, 0.0)
    clear = [solution(core, ra, 0.1), solution(core, rb, 1.0)]
    close = [solution(core, ra, 0.9), solution(core, rb, 1.0)]
    # A clear winner by error, whatever the reference says.
    assert core.select_pose(clear, rb) == (0, False)
    # Close errors: ambiguous; the reference decides; without one, the lower error.
    assert core.select_pose(close, rb) == (1, True)
    assert core.select_pose(close, ra) == (0, True)
    assert core.select_pose(close) == (0, True)
    assert core.select_pose(close, None, 0.95) == (0, False)
    # The threshold is on best/second: 0.9 > 0.6 is ambiguous, 0.1 is not.
    assert core.select_pose(clear, rb, ratio_threshold=0.05) == (1, True)
    # Unsorted input, equal errors, one solution.
    assert core.select_pose(close[::-1]) == (1, True)
    assert core.select_pose([solution(core, ra, 0.0), solution(core, rb, 0.0)], rb) == (1, True)
    assert core.select_pose(close[:1], rb) == (0, False)
    # Nearest by geodesic angle: a reference slightly off rb still picks rb.
    near_b = cv2.Rodrigues(np.array([0.05, 0.0, 0.0]))[0] @ rb
    assert angle_between(near_b, rb) < angle_between(near_b, ra)
    assert core.select_pose(close, near_b) == (1, True)


def test_select_pose_on_real_ippe_output(core: ModuleType) -> None:
    # A small, far, slightly tilted marker: with 0.3 px corner noise the lower-error IPPE
    # solution is the flipped one about 45 % of the time. With the true rotation as the
    # reference, select_pose must take the nearest solution whenever it calls the pair
    # ambiguous, and so flip far less often than "lowest error wins".
    rng = np.random.default_rng(10)
    r, t = rot(0.0, 0.15, 0.0), np.array([0.0, 0.0, 4.0])
    flips_lowest = flips_selected = ambiguous_count = 0
    for _ in range(100):
        corners = project(r, t, THESIS_K, THESIS_D, MARKER_M) + rng.normal(0, 0.3, (4, 2))
        sols = core.solve_square_pose(corners, THESIS_K, THESIS_D, MARKER_M)
        nearest = min(range(2), key=lambda i: angle_between(sols[i].rotation, r))
        index, ambiguous = core.select_pose(sols, r)
        if ambiguous:
            assert index == nearest
            ambiguous_count += 1
        else:
            assert index == 0
        flips_lowest += nearest != 0
        flips_selected += nearest != index
    assert flips_lowest > 30
    assert ambiguous_count > 50
    assert flips_selected < flips_lowest / 3


def test_select_pose_rejects_bad_input(core: ModuleType) -> None:
    r = rot(0.0, 0.3, 0.0)
    sols = [solution(core, r, 0.5), solution(core, r, 0.6)]
    with pytest.raises(ValueError, match="solutions: need at least one"):
        core.select_pose([])
    with pytest.raises(TypeError, match="solutions"):
        core.select_pose(5)
    with pytest.raises(TypeError, match="solutions: element 1"):
        core.select_pose([sols[0], "pose"])
    other = PY if core is RUST else RUST
    with pytest.raises(TypeError, match="solutions: element 0"):
        core.select_pose([solution(other, r, 0.5)])
    with pytest.raises(ValueError, match="ratio_threshold"):
        core.select_pose(sols, None, 1.5)
    with pytest.raises(ValueError, match="ratio_threshold"):
        core.select_pose(sols, None, math.nan)
    with pytest.raises(ValueError, match="reference_rotation: not a rotation"):
        core.select_pose(sols, r * 2.0)
    with pytest.raises(ValueError, match="reference_rotation"):
        core.select_pose(sols, np.eye(2))
    with pytest.raises(TypeError, match="reference_rotation"):
        core.select_pose(sols, r.tolist())
    # The PoseSolution constructor checks its arguments too.
    with pytest.raises(ValueError, match="reprojection_error_px"):
        core.PoseSolution(np.zeros(3), np.zeros(3), np.eye(3), -1.0)
    with pytest.raises(ValueError, match="reprojection_error_px"):
        core.PoseSolution(np.zeros(3), np.zeros(3), np.eye(3), math.nan)
    with pytest.raises(ValueError, match="rotation: not a rotation"):
        core.PoseSolution(np.zeros(3), np.zeros(3), np.eye(3) * 3, 0.0)
    with pytest.raises(ValueError, match="tvec"):
        core.PoseSolution(np.zeros(3), np.zeros(2), np.eye(3), 0.0)
    with pytest.raises(TypeError, match="rvec"):
        core.PoseSolution([0.0, 0.0, 0.0], np.zeros(3), np.eye(3), 0.0)
    assert (
        core.PoseSolution(np.zeros(3), np.zeros(3), np.eye(3), math.inf).reprojection_error_px
        == math.inf
    )
