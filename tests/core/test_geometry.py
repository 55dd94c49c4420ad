"""Geometry on both backends against independent references: cv2.Rodrigues, products of the
elementary rotations (thesis eqs. 3.9-3.12), cv2.undistortPoints run to convergence and
cv2.projectPoints; plus the gimbal-lock cases (thesis 3.18/3.19) and every kind of bad input."""

from __future__ import annotations

import math
from types import ModuleType

import cv2
import numpy as np
import pytest

from cfvision.core import load_backend

RUST = load_backend("rust")
PY = load_backend("python")

# The thesis calibration (640x480, a 120-140 deg lens): K with skew, (k1, k2, p1, p2, k3).
THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
# An ordinary lens for the cv2 comparisons at full precision.
NORMAL_K = np.array([[600.0, 0.0, 320.0], [0.0, 590.0, 240.0], [0.0, 0.0, 1.0]])
NORMAL_D = np.array([-0.12, 0.03, 0.001, -0.0007, -0.002])
# cv2.undistortPoints by default stops after 5 iterations; these run it to convergence.
CV_CONVERGED = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-13)


def rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def ry(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rx(a: float) -> np.ndarray:
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def random_rvecs(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [rng.uniform(0, math.pi, n - 8), [0.0, 1e-12, 1e-7, 1e-4, 2e-4, 1.0, math.pi - 1e-7, 3.1]]
    )
    return [a * t for a, t in zip(axes, angles, strict=True)]


# --- wrap_angle -------------------------------------------------------------------------------
def test_wrap_angle_range_and_values(core: ModuleType) -> None:
    assert core.wrap_angle(math.pi) == -math.pi
    assert core.wrap_angle(-math.pi) == -math.pi
    assert core.wrap_angle(0.0) == 0.0
    assert core.wrap_angle(-1e-300) == -1e-300
    for a in np.linspace(-40.0, 40.0, 801):
        w = core.wrap_angle(float(a))
        assert -math.pi <= w < math.pi
        # Same direction as the input angle (independent of how it is computed).
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)
    assert core.wrap_angle(7) == pytest.approx(7 - 2 * math.pi, abs=1e-15)


def test_wrap_angle_rejects_bad_input(core: ModuleType) -> None:
    with pytest.raises(ValueError, match="angle_rad"):
        core.wrap_angle(math.inf)
    with pytest.raises(ValueError, match="angle_rad"):
        core.wrap_angle(math.nan)
    with pytest.raises(TypeError, match="angle_rad"):
        core.wrap_angle("1.0")


# --- Rodrigues --------------------------------------------------------------------------------
def test_rodrigues_matches_opencv(core: ModuleType) -> None:
    rng = np.random.default_rng(1)
    for rvec in random_rvecs(rng, 200):
        ref, _ = cv2.Rodrigues(rvec)
        rot = core.matrix_from_rodrigues(rvec)
        assert rot.shape == (3, 3) and rot.dtype == np.float64
        np.testing.assert_allclose(rot, ref, rtol=0, atol=1e-14)
        back = core.rodrigues_from_matrix(ref)
        angle = float(np.linalg.norm(rvec))
        if 1e-5 < angle < math.pi - 1e-6:
            # Away from pi the vector is unique. (Below ~1e-5 rad cv2.Rodrigues returns 0.)
            np.testing.assert_allclose(back, cv2.Rodrigues(ref)[0].ravel(), rtol=0, atol=1e-12)
        if angle < math.pi - 1e-6:
            np.testing.assert_allclose(back, rvec, rtol=0, atol=1e-12)
        else:
            # At pi, r and -r are the same rotation.
            np.testing.assert_allclose(cv2.Rodrigues(back)[0], ref, rtol=0, atol=1e-12)


def test_rodrigues_robust_at_zero_and_pi(core: ModuleType) -> None:
    np.testing.assert_array_equal(core.rodrigues_from_matrix(np.eye(3)), np.zeros(3))
    for angle in [1e-15, 1e-10, 1e-8, math.pi - 1e-12, math.pi]:
        for axis in [*np.eye(3).tolist(), [0.6, 0.0, 0.8], [1 / math.sqrt(3)] * 3]:
            rvec = np.array(axis) * angle
            back = core.rodrigues_from_matrix(core.matrix_from_rodrigues(rvec))
            assert np.linalg.norm(back) == pytest.approx(angle, rel=1e-12)
            # Same axis (up to sign exactly at pi).
            unit = back / np.linalg.norm(back)
            assert abs(float(unit @ np.array(axis))) == pytest.approx(1.0, abs=1e-9)
    # A 180 deg turn about z: the axis must be recovered, not lost to 0/0.
    back = core.rodrigues_from_matrix(np.diag([-1.0, -1.0, 1.0]))
    np.testing.assert_allclose(np.abs(back), [0, 0, math.pi], atol=1e-15)


# --- Euler ZYX --------------------------------------------------------------------------------
def test_euler_matches_elementary_rotations(core: ModuleType) -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        yaw, roll = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6)
        ref = rz(yaw) @ ry(pitch) @ rx(roll)
        rot = core.matrix_from_euler_zyx(yaw, pitch, roll)
        np.testing.assert_allclose(rot, ref, rtol=0, atol=1e-15)
        got = core.euler_zyx_from_matrix(ref)
        np.testing.assert_allclose(got, (yaw, pitch, roll), rtol=0, atol=1e-9)


def test_euler_gimbal_lock_as_in_the_thesis(core: ModuleType) -> None:
    # pitch = +pi/2 (r31 = -1): only roll - yaw is observable; yaw := 0 (eq. 3.18).
    yaw, pitch, roll = core.euler_zyx_from_matrix(rz(0.4) @ ry(math.pi / 2) @ rx(1.1))
    assert (yaw, pitch) == (0.0, math.pi / 2)
    assert roll == pytest.approx(0.7, abs=1e-12)
    # pitch = -pi/2 (r31 = +1): only roll + yaw is observable (eq. 3.19).
    yaw, pitch, roll = core.euler_zyx_from_matrix(rz(0.4) @ ry(-math.pi / 2) @ rx(1.1))
    assert (yaw, pitch) == (0.0, -math.pi / 2)
    assert roll == pytest.approx(1.5, abs=1e-12)
    # The angles rebuild the same rotation, and wrap into [-pi, pi).
    ref = rz(-3.0) @ ry(-math.pi / 2) @ rx(2.9)
    angles = core.euler_zyx_from_matrix(ref)
    assert -math.pi <= angles[2] < math.pi
    np.testing.assert_allclose(core.matrix_from_euler_zyx(*angles), ref, atol=1e-12)


def test_rotation_inputs_must_be_rotations(core: ModuleType) -> None:
    for fn in (core.rodrigues_from_matrix, core.euler_zyx_from_matrix):
        with pytest.raises(ValueError, match="rotation: not a rotation matrix"):
            fn(np.eye(3) * 1.01)
        with pytest.raises(ValueError, match="rotation: not a rotation matrix"):
            fn(np.diag([1.0, 1.0, -1.0]))
        with pytest.raises(ValueError, match="rotation"):
            fn(np.eye(4))
        with pytest.raises(TypeError, match="rotation"):
            fn(np.eye(3, dtype=np.float32))
        with pytest.raises(TypeError, match="rotation"):
            fn([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]])
        bad = np.eye(3)
        bad[1, 1] = math.nan
        with pytest.raises(ValueError, match="rotation: must be finite"):
            fn(bad)
    with pytest.raises(ValueError, match="rvec"):
        core.matrix_from_rodrigues(np.zeros(4))
    with pytest.raises(ValueError, match="rvec: must be finite"):
        core.matrix_from_rodrigues(np.array([0.0, math.inf, 0.0]))
    with pytest.raises(TypeError, match="rvec"):
        core.matrix_from_rodrigues(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="pitch_rad"):
        core.matrix_from_euler_zyx(0.0, math.nan, 0.0)


# --- lens model -------------------------------------------------------------------------------
def grid_px(k: np.ndarray, radius_px: float) -> np.ndarray:
    """Pixels on a polar grid around the principal point, up to radius_px."""
    pts = [[k[0, 2], k[1, 2]]]
    for r in np.linspace(5.0, radius_px, 8):
        for a in np.linspace(0, 2 * math.pi, 12, endpoint=False):
            pts.append([k[0, 2] + r * math.cos(a), k[1, 2] + r * math.sin(a)])
    return np.array(pts)


def test_undistort_matches_opencv_on_a_normal_lens(core: ModuleType) -> None:
    # The whole 640x480 frame, corners included.
    u, v = np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7))
    pts = np.stack([u.ravel(), v.ravel()], axis=1)
    ours = core.undistort_points(pts, NORMAL_K, NORMAL_D)
    ref = cv2.undistortPoints(pts[:, None, :], NORMAL_K, NORMAL_D, criteria=CV_CONVERGED)
    np.testing.assert_allclose(ours, ref[:, 0, :], rtol=0, atol=1e-9)
    # cv2's default (5 fixed iterations) is measurably worse at the frame corner.
    coarse = cv2.undistortPoints(pts[:1, None, :], NORMAL_K, NORMAL_D)[0, 0]
    assert np.abs(coarse - ours[0]).max() > 1e-7


def test_undistort_matches_opencv_on_the_thesis_lens(core: ModuleType) -> None:
    k0 = THESIS_K.copy()
    k0[0, 1] = 0.0  # OpenCV ignores skew; compare without it
    pts = grid_px(k0, 200.0)
    ours = core.undistort_points(pts, k0, THESIS_D)
    ref = cv2.undistortPoints(pts[:, None, :], k0, THESIS_D, criteria=CV_CONVERGED)[:, 0, :]
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_undistort_with_skew(core: ModuleType) -> None:
    # Reference: remove K (with skew) by solving K [xd, yd, 1] = [u, v, 1], then let OpenCV
    # invert the distortion of normalised points (K = I).
    pts = grid_px(THESIS_K, 200.0)
    homog = np.linalg.solve(THESIS_K, np.column_stack([pts, np.ones(len(pts))]).T).T
    ref = cv2.undistortPoints(homog[:, None, :2], np.eye(3), THESIS_D, criteria=CV_CONVERGED)
    ours = core.undistort_points(pts, THESIS_K, THESIS_D)
    np.testing.assert_allclose(ours, ref[:, 0, :], rtol=0, atol=1e-9)


def test_distort_matches_project_points(core: ModuleType) -> None:
    rng = np.random.default_rng(3)
    norm = rng.uniform(-0.9, 0.9, size=(100, 2)) * [1.0, 0.75]
    obj = np.column_stack([norm, np.ones(len(norm))])
    for k, d in [(NORMAL_K, NORMAL_D), (THESIS_K, THESIS_D)]:
        k0 = k.copy()
        k0[0, 1] = 0.0
        ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k0, d)
        np.testing.assert_allclose(core.distort_points(norm, k0, d), ref[:, 0], atol=1e-9)
    # With skew: OpenCV's distorted normalised points, then K applied by hand.
    ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), np.eye(3), THESIS_D)
    ref_px = (THESIS_K @ np.column_stack([ref[:, 0], np.ones(len(norm))]).T).T[:, :2]
    np.testing.assert_allclose(core.distort_points(norm, THESIS_K, THESIS_D), ref_px, atol=1e-9)


def test_undistort_inverts_distort_up_to_the_fold(core: ModuleType) -> None:
    rng = np.random.default_rng(4)
    # The thesis polynomial r (1 + k1 r^2 + k2 r^4 + k3 r^6) peaks near r = 0.981.
    radius = rng.uniform(0.0, 0.975, 300)
    angle = rng.uniform(0, 2 * math.pi, 300)
    norm = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    px = core.distort_points(norm, THESIS_K, THESIS_D)
    np.testing.assert_allclose(core.undistort_points(px, THESIS_K, THESIS_D), norm, atol=1e-10)
    assert core.undistort_points(np.zeros((0, 2)), THESIS_K, THESIS_D).shape == (0, 2)


def test_undistort_refuses_points_beyond_the_fold(core: ModuleType) -> None:
    # The image corner of the thesis camera is outside what its polynomial can produce;
    # OpenCV silently returns a wrong point there.
    pts = np.array([[300.0, 250.0], [0.0, 0.0]])
    with pytest.raises(
        ValueError, match=r"points_px: point 1 \(0(\.0)?, 0(\.0)?\) cannot be undistorted"
    ):
        core.undistort_points(pts, THESIS_K, THESIS_D)
    bad, _ = cv2.projectPoints(
        np.array([[*cv2.undistortPoints(pts[1:, None], THESIS_K, THESIS_D)[0, 0], 1.0]]),
        np.zeros(3),
        np.zeros(3),
        THESIS_K,
        THESIS_D,
    )
    assert np.abs(bad.ravel() - pts[1]).max() > 100.0


def test_lens_inputs_are_checked(core: ModuleType) -> None:
    pts = np.array([[320.0, 240.0]])
    for fn, name in [(core.undistort_points, "points_px"), (core.distort_points, "points_norm")]:
        with pytest.raises(TypeError, match=name):
            fn(pts.tolist(), THESIS_K, THESIS_D)
        with pytest.raises(TypeError, match=name):
            fn(pts.astype(np.float32), THESIS_K, THESIS_D)
        with pytest.raises(ValueError, match=name):
            fn(np.zeros((3, 3)), THESIS_K, THESIS_D)
        with pytest.raises(ValueError, match=f"{name}: must be finite"):
            fn(np.array([[math.nan, 1.0]]), THESIS_K, THESIS_D)
        with pytest.raises(TypeError, match="camera_matrix"):
            fn(pts, None, THESIS_D)
        with pytest.raises(ValueError, match="camera_matrix"):
            fn(pts, np.eye(4), THESIS_D)
        singular = THESIS_K.copy()
        singular[1, 1] = 0.0
        with pytest.raises(ValueError, match="camera_matrix: singular matrix"):
            fn(pts, singular, THESIS_D)
        not_pinhole = THESIS_K.copy()
        not_pinhole[2, 0] = 0.1
        with pytest.raises(ValueError, match="camera_matrix: expected"):
            fn(pts, not_pinhole, THESIS_D)
        negative = THESIS_K.copy()
        negative[0, 0] = -248.0
        with pytest.raises(ValueError, match="camera_matrix: focal lengths must be positive"):
            fn(pts, negative, THESIS_D)
        inf_k = THESIS_K.copy()
        inf_k[0, 2] = math.inf
        with pytest.raises(ValueError, match="camera_matrix: must be finite"):
            fn(pts, inf_k, THESIS_D)
        with pytest.raises(ValueError, match="dist_coeffs"):
            fn(pts, THESIS_K, np.zeros(6))
        with pytest.raises(TypeError, match="dist_coeffs"):
            fn(pts, THESIS_K, np.zeros(5, dtype=np.int32))
    # Absurd but finite input: an error, never a crash or a panic.
    with pytest.raises(ValueError, match="points_px"):
        core.undistort_points(np.array([[1e300, -1e300]]), THESIS_K, THESIS_D)
