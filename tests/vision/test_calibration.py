"""Calibration files: OpenCV FileStorage (as cv2 writes them), thesis-style YAML, validation."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from cfvision.vision.calibration import CalibrationError, CameraCalibration

THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])


def write_with_cv2(path: Path, entries: dict[str, object]) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()


def test_thesis_default_numbers() -> None:
    cal = CameraCalibration.thesis_default()
    np.testing.assert_array_equal(cal.camera_matrix, THESIS_K)
    np.testing.assert_array_equal(cal.dist_coeffs, THESIS_D)
    assert cal.image_size == (640, 480)
    assert (cal.fx, cal.fy, cal.cx, cal.cy, cal.skew) == (
        248.1442,
        244.0496,
        308.4223,
        255.1080,
        -0.2630,
    )
    assert cal.camera_matrix.dtype == np.float64 and cal.dist_coeffs.shape == (5,)
    with pytest.raises(ValueError):
        cal.camera_matrix[0, 0] = 1.0  # read-only: the dataclass is frozen all the way down


@pytest.mark.parametrize("ext", ["yaml", "yml", "xml", "json"])
def test_save_load_round_trip(tmp_path: Path, ext: str) -> None:
    cal = CameraCalibration(THESIS_K * [[1.1], [1.0], [1.0]], THESIS_D[::-1], (800, 600), "cam2")
    path = tmp_path / f"cal.{ext}"
    cal.save(path)
    assert CameraCalibration.load(path) == cal


@pytest.mark.parametrize(
    ("ext", "k_key", "d_key"),
    [
        ("yaml", "camera_matrix", "distortion_coefficients"),
        ("xml", "cameraMatrix", "dist_coeffs"),
        ("yaml", "K", "D"),
        ("json", "camera_matrix", "distortion_coefficients"),
    ],
)
def test_reads_files_written_by_cv2_filestorage(
    tmp_path: Path, ext: str, k_key: str, d_key: str
) -> None:
    K = THESIS_K.copy()
    K[0, 1] = 0.0
    path = tmp_path / f"opencv.{ext}"
    # OpenCV's calibration sample writes the distortion as a 5x1 column and sizes as ints.
    write_with_cv2(
        path,
        {
            "calibration_time": "today",
            "image_width": 1280,
            "image_height": 720,
            k_key: K,
            d_key: THESIS_D.reshape(5, 1),
            "avg_reprojection_error": 0.31,
        },
    )
    cal = CameraCalibration.load(path)
    np.testing.assert_array_equal(cal.camera_matrix, K)
    np.testing.assert_array_equal(cal.dist_coeffs, THESIS_D)
    assert cal.image_size == (1280, 720)


def test_reads_old_opencv_yaml_header_and_eight_coefficients(tmp_path: Path) -> None:
    # OpenCV 3/4 write "%YAML:1.0"; the rational model's extra terms are zero here.
    path = tmp_path / "old.yml"
    path.write_text(
        "%YAML:1.0\n---\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 500., 0., 320., 0., 510., 240., 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 8\n   dt: d\n"
        "   data: [ -0.1, 0.01, 0.001, -0.002, 0.0, 0., 0., 0. ]\n"
    )
    cal = CameraCalibration.load(path)
    assert (cal.fx, cal.fy, cal.cx, cal.cy) == (500.0, 510.0, 320.0, 240.0)
    np.testing.assert_array_equal(cal.dist_coeffs, [-0.1, 0.01, 0.001, -0.002, 0.0])
    assert cal.image_size == (640, 480)


def test_reads_thesis_style_yaml(tmp_path: Path) -> None:
    # What the thesis's calibration script dumped: yaml.dump of nested lists, dist_coeff 1x5.
    path = tmp_path / "calibration.yaml"
    data = {"camera_matrix": THESIS_K.tolist(), "dist_coeff": THESIS_D.reshape(1, 5).tolist()}
    path.write_text(yaml.dump(data))
    assert "!!" not in path.read_text()
    cal = CameraCalibration.load(path)
    assert cal == CameraCalibration(THESIS_K, THESIS_D, (640, 480))


def test_reads_ros_style_yaml(tmp_path: Path) -> None:
    path = tmp_path / "ros.yaml"
    path.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: cf\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [250, 0, 320, 0, 250, 240, 0, 0, 1]\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.1, 0, 0, 0.01]\n"
    )
    cal = CameraCalibration.load(path)
    assert (cal.fx, cal.cx) == (250.0, 320.0)
    np.testing.assert_array_equal(cal.dist_coeffs, [0.1, -0.1, 0, 0, 0.01])


def test_unsafe_yaml_tag_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.yaml"
    path.write_text("camera_matrix: !!python/object/apply:os.system ['true']\ndist_coeff: [0]\n")
    with pytest.raises(CalibrationError, match=r"evil\.yaml.*malformed YAML"):
        CameraCalibration.load(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"nope\.yaml: no such file"):
        CameraCalibration.load(tmp_path / "nope.yaml")


def _yaml(k: str, d: str, extra: str = "") -> str:
    return f"camera_matrix: {k}\ndist_coeff: {d}\n{extra}"


GOOD_K = "[[248.0, 0.0, 308.0], [0.0, 244.0, 255.0], [0.0, 0.0, 1.0]]"
GOOD_D = "[[0.2, -0.25, 0.0, 0.0, -0.07]]"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("camera_matrix: [[1, 2], [3\n", r"malformed YAML"),
        ("- just\n- a list\n", r"expected a mapping"),
        ("", r"expected a mapping"),
        (f"dist_coeff: {GOOD_D}\n", r"missing key camera_matrix"),
        (f"camera_matrix: {GOOD_K}\n", r"missing key distortion_coefficients"),
        (_yaml("[[1, 0], [0, 1]]", GOOD_D), r"'camera_matrix'.*3x3"),
        (_yaml("[[1, 0, 1], [0, 1, 1], [0, 0]]", GOOD_D), r"'camera_matrix'"),
        (_yaml("hello", GOOD_D), r"'camera_matrix'.*expected numbers"),
        (_yaml(GOOD_K, "[0.1, 0.2, 0.3]"), r"'dist_coeff'.*coefficients, got 3"),
        (_yaml(GOOD_K, "[[0.1, 0.2], [0.3, 0.4]]"), r"'dist_coeff'.*vector"),
        (_yaml(GOOD_K, "[0.1, .nan, 0, 0, 0]"), r"'dist_coeff'.*non-finite"),
        (_yaml("[[.inf, 0, 308], [0, 244, 255], [0, 0, 1]]", GOOD_D), r"'camera_matrix'.*finite"),
        (_yaml("[[0, 0, 308], [0, 244, 255], [0, 0, 1]]", GOOD_D), r"focal lengths"),
        (_yaml("[[248, 0, 308], [0, -244, 255], [0, 0, 1]]", GOOD_D), r"focal lengths"),
        (_yaml("[[248, 0, 308], [0, 244, 255], [0, 0, 2]]", GOOD_D), r"expected the form"),
        (_yaml("[[248, 0, 900], [0, 244, 255], [0, 0, 1]]", GOOD_D), r"principal point"),
        (_yaml(GOOD_K, "[0.1, 0, 0, 0, 0, 0.5, 0, 0, 0.2, 0, 0, 0]"), r"non-zero higher terms"),
        (_yaml(GOOD_K, GOOD_D, "model: fisheye\n"), r"fisheye model has 4 coefficients"),
        (_yaml(GOOD_K, GOOD_D, "model: kannala\n"), r"'model'.*unknown lens model"),
        (_yaml(GOOD_K, GOOD_D, "image_width: 640\n"), r"image_width/image_height"),
        (_yaml(GOOD_K, GOOD_D, "image_width: 640\nimage_height: -1\n"), r"'image_height'"),
        (_yaml(GOOD_K, GOOD_D, "image_width: 640.5\nimage_height: 480\n"), r"'image_width'"),
    ],
)
def test_malformed_thesis_style(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=r"bad\.yaml.*" + match):
        CameraCalibration.load(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("%YAML:1.0\n---\ncamera_matrix: [ 1, 2\n", r"malformed OpenCV file"),
        ('<?xml version="1.0"?>\n<opencv_storage><camera_matrix>', r"malformed OpenCV"),
        (
            "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 2\n   cols: 2\n"
            "   dt: d\n   data: [ 1., 0., 0., 1. ]\ndistortion_coefficients: [0, 0, 0, 0, 0]\n",
            r"'camera_matrix'.*3x3",
        ),
        ('{"camera_matrix": [1, 2, 3', r"malformed JSON"),
    ],
)
def test_malformed_opencv(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=r"bad\.yml.*" + match):
        CameraCalibration.load(path)


def test_non_utf8_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CalibrationError, match=r"bin\.yaml.*UTF-8"):
        CameraCalibration.load(path)


def test_constructor_validates() -> None:
    with pytest.raises(CalibrationError, match="focal lengths"):
        CameraCalibration(np.diag([-1.0, 1.0, 1.0]), np.zeros(5))
    with pytest.raises(CalibrationError, match="dist_coeffs"):
        CameraCalibration(THESIS_K, np.zeros(3))
    assert isinstance(CalibrationError("x"), ValueError)


def test_save_refuses_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"\.txt.*extension"):
        CameraCalibration.thesis_default().save(tmp_path / "cal.txt")


def test_projection_matches_opencv_and_inverts() -> None:
    cal = CameraCalibration.thesis_default()
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.6, 0.6, (500, 2)), np.ones(500)]) * rng.uniform(
        0.2, 3.0, (500, 1)
    )
    # cfvision's model is the full K with skew; OpenCV's projectPoints drops K[0, 1], so the
    # reference is its distorted normalised points (identity K) with the full K applied.
    xd, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), cal.dist_coeffs)
    ref = (np.column_stack([xd.reshape(-1, 2), np.ones(500)]) @ cal.camera_matrix.T)[:, :2]
    px = cal.project(pts)
    np.testing.assert_allclose(px, ref, atol=1e-9)
    np.testing.assert_allclose(
        cal.distorted_normalized_from_pixels(px), xd.reshape(-1, 2), atol=1e-12
    )
    xy, ok = cal.normalized_from_pixels(px)
    assert ok.all()
    np.testing.assert_allclose(xy, pts[:, :2] / pts[:, 2:], atol=1e-10)
    # the skew term is there: without it (OpenCV's projectPoints) u moves by skew * yd
    plain, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cal.camera_matrix, cal.dist_coeffs)
    du = px[:, 0] - plain.reshape(-1, 2)[:, 0]
    np.testing.assert_allclose(du, cal.skew * xd.reshape(-1, 2)[:, 1], atol=1e-9)
    assert np.abs(du).max() > 0.1


def test_fold_of_the_thesis_polynomial_is_flagged() -> None:
    # The thesis polynomial stops increasing at r ~ 0.98: pixels beyond have no ray.
    cal = CameraCalibration.thesis_default()
    r_max = cal.max_valid_radius()
    assert 0.97 < r_max < 0.99
    _, ok = cal.normalized_from_pixels([[cal.cx, cal.cy], [1.0, 1.0]])
    assert ok.tolist() == [True, False]


def test_the_whole_frame_thesis_lens_is_the_thesis_lens_where_that_is_valid() -> None:
    """Where the thesis's Brown model is one-to-one (0.7 of its fold) the rational model is it
    to 0.04 px; it is one-to-one over the whole frame, where the Brown model is not."""
    brown, wide = CameraCalibration.thesis_default(), CameraCalibration.thesis_whole_frame()
    assert wide.model == "rational" and wide.dist_coeffs.shape == (8,)
    np.testing.assert_array_equal(wide.camera_matrix, brown.camera_matrix)
    fold = brown.max_valid_radius()
    rng = np.random.default_rng(2)
    r = 0.7 * fold * np.sqrt(rng.uniform(0, 1, 2000))
    a = rng.uniform(0, 2 * np.pi, 2000)
    xy = np.c_[r * np.cos(a), r * np.sin(a)]
    assert np.abs(wide.pixels_from_normalized(xy) - brown.pixels_from_normalized(xy)).max() < 0.04
    assert wide.max_valid_radius() == math.inf
    u, v = np.meshgrid(np.arange(0, 640, 8.0), np.arange(0, 480, 8.0))
    px = np.c_[u.ravel(), v.ravel()]
    rays, ok = wide.normalized_from_pixels(px)
    assert ok.all()
    np.testing.assert_allclose(wide.pixels_from_normalized(rays), px, atol=1e-8)
    _, brown_ok = brown.normalized_from_pixels(px)
    assert brown_ok.mean() < 0.6  # half the frame beyond the Brown model's fold
    corner_deg = math.degrees(math.atan(np.hypot(*rays.T).max()))
    assert 65.0 < corner_deg < 80.0


@pytest.mark.parametrize("name", ["thesis_whole_frame", "fisheye"])
@pytest.mark.parametrize("ext", [".yaml", ".json"])
def test_every_model_saves_and_loads(tmp_path: Path, name: str, ext: str) -> None:
    if name == "fisheye":
        K = np.array([[300.0, 0.0, 321.5], [0.0, 299.0, 238.2], [0.0, 0.0, 1.0]])
        cal = CameraCalibration(K, [0.03, -0.01, 0.002, -0.0005], (640, 480), "f", "fisheye")
    else:
        cal = CameraCalibration.builtin(name)
    cal.save(tmp_path / f"cal{ext}")
    back = CameraCalibration.load(tmp_path / f"cal{ext}")
    assert back == cal and back.model == cal.model


def test_the_model_and_its_coefficient_count_are_checked() -> None:
    with pytest.raises(CalibrationError, match=r"dist_coeffs.*fisheye model has 4"):
        CameraCalibration(THESIS_K, THESIS_D, model="fisheye")
    with pytest.raises(CalibrationError, match=r"dist_coeffs.*8 coefficients are the rational"):
        CameraCalibration(THESIS_K, np.r_[THESIS_D, 0.1, 0.0, 0.0])
    with pytest.raises(CalibrationError, match=r"model.*unknown lens model"):
        CameraCalibration(THESIS_K, THESIS_D, model="kb8")
    # ROS's spelling is the rational model
    assert CameraCalibration(THESIS_K, np.zeros(8), model="rational_polynomial").model == "rational"
