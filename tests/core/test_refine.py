"""Quad refinement: accuracy against exactly rendered squares, parity of the two backends,
failure modes and argument checks."""

from __future__ import annotations

import math
from types import ModuleType

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from cfvision.core import load_backend

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

RUST = load_backend("rust")
PY = load_backend("python")

# The thesis calibration (section 5.1): strong distortion whose model folds near r = 0.98,
# and skew. cfvision's model is the full K; OpenCV (the reference here) drops the skew, so its
# functions are called with an identity K and the full K is applied or removed by hand.
K_THESIS = np.array([[248.1442, -0.263, 308.4223], [0.0, 244.0496, 255.108], [0.0, 0.0, 1.0]])
D_THESIS = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])

DARK, BRIGHT = 30.0, 220.0


def _finish(img: F64, blur: float, noise: float, rng: np.random.Generator) -> U8:
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_square(
    corners: F64,
    shape: tuple[int, int] = (240, 240),
    ss: int = 8,
    blur: float = 0.0,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> U8:
    """A dark convex quad on a bright background, each pixel the exact mean of ss x ss
    point samples (pixel centres at integer coordinates), then blur and noise."""
    h, w = shape
    img = np.full((h, w), BRIGHT)
    x0, y0 = np.maximum(np.floor(corners.min(0)).astype(int) - 2, 0)
    x1, y1 = np.minimum(np.ceil(corners.max(0)).astype(int) + 3, [w, h])
    xs = np.arange(x0 * ss, x1 * ss) / ss - 0.5 + 0.5 / ss
    ys = np.arange(y0 * ss, y1 * ss) / ss - 0.5 + 0.5 / ss
    X, Y = np.meshgrid(xs, ys)
    inside = np.ones(X.shape, dtype=bool)
    e0 = corners[1] - corners[0]
    e1 = corners[2] - corners[1]
    sign = np.sign(e0[0] * e1[1] - e0[1] * e1[0])
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        inside &= ((b[0] - a[0]) * (Y - a[1]) - (b[1] - a[1]) * (X - a[0])) * sign > 0
    block = np.where(inside, DARK, BRIGHT).reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    img[y0:y1, x0:x1] = block
    return _finish(img, blur, noise, rng or np.random.default_rng(0))


def _distort(q: F64) -> F64:
    """Undistorted normalised points -> thesis-camera pixels (OpenCV's Brown model, full K)."""
    pts, _ = cv2.projectPoints(
        np.column_stack([q, np.ones(len(q))]), np.zeros(3), np.zeros(3), np.eye(3), D_THESIS
    )
    return (np.column_stack([pts.reshape(-1, 2), np.ones(len(q))]) @ K_THESIS.T)[:, :2]


def render_square_through_lens(
    square_norm: F64, ss: int = 4, blur: float = 0.0, noise: float = 0.0, seed: int = 0
) -> tuple[U8, F64]:
    """A quad that is straight in undistorted coordinates, rendered through the thesis lens
    (its edges are curves in the image); returns the image and the true corners in pixels."""
    truth = _distort(square_norm)
    h, w = 480, 640
    x0, y0 = np.floor(truth.min(0)).astype(int) - 6
    x1, y1 = np.ceil(truth.max(0)).astype(int) + 7
    xs = np.arange(x0 * ss, x1 * ss) / ss - 0.5 + 0.5 / ss
    ys = np.arange(y0 * ss, y1 * ss) / ss - 0.5 + 0.5 / ss
    X, Y = np.meshgrid(xs, ys)
    pix = np.column_stack([X.ravel(), Y.ravel(), np.ones(X.size)])
    dist_norm = np.linalg.solve(K_THESIS, pix.T).T[:, :2]
    und = cv2.undistortPoints(
        dist_norm.reshape(-1, 1, 2),
        np.eye(3),
        D_THESIS,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15),
    ).reshape(-1, 2)
    inside = np.ones(len(und), dtype=bool)
    for i in range(4):
        a, b = square_norm[i], square_norm[(i + 1) % 4]
        inside &= (b[0] - a[0]) * (und[:, 1] - a[1]) - (b[1] - a[1]) * (und[:, 0] - a[0]) > 0
    block = np.where(inside, DARK, BRIGHT).reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    img = np.full((h, w), BRIGHT)
    img[y0:y1, x0:x1] = block
    return _finish(img, blur, noise, np.random.default_rng(seed)), truth


# A smooth warp standing in for a lens beyond the calibration's fold: flat coordinates
# f = c + (p - c)(1 + WARP_K |p - c|^2) of pixel p, so straight flat edges are curves in the
# image, bowing by a few pixels along a 300 px edge.
WARP_CENTRE = np.array([308.4223, 255.108])
WARP_K = 1.5e-6


def _unwarp(points: F64) -> F64:
    """Pixels of flat points (Newton on the radius of the warp)."""
    d = points - WARP_CENTRE
    big_r = np.hypot(d[:, 0], d[:, 1])
    r = big_r.copy()
    for _ in range(50):
        r -= (r * (1.0 + WARP_K * r * r) - big_r) / (1.0 + 3.0 * WARP_K * r * r)
    return WARP_CENTRE + d * (r / np.where(big_r > 0, big_r, 1.0))[:, None]


def render_warped_square(
    flat: F64, ss: int = 4, blur: float = 0.0, noise: float = 0.0, seed: int = 0
) -> tuple[U8, F64]:
    """A quad straight in flat coordinates, seen through the warp (curved edges) on a 640x480
    image; returns the image and the true corners in pixels."""
    h, w = 480, 640
    xs = np.arange(w * ss) / ss - 0.5 + 0.5 / ss
    ys = np.arange(h * ss) / ss - 0.5 + 0.5 / ss
    X, Y = np.meshgrid(xs, ys)
    dx, dy = X - WARP_CENTRE[0], Y - WARP_CENTRE[1]
    g = 1.0 + WARP_K * (dx * dx + dy * dy)
    FX, FY = WARP_CENTRE[0] + dx * g, WARP_CENTRE[1] + dy * g
    inside = np.ones(X.shape, dtype=bool)
    for i in range(4):
        a, b = flat[i], flat[(i + 1) % 4]
        inside &= (b[0] - a[0]) * (FY - a[1]) - (b[1] - a[1]) * (FX - a[0]) > 0
    img = np.where(inside, DARK, BRIGHT).reshape(h, ss, w, ss).mean(axis=(1, 3))
    return _finish(img, blur, noise, np.random.default_rng(seed)), _unwarp(flat)


def random_square(rng: np.random.Generator, side_px: float, centre: tuple[float, float]) -> F64:
    a = rng.uniform(0.0, math.pi / 2)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    unit = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * side_px / 2
    return np.asarray(centre) + unit @ R.T


def corner_rms(a: F64, b: F64) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


@pytest.mark.parametrize("side_px", [14.0, 30.0, 90.0])
def test_refines_rotated_squares_to_hundredths_of_a_pixel(core: ModuleType, side_px: float) -> None:
    rng = np.random.default_rng(int(side_px))
    errors = []
    for _ in range(6):
        truth = random_square(rng, side_px, (120 + rng.uniform(-3, 3), 120 + rng.uniform(-3, 3)))
        img = render_square(truth, blur=0.8, noise=2.0, rng=rng)
        rough = truth + rng.uniform(-1.2, 1.2, truth.shape)
        res = core.refine_quad(img, rough)
        assert res.ok, res.reason
        assert res.reason == "ok"
        errors.append(corner_rms(res.corners, truth))
        assert res.edge_rms_px.shape == (4,)
        assert (res.edge_rms_px < 0.5).all()
        assert (res.edge_points >= 5).all()
    # Rough corners were off by up to 1.7 px; refined ones are an order of magnitude better
    # (a 14 px square has few edge points, hence the looser bound).
    limit = 0.1 if side_px < 20 else 0.05
    assert float(np.median(errors)) < limit, errors


def render_marker_pattern(
    corners: F64, bits: npt.NDArray[np.bool_], blur: float, noise: float, seed: int
) -> U8:
    """A marker-like square: a black border one module wide around `bits` (True = white
    module), in a white quiet zone; supersampled 8 x 8 per pixel, then blur and noise.
    `corners` must be a square (as random_square makes), corner 0 the marker's top-left."""
    ss = 8
    modules = bits.shape[0] + 2
    h, w = 240, 240
    xs = np.arange(w * ss) / ss - 0.5 + 0.5 / ss
    X, Y = np.meshgrid(xs, xs)
    ex, ey = corners[1] - corners[0], corners[3] - corners[0]
    side2 = float(ex @ ex)
    # Local coordinates in [0, 1] along the top and left sides.
    u = ((X - corners[0][0]) * ex[0] + (Y - corners[0][1]) * ex[1]) / side2
    v = ((X - corners[0][0]) * ey[0] + (Y - corners[0][1]) * ey[1]) / side2
    inside = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
    col = np.clip(np.floor(u * modules).astype(int), 0, modules - 1)
    row = np.clip(np.floor(v * modules).astype(int), 0, modules - 1)
    padded = np.zeros((modules, modules), dtype=bool)
    padded[1:-1, 1:-1] = bits
    white = ~inside | padded[row, col]
    img = np.where(white, BRIGHT, DARK).reshape(h, ss, w, ss).mean(axis=(1, 3))
    return _finish(img, blur, noise, np.random.default_rng(seed))


def test_small_blurred_marker_edges_are_not_pushed_outward(core: ModuleType) -> None:
    """On a marker whose modules are ~2 px (a 0.2 m marker at 3 m), the white code modules
    next to the thin border blur into it; the edges must still be found where they are, not
    pushed outward (which makes the marker look larger and the pose too close)."""
    rng = np.random.default_rng(11)
    scale_errors, errors = [], []
    for trial in range(8):
        truth = random_square(rng, 17.0, (120 + rng.uniform(-3, 3), 120 + rng.uniform(-3, 3)))
        bits = rng.random((6, 6)) < 0.5
        img = render_marker_pattern(truth, bits, blur=0.8, noise=2.0, seed=trial)
        res = core.refine_quad(img, truth + rng.uniform(-1.0, 1.0, truth.shape))
        assert res.ok, res.reason
        errors.append(corner_rms(res.corners, truth))
        sides = np.linalg.norm(np.roll(res.corners, -1, axis=0) - res.corners, axis=1)
        scale_errors.append(float(sides.mean()) / 17.0 - 1.0)
    # Pushed outward by 0.1 px per edge would be +1.2 % here.
    assert abs(float(np.mean(scale_errors))) < 0.004, scale_errors
    assert float(np.median(errors)) < 0.08, errors


def test_backends_agree_to_1e_6_px_on_many_quads() -> None:
    rng = np.random.default_rng(7)
    worst = 0.0
    for trial in range(40):
        side = rng.uniform(10, 120)
        truth = random_square(rng, side, (120 + rng.uniform(-8, 8), 120 + rng.uniform(-8, 8)))
        img = render_square(truth, ss=4, blur=rng.uniform(0, 1.5), noise=rng.uniform(0, 6), rng=rng)
        rough = truth + rng.uniform(-2, 2, truth.shape)
        search = float(rng.choice([1.0, 2.0, 3.5]))
        a = RUST.refine_quad(img, rough, search_px=search)
        b = PY.refine_quad(img, rough, search_px=search)
        assert a.ok == b.ok, (trial, a.reason, b.reason)
        assert a.reason == b.reason
        worst = max(worst, float(np.abs(a.corners - b.corners).max()))
        np.testing.assert_array_equal(a.edge_points, b.edge_points)
        np.testing.assert_allclose(a.edge_rms_px, b.edge_rms_px, rtol=1e-6, atol=1e-9)
    assert worst < 1e-6


def test_backends_agree_on_small_marker_patterns() -> None:
    rng = np.random.default_rng(5)
    for trial in range(12):
        side = rng.uniform(12, 40)
        truth = random_square(rng, side, (120 + rng.uniform(-8, 8), 120 + rng.uniform(-8, 8)))
        bits = rng.random((6, 6)) < 0.5
        img = render_marker_pattern(truth, bits, rng.uniform(0.3, 1.2), rng.uniform(0, 4), trial)
        rough = truth + rng.uniform(-1.5, 1.5, truth.shape)
        a = RUST.refine_quad(img, rough)
        b = PY.refine_quad(img, rough)
        assert (a.ok, a.reason) == (b.ok, b.reason), trial
        assert float(np.abs(a.corners - b.corners).max()) < 1e-6
        np.testing.assert_array_equal(a.edge_points, b.edge_points)


def test_backends_agree_through_the_lens() -> None:
    squares = [
        np.array([[0.15, -0.25], [0.55, -0.22], [0.52, 0.18], [0.12, 0.15]]),
        np.array([[-0.6, -0.1], [-0.45, -0.12], [-0.44, 0.03], [-0.59, 0.05]]),
        np.array([[-0.05, 0.3], [0.02, 0.3], [0.02, 0.37], [-0.05, 0.37]]),
    ]
    rng = np.random.default_rng(3)
    for i, sq in enumerate(squares):
        img, truth = render_square_through_lens(sq, blur=0.7, noise=2.0, seed=i)
        rough = truth + rng.uniform(-1, 1, truth.shape)
        a = RUST.refine_quad(img, rough, K_THESIS, D_THESIS)
        b = PY.refine_quad(img, rough, K_THESIS, D_THESIS)
        assert a.ok and b.ok, (a.reason, b.reason)
        assert float(np.abs(a.corners - b.corners).max()) < 1e-6


def test_distorted_edges_are_fitted_in_undistorted_space(core: ModuleType) -> None:
    # A large quad near the image edge: its sides bow by several pixels in the image.
    sq = np.array([[0.15, -0.25], [0.6, -0.22], [0.57, 0.2], [0.12, 0.17]])
    img, truth = render_square_through_lens(sq, blur=0.7)
    rough = truth + np.array([[1.0, -0.8], [-0.7, 0.9], [0.6, 1.0], [-1.0, -0.5]])
    with_lens = core.refine_quad(img, rough, K_THESIS, D_THESIS)
    assert with_lens.ok, with_lens.reason
    err_lens = corner_rms(with_lens.corners, truth)
    assert err_lens < 0.05
    # Straight lines in the distorted image miss the corners of the curved edges.
    plain = core.refine_quad(img, rough)
    assert not plain.ok or corner_rms(plain.corners, truth) > 3 * err_lens


def test_quad_cut_by_the_image_border_is_refused(core: ModuleType) -> None:
    truth = np.array([[-12.0, 50.0], [40.0, 50.0], [40.0, 100.0], [-12.0, 100.0]])
    img = render_square(truth, shape=(160, 160))
    rough = truth.copy()
    rough[:, 0] = np.maximum(rough[:, 0], 0.0)  # what a detector sees: corners on the border
    res = core.refine_quad(img, rough)
    assert not res.ok
    assert "edge" in res.reason
    np.testing.assert_array_equal(res.corners, rough)


def test_flat_image_and_wrong_place_are_refused(core: ModuleType) -> None:
    flat = np.full((100, 100), 128, np.uint8)
    quad = np.array([[20.0, 20.0], [70.0, 20.0], [70.0, 70.0], [20.0, 70.0]])
    res = core.refine_quad(flat, quad)
    assert not res.ok
    assert "usable points" in res.reason


def test_an_occluded_stretch_of_edge_is_rejected_as_outliers(core: ModuleType) -> None:
    truth = np.array([[60.0, 60.3], [160.2, 60.0], [160.0, 160.4], [60.1, 160.0]])
    img = render_square(truth, blur=0.8, noise=1.0)
    # A bright object covers a fifth of the top edge, cutting into the square.
    img[50:66, 90:110] = 220
    res = core.refine_quad(img, truth + 0.8)
    assert res.ok, res.reason
    assert corner_rms(res.corners, truth) < 0.08


def test_both_windings_keep_their_order(core: ModuleType) -> None:
    truth = np.array([[50.0, 40.0], [120.0, 45.0], [115.0, 115.0], [45.0, 110.0]])
    img = render_square(truth, shape=(160, 160), blur=0.6)
    for quad in (truth, truth[::-1].copy()):
        res = core.refine_quad(img, quad + 0.5)
        assert res.ok, res.reason
        assert corner_rms(res.corners, quad) < 0.05


def test_argument_errors_name_the_argument(core: ModuleType) -> None:
    img = np.full((50, 50), 100, np.uint8)
    quad = np.array([[10.0, 10.0], [40.0, 10.0], [40.0, 40.0], [10.0, 40.0]])
    with pytest.raises(TypeError, match="image"):
        core.refine_quad(img.astype(np.float32), quad)
    with pytest.raises(TypeError, match="image"):
        core.refine_quad([[0, 1], [2, 3]], quad)
    with pytest.raises(ValueError, match="image"):
        core.refine_quad(np.zeros((50, 50, 3), np.uint8), quad)
    with pytest.raises(ValueError, match="C-contiguous"):
        core.refine_quad(np.zeros((50, 100), np.uint8)[:, ::2], quad)
    with pytest.raises(ValueError, match="corners_px"):
        core.refine_quad(img, quad[:3])
    with pytest.raises(TypeError, match="corners_px"):
        core.refine_quad(img, quad.astype(np.float32))
    bad = quad.copy()
    bad[2, 1] = math.nan
    with pytest.raises(ValueError, match="corners_px"):
        core.refine_quad(img, bad)
    with pytest.raises(ValueError, match="search_px"):
        core.refine_quad(img, quad, search_px=0.0)
    with pytest.raises(ValueError, match="search_px"):
        core.refine_quad(img, quad, search_px=50.0)
    with pytest.raises(ValueError, match="dist_coeffs"):
        core.refine_quad(img, quad, K_THESIS, np.zeros(3))
    with pytest.raises(ValueError, match="dist_coeffs"):
        core.refine_quad(img, quad, None, D_THESIS)
    with pytest.raises(ValueError, match="camera_matrix"):
        core.refine_quad(img, quad, np.eye(3) * 2.0, D_THESIS)


# Corners about 250-270 px from the principal point: beyond the thesis polynomial's fold.
FLAT_PAST_THE_FOLD = np.array([[95.0, 70.0], [505.0, 58.0], [520.0, 445.0], [110.0, 450.0]])


def test_corners_past_the_lens_fold_come_from_curved_edges(core: ModuleType) -> None:
    img, truth = render_warped_square(FLAT_PAST_THE_FOLD, blur=0.7, noise=2.0, seed=1)
    rough = truth + np.array([[1.2, -0.8], [-0.9, 1.0], [0.7, 1.1], [-1.1, -0.6]])
    res = core.refine_quad(img, rough, K_THESIS, D_THESIS, search_px=2.5)
    assert res.ok, res.reason
    assert res.method == "curves"
    err = corner_rms(res.corners, truth)
    assert err < 0.1
    # Straight whole-edge lines in the image miss the corners of the bowed edges.
    plain = core.refine_quad(img, rough, search_px=2.5)
    assert plain.method == "lines"
    assert not plain.ok or corner_rms(plain.corners, truth) > 3 * err


def test_backends_agree_on_curved_edges() -> None:
    rng = np.random.default_rng(11)
    for trial in range(6):
        flat = FLAT_PAST_THE_FOLD + rng.uniform(-15, 15, (4, 2))
        img, truth = render_warped_square(flat, blur=rng.uniform(0.4, 1.0), noise=2.0, seed=trial)
        rough = truth + rng.uniform(-1.5, 1.5, truth.shape)
        a = RUST.refine_quad(img, rough, K_THESIS, D_THESIS, search_px=2.5)
        b = PY.refine_quad(img, rough, K_THESIS, D_THESIS, search_px=2.5)
        assert (a.ok, a.method, a.reason) == (b.ok, b.method, b.reason), trial
        assert a.ok, a.reason
        assert float(np.abs(a.corners - b.corners).max()) < 1e-6
        np.testing.assert_array_equal(a.edge_points, b.edge_points)


def test_curved_quad_cut_by_the_image_border_is_refused(core: ModuleType) -> None:
    flat = FLAT_PAST_THE_FOLD - np.array([200.0, 0.0])
    img, truth = render_warped_square(flat, blur=0.7)
    assert truth[0, 0] < -20 and truth[3, 0] < -20  # the left edge is out of the image
    rough = truth.copy()
    rough[:, 0] = np.maximum(rough[:, 0], 0.0)  # what a detector sees: corners on the border
    res = core.refine_quad(img, rough, K_THESIS, D_THESIS, search_px=2.5)
    assert res.method == "curves"
    assert not res.ok
    np.testing.assert_array_equal(res.corners, rough)


def test_corner_past_the_lens_fold_on_a_flat_image_is_refused(core: ModuleType) -> None:
    img = np.full((480, 640), 200, np.uint8)
    quad = np.array([[2.0, 2.0], [40.0, 2.0], [40.0, 40.0], [2.0, 40.0]])
    res = core.refine_quad(img, quad, K_THESIS, D_THESIS)
    assert not res.ok
    assert res.method == "curves"
    assert "usable points" in res.reason


def test_corners_close_to_the_fold_are_not_straightened(core: ModuleType) -> None:
    # Right of the principal point the thesis polynomial has squeezed the image to half its
    # area by ~215 px and folds at ~222 px: a corner in between can still be undistorted, but
    # is not trusted to straighten the edges (curves); well inside, lines.
    img = np.full((480, 640), 200, np.uint8)
    centre = K_THESIS[:2, 2]
    for right, method in ((200.0, "lines"), (218.0, "curves")):
        quad = np.array([[150.0, -4.0], [right, -4.0], [right, 4.0], [150.0, 4.0]]) + centre
        np.testing.assert_allclose(  # the corners have a ray
            _distort(core.undistort_points(quad, K_THESIS, D_THESIS)), quad, atol=1e-6
        )
        res = core.refine_quad(img, quad, K_THESIS, D_THESIS)
        assert res.method == method, right
        assert not res.ok


# --- sampling through a quad (the code reading and border checks) ---------------------------
def test_sample_quad_reads_through_the_homography(core: ModuleType) -> None:
    """On a ramp image (bilinear interpolation of a plane is exact) each sample is the ramp at
    the point OpenCV's square-to-quad homography maps it to."""
    ys, xs = np.mgrid[0:60, 0:60]
    image = (2 * xs + 1 * ys).astype(np.uint8)
    quad = np.array([[10.3, 8.1], [47.9, 12.6], [51.2, 50.4], [6.7, 44.2]])
    rng = np.random.default_rng(3)
    uv = rng.uniform(-0.1, 1.1, (200, 2))
    got = core.sample_quad(image, quad, uv)
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    H = cv2.findHomography(unit, quad)[0]
    px = cv2.perspectiveTransform(uv.reshape(-1, 1, 2), H).reshape(-1, 2)
    np.testing.assert_allclose(got, 2 * px[:, 0] + px[:, 1], atol=1e-6)


def test_sample_quad_refuses_points_outside_and_flat_quads(core: ModuleType) -> None:
    image = np.full((20, 20), 100, dtype=np.uint8)
    quad = np.array([[2.0, 2.0], [17.0, 2.0], [17.0, 17.0], [2.0, 17.0]])
    inside = np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])
    np.testing.assert_array_equal(core.sample_quad(image, quad, inside), [100.0] * 3)
    assert core.sample_quad(image, quad, np.array([[0.5, 0.5], [1.2, 0.5]])) is None
    line = np.array([[1.0, 1.0], [5.0, 5.0], [9.0, 9.0], [13.0, 13.0]])
    assert core.sample_quad(image, line, inside) is None
    assert core.sample_quad(image, quad, np.zeros((0, 2))).shape == (0,)
    with pytest.raises(TypeError, match=r"^image"):
        core.sample_quad(image.astype(np.float64), quad, inside)
    with pytest.raises(ValueError, match=r"^points_uv"):
        core.sample_quad(image, quad, np.array([[np.nan, 0.0]]))
