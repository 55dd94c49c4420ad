"""`cfvision calibrate`: calibrating the simulator's camera from its own rendered ChArUco views
recovers the lens that drew them (checked against that lens, `sim.camera.lens.LensModel`),
the file it writes loads with the project's loader and undistorts like the true lens, saved
renders calibrate as a folder, and poor input is refused with the reason and nothing written.

The simulated lens here is the thesis camera's matrix (skew 0: `cv2.calibrateCamera` fits
none) with a mild distortion the Brown model holds over the whole frame. The thesis's own
calibration folds back 211 px from the principal point and the renderer continues it as a
straight line beyond (`LensModel.exact_radius`): no polynomial fits that whole frame, and the
command refuses it (test_the_thesis_brown_lens_is_refused).
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from cfvision.cli import main
from cfvision.sim.camera.lens import LensModel
from cfvision.vision.calibration import CameraCalibration, read_lens_file

BOARD = ["--charuco", "5x7", "--square-mm", "60", "--marker-mm", "45", "--dict", "DICT_4X4_50"]
TRUE_K = np.array([[248.1442, 0.0, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
TRUE_D = np.array([-0.02, 0.002, 0.001, -0.0005, 0.0])
VIEWS = 40


def cfvision_calibrate(*args: str) -> tuple[int, str, str]:
    """`cfvision calibrate ARGS` in this process: exit code, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["calibrate", *args])
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def truth() -> CameraCalibration:
    return CameraCalibration(TRUE_K, TRUE_D, (640, 480), name="mild")


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory, truth: CameraCalibration) -> dict[str, Any]:
    """One calibration of the simulated camera (noise sigma 2), its views saved as PNGs."""
    base = tmp_path_factory.mktemp("calibrate")
    lens_file = base / "truth.yaml"
    truth.save(lens_file)
    out = base / "calib.yaml"
    views = base / "views"
    code, stdout, stderr = cfvision_calibrate(
        "sim", *BOARD, "--sim-lens", str(lens_file), "--noise", "2", "--views", str(VIEWS),
        "--seed", "0", "--out", str(out), "--save-views", str(views), "--json",
    )  # fmt: skip
    assert code == 0, stderr
    return {"out": out, "views": views, "result": json.loads(stdout), "stderr": stderr}


def test_sim_calibration_recovers_the_lens(
    sim_run: dict[str, Any], truth: CameraCalibration
) -> None:
    r = sim_run["result"]
    assert r["accepted"] is True and r["refused"] == []
    assert abs(r["fx"] / truth.fx - 1.0) < 0.005
    assert abs(r["fy"] / truth.fy - 1.0) < 0.005
    assert abs(r["cx"] - truth.cx) < 3.0 and abs(r["cy"] - truth.cy) < 3.0
    assert r["rms_px"] < 0.3
    # the report's own truth comparison says the same
    assert r["sim_truth"]["fx"] == pytest.approx(truth.fx)
    assert r["sim_truth"]["fx_error_pct"] == pytest.approx(100 * (r["fx"] / truth.fx - 1), abs=1e-3)


def test_json_fields(sim_run: dict[str, Any]) -> None:
    r = sim_run["result"]
    assert r["model"] == "brown5" and (r["image_width"], r["image_height"]) == (640, 480)
    assert r["views_used"] == VIEWS == len(r["per_view_rms_px"])
    assert r["frames_seen"] >= r["views_used"]
    per_view = [v["rms_px"] for v in r["per_view_rms_px"]]
    # the overall RMS is the corner-weighted mean of the views' squares: between their extremes
    assert min(per_view) <= r["rms_px"] <= max(per_view)
    assert all(v["view"].startswith("sim frame ") for v in r["per_view_rms_px"])
    assert 0.6 < r["coverage"] <= 1.0
    assert r["distortion_names"] == ["k1", "k2", "p1", "p2", "k3"] and len(r["distortion"]) == 5
    # the true lens never folds; the fit must not invent a fold inside the frame
    assert r["folds_inside_frame"] is False
    assert r["invertible_radius_px"] is None or r["invertible_radius_px"] > 400
    assert r["frame_corner_radius_px"] == pytest.approx(
        max(np.hypot(x - r["cx"], y - r["cy"]) for x in (0, 639) for y in (0, 479)), abs=1e-2
    )
    assert r["written"] == str(sim_run["out"])
    # progress went to stderr as the views came: the count and the coverage
    lines = [ln for ln in sim_run["stderr"].splitlines() if ln.startswith("view ")]
    assert len(lines) == VIEWS and lines[-1].startswith(f"view {VIEWS}/{VIEWS} kept")
    assert f"coverage {100 * r['coverage']:.0f} %" in lines[-1]


def test_written_file_loads_and_undistorts_like_the_true_lens(
    sim_run: dict[str, Any], truth: CameraCalibration
) -> None:
    cal = CameraCalibration.load(sim_run["out"])
    r = sim_run["result"]
    assert cal.image_size == (640, 480)
    assert (cal.fx, cal.fy, cal.cx, cal.cy) == pytest.approx((r["fx"], r["fy"], r["cx"], r["cy"]))
    lens = read_lens_file(sim_run["out"])
    assert lens.model == "brown5"
    # The valid region: within 300 px of the principal point, where both lenses are one-to-one
    # and most of the board's corners fell. The true lens's ray of each pixel there must come
    # back through the fitted model to the same pixel, within 1.5 px (over seeds 0-4 at 40
    # views the worst is 1.8 px: cx, cy and the tangential terms trade off within the noise).
    uu, vv = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    px = np.column_stack([uu.ravel(), vv.ravel()])
    px = px[np.hypot(px[:, 0] - truth.cx, px[:, 1] - truth.cy) < 300.0]
    tx, ty = LensModel(truth).rays(px[:, 0], px[:, 1])
    back = cal.pixels_from_normalized(np.column_stack([tx, ty]))
    err = np.hypot(*(back - px).T)
    assert err.max() < 1.5 and err.mean() < 0.75
    # and undistorting them (the loader's inverse) lands on the true rays: within 2 px of the
    # undistorted image (normalised error times f; the lens stretches the periphery there)
    xy, ok = cal.normalized_from_pixels(px)
    assert ok.all()
    assert np.hypot(xy[:, 0] - tx, xy[:, 1] - ty).max() * truth.fx < 2.0
    np.testing.assert_allclose(lens.undistort(px), xy, atol=1e-9)


def test_folder_of_saved_renders_calibrates(
    sim_run: dict[str, Any], truth: CameraCalibration, tmp_path: Path
) -> None:
    pngs = sorted(sim_run["views"].glob("*.png"))
    assert len(pngs) == VIEWS
    out = tmp_path / "again.json"  # FileStorage JSON: the format follows the extension
    code, stdout, stderr = cfvision_calibrate(
        str(sim_run["views"]), *BOARD, "--out", str(out), "--json"
    )
    assert code == 0, stderr
    r = json.loads(stdout)
    assert r["views_used"] == VIEWS == r["frames_seen"]  # a folder: every image is used
    assert abs(r["fx"] / truth.fx - 1.0) < 0.005 and r["rms_px"] < 0.3
    # the same views, so the same fit
    assert r["fx"] == pytest.approx(sim_run["result"]["fx"], rel=1e-6)
    assert CameraCalibration.load(out).fx == pytest.approx(r["fx"])


def test_too_few_views_are_refused(sim_run: dict[str, Any], tmp_path: Path) -> None:
    folder = tmp_path / "few"
    folder.mkdir()
    for p in sorted(sim_run["views"].glob("*.png"))[:4]:
        shutil.copy(p, folder / p.name)
    out = tmp_path / "few.yaml"
    code, stdout, stderr = cfvision_calibrate(str(folder), *BOARD, "--out", str(out))
    assert code == 2
    assert "too few views: 4 with the board, at least 10 needed" in stderr
    assert "nothing written" in stderr and not out.exists()
    # the minimum is an option; --force writes a refused calibration anyway
    code, _, stderr = cfvision_calibrate(str(folder), *BOARD, "--out", str(out), "--min-views", "4")
    assert code == 2 and "poor coverage" in stderr and not out.exists()
    code, stdout, stderr = cfvision_calibrate(str(folder), *BOARD, "--out", str(out), "--force")
    assert code == 0 and out.exists() and "written anyway" in stdout


def test_folder_without_a_board_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"noise_{k}.png"), rng.integers(0, 256, (480, 640), np.uint8))
    out = tmp_path / "calib.yaml"
    code, _, stderr = cfvision_calibrate(str(tmp_path), *BOARD, "--out", str(out))
    assert code == 2
    assert "no ChArUco board 5x7 DICT_4X4_50 found in any of the 3 frames" in stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--charuco", "7by5"], "expected ROWSxCOLS"),
        (["--charuco", "1x5"], "at least 2x2 squares"),
        (["--charuco", "7x5", "--marker-mm", "40", "--square-mm", "30"], "--marker-mm"),
        (["--charuco", "7x5", "--dict", "DICT_NOPE"], "--dict"),
        (["--charuco", "7x5", "--model", "pinhole"], "invalid choice: 'pinhole'"),
        (["--charuco", "7x5", "--out", "calib.txt"], "--out"),
        (["--charuco", "7x5", "--views", "2"], "--views"),
    ],
)
def test_bad_arguments(tmp_path: Path, args: list[str], message: str) -> None:
    code, _, stderr = cfvision_calibrate("sim", *args)
    assert code == 2 and message in stderr
    assert "Traceback" not in stderr


def test_missing_source(tmp_path: Path) -> None:
    code, _, stderr = cfvision_calibrate(str(tmp_path / "nope"), "--charuco", "7x5")
    assert code == 2 and "no such file or folder" in stderr


def test_printed_board_is_the_board_looked_for(tmp_path: Path) -> None:
    """What `cfvision marker --charuco` prints, `cfvision calibrate` finds, every inner corner."""
    from cfvision.vision.charuco import CharucoSpec
    from cfvision.vision.lens_fit import ViewCollector

    png = tmp_path / "board.png"
    board_args = ["--charuco", "5x7", "--square-mm", "25", "--marker-mm", "18"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["marker", *board_args, "--out", str(png), "--dpi", "100"]) == 0
    image = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    spec = CharucoSpec("ARUCO_MIP_36h12", (5, 7), 25.0, 18.0)
    collector = ViewCollector(spec, keep_all=True)
    assert collector.offer(image, "board.png") == "kept"
    assert sorted(collector.views[0].ids.tolist()) == list(range(spec.inner_corners))


def test_the_thesis_brown_lens_is_refused(tmp_path: Path) -> None:
    """The thesis calibration as a simulated lens (folded and continued linearly past 211 px)
    is no Brown lens over the frame: the fit misses by pixels and is refused."""
    out = tmp_path / "calib.yaml"
    code, stdout, stderr = cfvision_calibrate(
        "sim", *BOARD, "--sim-lens", "thesis", "--views", "15", "--out", str(out), "--json"
    )
    assert code == 2 and not out.exists()
    r = json.loads(stdout)
    assert r["accepted"] is False and r["written"] is None
    assert r["rms_px"] > 0.8 and any("RMS reprojection error" in m for m in r["refused"])
    assert "RMS reprojection error" in stderr
    # its truth is the thesis camera
    assert r["sim_truth"]["fx"] == pytest.approx(CameraCalibration.thesis_default().fx)


def test_fisheye_file_is_read_for_the_core_too(tmp_path: Path) -> None:
    path = tmp_path / "fish.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("model", "fisheye")
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", TRUE_K)
    fs.write("distortion_coefficients", np.array([[0.3, 0.1, -0.05, 0.08]]))
    fs.release()
    lens = read_lens_file(path)
    assert lens.model == "fisheye" and lens.dist_coeffs.tolist() == [0.3, 0.1, -0.05, 0.08]
    cal = CameraCalibration.load(path)
    assert cal.model == "fisheye" and cal == lens.to_calibration()
    # the calibration's lens is the file's (cv2.fisheye's) lens
    pts = np.array([[0.3, -0.2, 1.0], [1.2, 0.9, 1.0]])
    np.testing.assert_allclose(cal.project(pts), lens.project(pts), atol=1e-9)


def test_video_keeps_only_views_that_add_something(sim_run: dict[str, Any], tmp_path: Path) -> None:
    """A video is a live source: a frame shown again adds no cell and no tilt, so it is not
    kept a second time; collection stops at --views."""
    pngs = sorted(sim_run["views"].glob("*.png"))[:12]
    video = tmp_path / "views.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480), False)
    assert writer.isOpened()
    for p in pngs:
        image = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        for _ in range(3):  # each view held for three frames
            writer.write(image)
    writer.release()
    out = tmp_path / "video.yaml"
    code, stdout, stderr = cfvision_calibrate(
        str(video), *BOARD, "--out", str(out), "--json", "--views", "30", "--force"
    )
    assert code == 0, stderr
    r = json.loads(stdout)
    assert r["frames_seen"] == 36 and r["frames_with_board"] == 36
    kept = [int(v["view"].rsplit(" ", 1)[1]) for v in r["per_view_rms_px"]]
    assert r["views_used"] <= 12 and all(k % 3 == 0 for k in kept)  # never a repeat
    code, stdout, _ = cfvision_calibrate(
        str(video), *BOARD, "--out", str(out), "--json", "--views", "4", "--force"
    )
    assert json.loads(stdout)["views_used"] == 4


def test_camera_that_does_not_open(tmp_path: Path) -> None:
    code, _, stderr = cfvision_calibrate("97", *BOARD, "--out", str(tmp_path / "c.yaml"))
    assert code == 2 and "cannot open camera 97" in stderr
