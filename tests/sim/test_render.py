"""The camera renderer: geometry through the lens exactly as OpenCV projects it, measured on
the rendered pixels independently of the renderer; textures, effects and faults."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cfvision.frames import camera_in_world, marker_in_camera, rotation_zyx
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.lens import LensModel
from cfvision.sim.camera.render import (
    MarkerOffset,
    Renderer,
    marker_pose_facing,
    render_marker_view,
)
from cfvision.sim.camera.scene import MarkerSpec, Scene
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.dictionaries import dictionary_id

CAL = CameraCalibration.thesis_default()


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAL, Scene(), seed=3)


def measure_corners(
    image: np.ndarray,
    approx: np.ndarray,
    dark: float,
    white: float,
    half_px: float,
    cal: CameraCalibration = CAL,
    bowed: bool = False,
) -> np.ndarray:
    """The marker's outer corners measured on the image alone: along each side, edge points
    from the area under the normalised profile across the edge (exact for any symmetric
    blur and for area-integrated pixels), undistorted, a straight line fitted through them in
    normalised coordinates, adjacent lines intersected. `approx` only says where to look:
    along the straight chord between its corners, or with `bowed` along the lens's image of
    the edge (a wide lens's periphery bows an edge out of a few pixels' window)."""
    img = np.asarray(image, np.float32)
    t = np.arange(-half_px, half_px + 1e-9, 0.02)
    lines = []
    approx_n, approx_ok = cal.normalized_from_pixels(approx)
    assert approx_ok.all()
    for k in range(4):
        # where to look: the approximate edge, straight in normalised coordinates and bowed
        # by the lens in the image (strongly so in a wide lens's periphery)
        a, b = approx_n[k], approx_n[(k + 1) % 4]
        pa, pb = approx[k], approx[(k + 1) % 4]
        points = []
        for s in np.linspace(0.15, 0.85, 40):
            if bowed:
                c, c2 = cal.pixels_from_normalized(
                    np.array([a + s * (b - a), a + (s + 1e-4) * (b - a)])
                )
            else:
                c, c2 = pa + s * (pb - pa), pb
            d = (c2 - c) / np.linalg.norm(c2 - c)
            normal = np.array([d[1], -d[0]])  # outward: OpenCV's corner order is clockwise
            xy = (c[None, :] + t[:, None] * normal[None, :]).astype(np.float32)
            prof = cv2.remap(img, xy[None, :, 0], xy[None, :, 1], cv2.INTER_LINEAR).ravel()
            p = (prof - dark) / (white - dark)
            points.append(c + (half_px - np.trapezoid(p, t)) * normal)
        xy_n, ok = cal.normalized_from_pixels(np.array(points))
        assert ok.all()
        mean = xy_n.mean(axis=0)
        line_normal = np.linalg.svd(xy_n - mean)[2][1]
        lines.append((line_normal, float(line_normal @ mean)))
    corners = [
        np.linalg.solve(np.array([lines[k - 1][0], lines[k][0]]), [lines[k - 1][1], lines[k][1]])
        for k in range(4)
    ]
    return cal.pixels_from_normalized(np.array(corners))


def opencv_project(
    points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, cal: CameraCalibration = CAL
) -> np.ndarray:
    """OpenCV's projection under cfvision's camera model: projectPoints (cv2.fisheye's for a
    fisheye calibration) with an identity K
    gives the distorted normalised points, then the full K (with its skew, which OpenCV's
    projectPoints would drop) is applied by hand."""
    if cal.model == "fisheye":
        pts = np.asarray(points, np.float64).reshape(-1, 1, 3)
        xd, _ = cv2.fisheye.projectPoints(pts, rvec, tvec, np.eye(3), cal.dist_coeffs)
    else:
        xd, _ = cv2.projectPoints(points, rvec, tvec, np.eye(3), cal.dist_coeffs)
    homog = np.column_stack([xd.reshape(-1, 2), np.ones(len(points))])
    return (homog @ cal.camera_matrix.T)[:, :2]


def opencv_corners(
    R_C_O: np.ndarray, t_C_O: np.ndarray, marker: MarkerSpec, cal: CameraCalibration = CAL
) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(R_C_O)
    return opencv_project(marker.corners_O(), rvec, t_C_O, cal)


def profile_half_px(corners: np.ndarray, marker: MarkerSpec) -> float:
    cell_px = min(np.linalg.norm(corners[k] - corners[k - 1]) for k in range(4)) / marker.modules
    return float(np.clip(0.6 * cell_px, 1.2, 4.0))


# Vehicle poses in the world: (x, y, z, yaw from facing the marker, pitch, roll), degrees.
FLIGHT_POSES = [
    (1.5, 0.0, 0.3, 0.0, 0.0, 0.0),
    (1.0, 0.2, 0.35, 12.0, 3.0, -2.0),
    (0.6, -0.1, 0.25, -20.0, -4.0, 5.0),
    (0.35, 0.02, 0.3, 5.0, 0.0, 0.0),
    (2.0, -0.5, 0.5, -10.0, 2.0, 1.0),
    (0.9, 0.55, 0.3, 35.0, 0.0, 0.0),
]


@pytest.mark.parametrize("pose", FLIGHT_POSES)
def test_projectpoints_lands_on_rendered_corners(renderer: Renderer, pose: tuple) -> None:
    x, y, z, yaw_deg, pitch_deg, roll_deg = pose
    R_W_B = rotation_zyx(
        math.pi + math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg)
    )
    R_W_C, p_W_C = camera_in_world(np.array([x, y, z]), R_W_B)
    R_C_O, t_C_O = marker_in_camera(R_W_C, p_W_C, renderer.scene.marker_height_m)
    marker = renderer.scene.marker
    truth = opencv_corners(R_C_O, t_C_O, marker)
    _, in_view = renderer.true_corners(R_W_C, p_W_C)
    assert in_view
    half = profile_half_px(truth, marker)
    dark, white = 255 * renderer.scene.marker_black, 255 * renderer.scene.board_white
    linear = renderer.render_linear(R_W_C, p_W_C) * 255.0
    err_linear = np.abs(measure_corners(linear, truth, dark, white, half) - truth).max()
    frame = renderer.render(R_W_C, p_W_C)
    assert frame.shape == (480, 640) and frame.dtype == np.uint8
    err_frame = np.abs(measure_corners(frame, truth, dark, white, half) - truth).max()
    assert err_linear < 0.05
    assert err_frame < 0.1


@pytest.mark.parametrize(
    ("distance_m", "yaw_deg", "pitch_deg", "roll_deg"),
    [(0.3, 0.0, 0.0, 0.0), (0.6, 40.0, 0.0, 10.0), (1.0, 0.0, 25.0, 0.0), (1.5, 60.0, 0.0, 0.0)],
)
def test_marker_view_sweep_corners(
    distance_m: float, yaw_deg: float, pitch_deg: float, roll_deg: float
) -> None:
    R_C_O, t_C_O = marker_pose_facing(distance_m, yaw_deg, pitch_deg, roll_deg, (0.02, -0.03))
    frame, corners = render_marker_view(R_C_O, t_C_O, calibration=CAL)
    marker = MarkerSpec()
    truth = opencv_corners(R_C_O, t_C_O, marker)
    np.testing.assert_allclose(corners, truth, atol=1e-9)
    scene = Scene()
    measured = measure_corners(
        frame,
        truth,
        255 * scene.marker_black,
        255 * scene.board_white,
        profile_half_px(truth, marker),
    )
    assert np.abs(measured - truth).max() < 0.1


def test_against_analytic_supersampled_image(renderer: Renderer) -> None:
    """A patch rendered by brute force: 12 x 12 exact rays per pixel (Newton inverse of the
    calibration), intersected with the marker plane and looked up in the marker's cells."""
    R_C_O, t_C_O = marker_pose_facing(0.8, 25.0, -10.0, 8.0, (0.05, 0.02))
    marker = renderer.scene.marker
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    p_W_C = p_W_O - R_W_C @ t_C_O
    rendered = renderer.render_linear(R_W_C, p_W_C)
    corners = opencv_corners(R_C_O, t_C_O, marker)
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) + 2
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) - 2
    ss = 12
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    us = (np.arange(x0, x1)[:, None] + offs[None, :]).ravel()
    vs = (np.arange(y0, y1)[:, None] + offs[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)
    xy, ok = CAL.normalized_from_pixels(np.column_stack([uu.ravel(), vv.ravel()]))
    assert ok.all()
    rays = np.column_stack([xy, np.ones(len(xy))])
    # ray -> plane z_O = 0: X_O = R_O_C (lambda * ray - t_C_O), pick lambda with z_O = 0
    n_C = R_C_O[:, 2]
    lam = (n_C @ t_C_O) / (rays @ n_C)
    X_O = (rays * lam[:, None] - t_C_O) @ R_C_O
    cells = marker.image(1).astype(np.float64) / 255.0
    col = np.floor((X_O[:, 0] / marker.size_m + 0.5) * marker.modules).astype(int)
    row = np.floor((0.5 - X_O[:, 1] / marker.size_m) * marker.modules).astype(int)
    on_marker = (col >= 0) & (col < marker.modules) & (row >= 0) & (row < marker.modules)
    col, row = np.clip(col, 0, marker.modules - 1), np.clip(row, 0, marker.modules - 1)
    sc = renderer.scene
    ink = np.where(on_marker, cells[row, col], 1.0)  # the white quiet zone around it
    value = sc.marker_black + (sc.board_white - sc.marker_black) * ink
    ref = value.reshape(len(vs), len(us)).reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    diff = rendered[y0:y1, x0:x1] - ref
    assert abs(float(diff.mean())) < 2e-3  # no bias: as much dark as there should be
    assert float(np.abs(diff).mean()) < 0.01
    assert float(np.abs(diff).max()) < 0.12  # texture filtering blurs edges by < a pixel


@pytest.mark.parametrize("dictionary", ["ARUCO_MIP_36h12", "APRILTAG_36h11", "DICT_4X4_50"])
def test_opencv_detects_the_rendered_marker(dictionary: str) -> None:
    marker = MarkerSpec(dictionary=dictionary, marker_id=7, size_m=0.15)
    R_C_O, t_C_O = marker_pose_facing(0.7, 30.0, 0.0, 5.0)
    frame, corners = render_marker_view(
        R_C_O, t_C_O, calibration=CAL, marker=marker, effects=Effects(noise_sigma=2.0)
    )
    aruco = cv2.aruco.getPredefinedDictionary(dictionary_id(dictionary))
    found, ids, _ = cv2.aruco.ArucoDetector(aruco).detectMarkers(frame)
    assert ids is not None and ids.ravel().tolist() == [7]
    # right id, right orientation: OpenCV's corner order matches ours
    assert np.abs(found[0].reshape(4, 2) - corners).max() < 1.0


def test_scene_without_marker_has_no_detection(renderer: Renderer) -> None:
    R_W_C, p_W_C = camera_in_world(np.array([1.0, 0.0, 0.3]), rotation_zyx(0.0))  # facing away
    frame = renderer.render(R_W_C, p_W_C, effects=Effects(noise_sigma=2.0))
    aruco = cv2.aruco.getPredefinedDictionary(dictionary_id("ARUCO_MIP_36h12"))
    _, ids, _ = cv2.aruco.ArucoDetector(aruco).detectMarkers(frame)
    assert ids is None or len(ids) == 0
    assert 40 < float(frame.mean()) < 220  # the room is there


def test_lens_model_matches_opencv_inside_its_exact_region() -> None:
    lens = LensModel(CAL)
    rng = np.random.default_rng(0)
    r = rng.uniform(0.0, lens.exact_radius, 2000)
    phi = rng.uniform(0.0, 2 * math.pi, 2000)
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.ones(2000)])
    ref = opencv_project(pts, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(lens.project(pts), ref, atol=1e-9)
    # the skew is in: OpenCV's own projection (which drops it) is off by skew * yd
    plain, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), CAL.camera_matrix, CAL.dist_coeffs)
    yd = (ref[:, 1] - CAL.cy) / CAL.fy
    np.testing.assert_allclose(ref[:, 0] - plain.reshape(-1, 2)[:, 0], CAL.skew * yd, atol=1e-9)


# A wide fisheye (about 74 degrees off the axis at the frame corners).
FISHEYE = CameraCalibration(
    np.array([[300.0, 0.0, 321.5], [0.0, 299.0, 238.2], [0.0, 0.0, 1.0]]),
    np.array([0.03, -0.01, 0.002, -0.0005]),
    (640, 480),
    "wide fisheye",
    "fisheye",
)
LENSES = {"brown5": CAL, "rational": CameraCalibration.thesis_whole_frame(), "fisheye": FISHEYE}


CENTRE, OFF_AXIS = (0.02, -0.03), [(0.44, 0.2), (-0.45, -0.3)]


@pytest.mark.parametrize("model", list(LENSES))
@pytest.mark.parametrize("backend", ["rust", "python"])
def test_the_cores_projection_is_the_lens_models_to_the_bit(model: str, backend: str) -> None:
    """The renderer projects through the core where the model is exact over the frame: the
    same pixels as the numpy path, to the last bit (the renderer's frames rest on it), and the
    numpy path's where the core refuses a point (overflow) or the model folds (Brown)."""
    cal = LENSES[model]
    rng = np.random.default_rng(7)
    pts = np.column_stack(
        [rng.uniform(-1.6, 1.6, 3000), rng.uniform(-1.2, 1.2, 3000), rng.uniform(0.05, 3.0, 3000)]
    )
    pts[:3] = [[1e200, 0.0, 1e-200], [0.0, 0.0, 1.0], [-2.0, 1.5, 1.0]]
    with np.errstate(all="ignore"):
        want = LensModel(cal).project(pts)
        got = LensModel(cal, backend).project(pts)
    assert got.shape == want.shape == (3000, 2)
    assert np.array_equal(got, want, equal_nan=True)


@pytest.mark.parametrize(
    ("model", "offset"),
    [(m, CENTRE) for m in LENSES] + [(m, o) for m in ("rational", "fisheye") for o in OFF_AXIS],
)
def test_rendered_corners_land_on_opencvs_projection_for_every_model(
    model: str, offset: tuple[float, float]
) -> None:
    """Each lens model renders where OpenCV projects (cv2.projectPoints, cv2.fisheye's), and
    the whole-frame models do so off the axis too, beyond where the thesis's Brown model folds
    (where the simulated Brown lens is a continuation OpenCV does not know)."""
    cal = LENSES[model]
    R_C_O, t_C_O = marker_pose_facing(0.5, 10.0, -5.0, 4.0, offset)
    marker = MarkerSpec()
    truth = opencv_corners(R_C_O, t_C_O, marker, cal)
    assert ((truth >= 0) & (truth <= [639, 479])).all()
    frame, corners = render_marker_view(R_C_O, t_C_O, calibration=cal)
    np.testing.assert_allclose(corners, truth, atol=1e-9)
    scene = Scene()
    half = profile_half_px(truth, marker)
    measured = measure_corners(frame, truth, 255 * scene.marker_black, 255 * scene.board_white,
                               half, cal, bowed=True)  # fmt: skip
    assert np.abs(measured - truth).max() < 0.1
    if offset != CENTRE:
        rays, _ = cal.normalized_from_pixels(truth)
        assert math.degrees(math.atan(np.hypot(*rays.T).max())) > 40.0
        if model == "rational":
            # the thesis's Brown model of the same camera has no ray for some of them
            assert not CAL.normalized_from_pixels(truth)[1].all()


def test_rendered_corners_follow_a_strong_skew() -> None:
    """A camera matrix with an exaggerated skew (12 px): the rendered marker lands on the
    full-K projection, not on OpenCV's skew-free one (which misses by 12 yd px)."""
    K = CAL.camera_matrix.copy()
    K[0, 1] = 12.0
    cal = CameraCalibration(K, CAL.dist_coeffs, CAL.image_size)
    R_C_O, t_C_O = marker_pose_facing(0.6, 15.0, 5.0, 3.0, (0.03, -0.12))
    frame, corners = render_marker_view(R_C_O, t_C_O, calibration=cal)
    marker = MarkerSpec()
    truth = opencv_corners(R_C_O, t_C_O, marker, cal)
    np.testing.assert_allclose(corners, truth, atol=1e-9)
    scene = Scene()
    measured = measure_corners(
        frame,
        truth,
        255 * scene.marker_black,
        255 * scene.board_white,
        profile_half_px(truth, marker),
        cal,
    )
    assert np.abs(measured - truth).max() < 0.1
    rvec, _ = cv2.Rodrigues(R_C_O)
    plain, _ = cv2.projectPoints(marker.corners_O(), rvec, t_C_O, K, cal.dist_coeffs)
    assert np.abs(measured - plain.reshape(4, 2)).max() > 2.0


def test_lens_rays_invert_every_pixel_and_stay_one_to_one() -> None:
    lens = LensModel(CAL)
    uu, vv = np.meshgrid(np.arange(0, 640, 7.0), np.arange(0, 480, 7.0))
    x, y = lens.rays(uu, vv)
    u2, v2 = lens.pixels(x, y)
    assert np.abs(u2 - uu).max() < 1e-6 and np.abs(v2 - vv).max() < 1e-6
    # along the middle row, rays keep turning one way (no fold)
    xm, _ = lens.rays(np.arange(640.0), np.full(640, CAL.cy))
    assert np.all(np.diff(xm) > 0)
    assert 150.0 < lens.exact_radius_px < 260.0


@pytest.mark.parametrize("model", list(LENSES))
def test_lens_rays_are_every_newton_step_to_the_bit(model: str) -> None:
    """`rays` drops pixels whose iterates repeat (settled, or cycling in their last bits):
    the rays are still those of NEWTON_ITERATIONS steps of every pixel, to the bit."""
    from cfvision.sim.camera.lens import NEWTON_ITERATIONS

    lens = LensModel(LENSES[model])
    uu, vv = np.meshgrid(np.arange(-40.0, 680.0, 3.3), np.arange(-30.0, 510.0, 2.9))
    uu[0, :3] = [np.nan, np.inf, 1e9]  # no solution, no pixel, far beyond the frame
    with np.errstate(all="ignore"):
        got_x, got_y = lens.rays(uu, vv)
        # every pixel stepped NEWTON_ITERATIONS times from the start rays computes (caught
        # at its first step, which every pixel takes)
        zero = LensModel(LENSES[model])
        start: dict[str, np.ndarray] = {}

        def record(
            x: np.ndarray, y: np.ndarray, xd: np.ndarray, yd: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray]:
            if not start:
                start.update(x=x, y=y, xd=xd, yd=yd)
            return x, y

        zero.newton_step = record  # type: ignore[method-assign]
        zero.rays(uu, vv)
        x, y = start["x"], start["y"]
        for _ in range(NEWTON_ITERATIONS):
            x, y = lens.newton_step(x, y, start["xd"], start["yd"])
    assert got_x.shape == uu.shape
    assert np.array_equal(got_x.ravel(), x, equal_nan=True)
    assert np.array_equal(got_y.ravel(), y, equal_nan=True)


def test_same_seed_same_frames_and_noise_level() -> None:
    R_W_C, p_W_C = camera_in_world(np.array([1.2, 0.0, 0.3]), rotation_zyx(math.pi))
    fx = Effects(noise_sigma=4.0)
    a = Renderer(CAL, seed=11)
    b = Renderer(CAL, seed=11)
    frames_a = [a.render(R_W_C, p_W_C, effects=fx) for _ in range(3)]
    frames_b = [b.render(R_W_C, p_W_C, effects=fx) for _ in range(3)]
    for fa, fb in zip(frames_a, frames_b, strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(frames_a[0], frames_a[1])
    clean = a.render(R_W_C, p_W_C).astype(float)
    noise = frames_a[0].astype(float) - clean
    assert 3.6 < float(noise.std()) < 4.4


def test_blur_exposure_contrast_and_glare(renderer: Renderer) -> None:
    R_C_O, t_C_O = marker_pose_facing(0.8)
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C, p_W_C = R_W_O @ R_C_O.T, p_W_O - R_W_O @ R_C_O.T @ t_C_O
    corners, _ = renderer.true_corners(R_W_C, p_W_C)
    x0, y0 = corners.min(axis=0).astype(int)
    x1, y1 = corners.max(axis=0).astype(int)
    roi = (slice(y0, y1), slice(x0, x1))

    def grad(img: np.ndarray) -> float:
        return float(np.abs(np.diff(img[roi].astype(float), axis=1)).max())

    sharp = renderer.render(R_W_C, p_W_C)
    blurred = renderer.render(R_W_C, p_W_C, effects=Effects(blur_sigma_px=2.0))
    assert grad(blurred) < 0.5 * grad(sharp)
    dim = renderer.render(R_W_C, p_W_C, effects=Effects(exposure=0.5))
    assert abs(float(dim[roi].mean()) - 0.5 * float(sharp[roi].mean())) < 1.5
    flat = renderer.render(R_W_C, p_W_C, effects=Effects(contrast=0.3))
    assert float(flat[roi].std()) < 0.35 * float(sharp[roi].std())
    glare = renderer.render(
        R_W_C, p_W_C, effects=Effects(glare_amplitude=150.0, glare_radius_px=10.0)
    )
    centre = renderer.lens.project(t_C_O.reshape(1, 3))[0].round().astype(int)
    patch = (slice(centre[1] - 3, centre[1] + 4), slice(centre[0] - 3, centre[0] + 4))
    assert float(glare[patch].min()) > float(sharp[patch].min()) + 100.0


def test_motion_blur_smears_along_the_yaw_motion(renderer: Renderer) -> None:
    R_W_C, p_W_C = camera_in_world(np.array([0.8, 0.0, 0.3]), rotation_zyx(math.pi))
    fx = Effects(exposure_time_s=0.02)
    still = renderer.render(R_W_C, p_W_C, effects=fx).astype(float)
    yawing = renderer.render(
        R_W_C, p_W_C, effects=fx, motion=CameraMotion(omega_W_radps=(0.0, 0.0, 1.5))
    ).astype(float)
    # 1.5 rad/s for 20 ms turns the view by ~7 px sideways: vertical edges soften, not
    # horizontal ones
    dx_still = np.abs(np.diff(still, axis=1)).max()
    dx_yaw = np.abs(np.diff(yawing, axis=1)).max()
    dy_still = np.abs(np.diff(still, axis=0)).max()
    dy_yaw = np.abs(np.diff(yawing, axis=0)).max()
    assert dx_yaw < 0.4 * dx_still
    assert dy_yaw > 0.6 * dy_still
    # no motion given: no motion blur
    np.testing.assert_array_equal(renderer.render(R_W_C, p_W_C, effects=fx), still)


def test_interference_lines_change_whole_rows() -> None:
    r = Renderer(CAL, seed=5)
    R_W_C, p_W_C = camera_in_world(np.array([1.0, 0.0, 0.3]), rotation_zyx(math.pi))
    clean = r.render(R_W_C, p_W_C).astype(float)
    hit = r.render(
        R_W_C, p_W_C, effects=Effects(interference_probability=1.0, interference_amplitude=60.0)
    ).astype(float)
    changed_rows = np.mean(np.abs(hit - clean) > 10.0, axis=1)
    assert np.any(changed_rows > 0.5)
    assert np.mean(changed_rows > 0.5) < 0.2


def test_occlusion_and_moved_marker(renderer: Renderer) -> None:
    R_W_C, p_W_C = camera_in_world(np.array([1.0, 0.0, 0.3]), rotation_zyx(math.pi))
    aruco = cv2.aruco.getPredefinedDictionary(dictionary_id("ARUCO_MIP_36h12"))
    det = cv2.aruco.ArucoDetector(aruco)
    _, ids, _ = det.detectMarkers(renderer.render(R_W_C, p_W_C))
    assert ids is not None and ids.ravel().tolist() == [24]
    for fraction in (0.4, 1.0):
        _, ids, _ = det.detectMarkers(renderer.render(R_W_C, p_W_C, occlusion_fraction=fraction))
        assert ids is None or len(ids) == 0
    offset = MarkerOffset(dx_m=-0.1, dy_m=0.15, dz_m=0.05, dyaw_deg=20.0)
    found, ids, _ = det.detectMarkers(renderer.render(R_W_C, p_W_C, marker_offset=offset))
    moved, in_view = renderer.true_corners(R_W_C, p_W_C, offset)
    home, _ = renderer.true_corners(R_W_C, p_W_C)
    assert in_view and ids is not None
    assert np.abs(moved - home).max() > 20.0
    assert np.abs(found[0].reshape(4, 2) - moved).max() < 1.0


def test_effects_validate() -> None:
    with pytest.raises(ValueError, match=r"effects\.noise_sigma"):
        Effects(noise_sigma=-1.0)
    with pytest.raises(ValueError, match=r"effects\.contrast"):
        Effects(contrast=0.0)
    with pytest.raises(ValueError, match=r"effects\.interference_probability"):
        Effects(interference_probability=1.5)


def test_scene_and_marker_validate() -> None:
    with pytest.raises(ValueError, match=r"marker\.dictionary"):
        MarkerSpec(dictionary="NOPE_1x1")
    with pytest.raises(ValueError, match=r"marker\.id"):
        MarkerSpec(marker_id=250)
    with pytest.raises(ValueError, match=r"scene\.marker_height_m"):
        Scene(marker_height_m=0.1)
    with pytest.raises(ValueError, match=r"scene\.bogus"):
        Scene.from_mapping({"bogus": 1})
    assert Scene.from_mapping({"marker_height_m": 0.5}).marker_height_m == 0.5
