"""`cfvision map` on real photographs: the four views of OpenCV's ChArUco tutorial board
(opencv/opencv_contrib, modules/aruco/tutorials/aruco_calibration/images, Apache-2.0; 5x7
squares, DICT_6X6_250, 17 markers) from the development set of real photos. The camera is
calibrated from the same four views with `cfvision calibrate`; the map must then hold the
board's known layout: every marker on one plane, their centres on the board's square grid (the
centres of the white squares) up to a similarity, the scale near the nominal marker/square
ratio. Skipped without the photos (tests/vision/test_detector_real.py says where they are)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.cli import main
from cfvision.commands.errors import EXIT_OK
from tests.vision.test_detector_real import REAL_PHOTOS

BOARD_PHOTOS = sorted(
    (REAL_PHOTOS / "images" / "opencv+opencv_contrib").glob("*aruco_calibration_images_img_*")
)
SQUARE_M, MARKER_M = 0.04, 0.02  # the tutorial's board (nominal: the print's scale is unknown)

pytestmark = pytest.mark.skipif(len(BOARD_PHOTOS) != 4, reason="no real photos here")


def _cfvision(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _layout(n: int) -> np.ndarray:
    """Centres of the first `n` markers: a ChArUco board's markers fill its white squares
    row by row (5 columns: rows 0, 2, ... in columns 1 and 3, the others in 0, 2 and 4)."""
    out = []
    for row in range(7):
        for col in (1, 3) if row % 2 == 0 else (0, 2, 4):
            out.append((col * SQUARE_M, -row * SQUARE_M, 0.0))
    return np.array(out[:n])


def test_the_map_of_a_real_board_holds_its_layout(tmp_path: Path) -> None:
    views = tmp_path / "views"
    views.mkdir()
    for photo in BOARD_PHOTOS:
        shutil.copy(photo, views / photo.name)
    calib = tmp_path / "calib.yaml"
    code, _, err = _cfvision(
        "calibrate", str(views), "--charuco", "7x5", "--square-mm", "40", "--marker-mm", "20",
        "--dict", "DICT_6X6_250", "--min-views", "3", "--force", "--out", str(calib),
    )  # fmt: skip
    assert code == EXIT_OK, err
    code, out, err = _cfvision(
        "map", str(views), "--dict", "DICT_6X6_250", "--marker-length", str(MARKER_M),
        "--calib", str(calib), "--origin", "0", "--out", str(tmp_path / "map.yaml"), "--json",
    )  # fmt: skip
    assert code == EXIT_OK, err
    s = json.loads(out)
    markers = sorted(s["markers"], key=lambda m: m["id"])
    assert [m["id"] for m in markers] == list(range(17)) and s["views_used"] == 4
    assert s["reprojection_rms_px"] < 0.5
    P = np.array([m["t_m"] for m in markers])
    L = _layout(len(markers))
    # the best similarity from the layout onto the map (Umeyama 1991)
    X, Y = L - L.mean(axis=0), P - P.mean(axis=0)
    U, S, Vt = np.linalg.svd(Y.T @ X)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    scale = float((S * np.diag(D)).sum() / (X**2).sum())
    residual = np.linalg.norm(Y - scale * X @ R.T, axis=1)
    assert abs(scale - 1.0) < 0.03  # measured 1.014
    assert math.sqrt(float(np.mean(residual**2))) < 0.001  # measured 0.37 mm
    assert residual.max() < 0.002  # measured 0.81 mm
    # one plane: the centres within a millimetre of it, every marker's face along its normal
    _, _, vt = np.linalg.svd(Y)
    normal = vt[2]
    assert math.sqrt(float(np.mean((Y @ normal) ** 2))) < 0.001  # measured 0.32 mm
    for m in markers:
        R_m, _ = cv2.Rodrigues(np.array(m["rvec"]))
        assert math.degrees(math.acos(min(1.0, abs(float(R_m[:, 2] @ normal))))) < 4.0  # max 2.6
