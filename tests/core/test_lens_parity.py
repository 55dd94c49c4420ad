"""The three lens models (brown5, rational, fisheye) on both backends: each other, finite
differences, and OpenCV (cv2.projectPoints / cv2.undistortPoints, cv2.fisheye's for the
fisheye) over the whole frame of wide 640x480 lenses."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from cfvision.core import load_backend
from cfvision.core.twin.geometry import CameraModel
from cfvision.vision import lens_models

RUST = load_backend("rust")
PY = load_backend("python")

# The thesis camera (K with skew) and its Brown coefficients: one-to-one only out to a
# distorted radius of 0.89, about 210 px from the principal point.
THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
# The same camera with a rational model that is one-to-one over the whole frame (its frame
# corners about 74 degrees off the axis).
RATIONAL_D = np.array(
    [0.115493, 0.610741, -0.0035, 0.0015, 0.0371053, -0.0934049, 0.822691, 0.118324]
)
# A fisheye seeing about 74 degrees off the axis at the frame corners.
FISHEYE_K = np.array([[300.0, 0.0, 321.5], [0.0, 299.0, 238.2], [0.0, 0.0, 1.0]])
FISHEYE_D = np.array([0.03, -0.01, 0.002, -0.0005])

LENSES = {
    "brown5": (THESIS_K, THESIS_D),
    "rational": (THESIS_K, RATIONAL_D),
    "fisheye": (FISHEYE_K, FISHEYE_D),
}
SIZE = (640, 480)


def frame_grid(model: str) -> np.ndarray:
    """Pixels over the whole frame, edges included (for brown5 only those inside its fold)."""
    u, v = np.meshgrid(np.linspace(-0.5, SIZE[0] - 0.5, 41), np.linspace(-0.5, SIZE[1] - 0.5, 31))
    px = np.stack([u.ravel(), v.ravel()], axis=1)
    if model == "brown5":
        K, D = LENSES[model]
        dn = lens_models.distorted_normalized(K, px)
        _, rd_fold = lens_models.fold_radius(model, D)
        px = px[np.hypot(dn[:, 0], dn[:, 1]) < 0.95 * rd_fold]
    return px


def random_rays(rng: np.random.Generator, model: str, n: int) -> np.ndarray:
    """Normalised undistorted points whose pixels fall in (or just around) the frame."""
    K, D = LENSES[model]
    px = rng.uniform([-10.0, -10.0], [SIZE[0] + 10.0, SIZE[1] + 10.0], size=(4 * n, 2))
    if model == "brown5":
        dn = lens_models.distorted_normalized(K, px)
        px = px[np.hypot(dn[:, 0], dn[:, 1]) < 0.95 * lens_models.fold_radius(model, D)[1]]
    return lens_models.undistort(model, K, D, px[:n])


@pytest.mark.parametrize("model", list(LENSES))
def test_the_forward_model_is_opencvs_on_both_backends(model: str) -> None:
    K, D = LENSES[model]
    xy = random_rays(np.random.default_rng(3), model, 500)
    ref = lens_models.project(model, K, D, np.c_[xy, np.ones(len(xy))])
    rust = RUST.distort_points(xy, K, D, lens_model=model)
    twin = PY.distort_points(xy, K, D, lens_model=model)
    np.testing.assert_allclose(rust, twin, rtol=0.0, atol=1e-10)
    np.testing.assert_allclose(rust, ref, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("model", list(LENSES))
def test_undistortion_is_opencvs_over_the_whole_frame(model: str) -> None:
    K, D = LENSES[model]
    px = frame_grid(model)
    rust = RUST.undistort_points(px, K, D, lens_model=model)
    twin = PY.undistort_points(px, K, D, lens_model=model)
    # The same operations in the same order: the same bits, up to the last ones of atan.
    np.testing.assert_allclose(rust, twin, rtol=1e-14, atol=1e-15)
    ref = lens_models.undistort(model, K, D, px)
    np.testing.assert_allclose(rust, ref, rtol=1e-11, atol=1e-12)
    # And back: the forward model reproduces every pixel.
    np.testing.assert_allclose(RUST.distort_points(rust, K, D, lens_model=model), px, atol=1e-9)
    if model != "brown5":
        # The whole frame, its corners ~70 degrees off the axis, and nothing folded.
        assert len(px) == 41 * 31
        assert math.degrees(math.atan(np.hypot(rust[:, 0], rust[:, 1]).max())) > 70.0


@pytest.mark.parametrize("model", list(LENSES))
def test_the_jacobian_is_the_finite_difference(model: str) -> None:
    K, D = LENSES[model]
    cam = CameraModel.from_arrays(K, D, model)
    xy = np.vstack([random_rays(np.random.default_rng(5), model, 200), [[0.0, 0.0], [1e-9, 0.0]]])
    h = 1e-6
    x, y = xy[:, 0], xy[:, 1]
    u, v, jac = cam.distort_with_jacobian(x, y)
    fd_x = np.subtract(cam.distort(x + h, y), cam.distort(x - h, y)) / (2 * h)
    fd_y = np.subtract(cam.distort(x, y + h), cam.distort(x, y - h)) / (2 * h)
    np.testing.assert_allclose(np.stack(jac), [fd_x[0], fd_y[0], fd_x[1], fd_y[1]], atol=2e-4)
    # The scalar path (Newton's inner loop) gives the array path's numbers.
    for i in range(0, len(xy), 37):
        su, sv, sj = cam.distort_with_jacobian(float(x[i]), float(y[i]))
        assert su == pytest.approx(u[i], abs=1e-12) and sv == pytest.approx(v[i], abs=1e-12)
        np.testing.assert_allclose(sj, [j[i] for j in jac], rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("core", [RUST, PY], ids=["rust", "python"])
def test_the_coefficient_count_decides_unless_named(core: ModuleType) -> None:
    px = np.array([[600.0, 20.0]])
    # 8 coefficients are the rational model; a zero denominator part is Brown's.
    r8 = np.r_[THESIS_D, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(
        core.undistort_points(np.array([[400.0, 300.0]]), THESIS_K, r8),
        core.undistort_points(np.array([[400.0, 300.0]]), THESIS_K, THESIS_D),
        atol=1e-15,
    )
    # The thesis's Brown model has no preimage of the frame corner; the rational fit has one.
    with pytest.raises(ValueError, match="points_px: point 0"):
        core.undistort_points(px, THESIS_K, THESIS_D)
    assert np.isfinite(core.undistort_points(px, THESIS_K, RATIONAL_D)).all()
    # 4 coefficients are Brown's k1 k2 p1 p2 unless the fisheye is named.
    brown4 = core.distort_points(np.array([[0.5, 0.2]]), FISHEYE_K, FISHEYE_D)
    fisheye = core.distort_points(
        np.array([[0.5, 0.2]]), FISHEYE_K, FISHEYE_D, lens_model="fisheye"
    )
    assert np.abs(brown4 - fisheye).max() > 1.0


@pytest.mark.parametrize("core", [RUST, PY], ids=["rust", "python"])
def test_bad_lens_arguments_are_errors_naming_them(core: ModuleType) -> None:
    pts = np.array([[320.0, 240.0]])
    cases = [
        (np.zeros(6), None, "dist_coeffs: expected 4 or 5"),
        (np.zeros(5), "fisheye", "dist_coeffs: the fisheye lens model takes 4"),
        (np.zeros(5), "rational", "dist_coeffs: the rational lens model takes 8"),
        (np.zeros(8), "brown5", "dist_coeffs: the brown5 lens model takes 4 or 5"),
        (np.zeros(4), "kannala_brandt", "lens_model: unknown lens model"),
        (np.array([0.1, math.nan, 0.0, 0.0]), "fisheye", "dist_coeffs: must be finite"),
        (np.r_[np.zeros(7), math.inf], None, "dist_coeffs: must be finite"),
    ]
    for fn in (core.undistort_points, core.distort_points):
        for d, model, msg in cases:
            with pytest.raises(ValueError, match=msg):
                fn(pts, THESIS_K, d, lens_model=model)
        with pytest.raises(TypeError, match="lens_model"):
            fn(pts, THESIS_K, FISHEYE_D, lens_model=3)
    corners = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
    with pytest.raises(ValueError, match="lens_model: unknown"):
        core.solve_square_pose(corners, THESIS_K, FISHEYE_D, 0.1, lens_model="equi")


@pytest.mark.parametrize("core", [RUST, PY], ids=["rust", "python"])
def test_a_pose_near_the_frame_corner_with_the_whole_frame_model(core: ModuleType) -> None:
    """Where the Brown model has no undistortion (beyond its fold) the rational one gives the
    pose that projected the corners."""
    rvec, t = np.array([0.1, -0.2, 0.05]), np.array([0.55, 0.42, 0.45])
    half = 0.05
    obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    rot = core.matrix_from_rodrigues(rvec)
    cam_pts = obj @ rot.T + t
    corners = lens_models.project("rational", THESIS_K, RATIONAL_D, cam_pts)
    assert (np.hypot(*(corners - THESIS_K[:2, 2]).T) > 250.0).all()
    with pytest.raises(ValueError, match="corners_px"):
        core.solve_square_pose(corners, THESIS_K, THESIS_D, 2 * half)
    best = core.solve_square_pose(corners, THESIS_K, RATIONAL_D, 2 * half, lens_model="rational")[0]
    np.testing.assert_allclose(best.tvec, t, atol=1e-9)
    np.testing.assert_allclose(best.rotation, rot, atol=1e-9)


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_the_frame_core_measures_through_the_calibrations_lens(backend: str) -> None:
    """The mission's per-frame core built from a calibration takes its model: with the
    whole-frame thesis lens a marker beyond the Brown model's fold is measured, and the two
    backends measure the same."""
    from cfvision.core.frame import FrameCoreConfig, make_frame_core
    from cfvision.vision.calibration import CameraCalibration

    half = 0.1
    obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    cam_pts = obj + np.array([0.25, 0.2, 0.4])
    outs = {}
    for cal in (CameraCalibration.thesis_default(), CameraCalibration.thesis_whole_frame()):
        corners = lens_models.project("rational", THESIS_K, RATIONAL_D, cam_pts)
        core = make_frame_core(
            FrameCoreConfig(),
            backend,
            camera_matrix=cal.camera_matrix,
            dist_coeffs=cal.dist_coeffs,
            marker_length_m=2 * half,
            lens_model=cal.model,
        )
        outs[cal.model] = core.process(corners, 0.0, 0.01)
        other = make_frame_core(
            FrameCoreConfig(),
            "python" if backend == "rust" else "rust",
            camera_matrix=cal.camera_matrix,
            dist_coeffs=cal.dist_coeffs,
            marker_length_m=2 * half,
            lens_model=cal.model,
        )
        twin_out = other.process(corners, 0.0, 0.01)
        assert twin_out.has_measurement == outs[cal.model].has_measurement
        np.testing.assert_allclose(twin_out.measured, outs[cal.model].measured, atol=1e-9)
    assert not outs["brown5"].has_measurement and "undistort" in outs["brown5"].pose_error
    assert outs["rational"].has_measurement and outs["rational"].reprojection_error_px < 1e-6
