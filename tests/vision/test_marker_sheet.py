"""`cfvision marker`: the sheet is read back as a printer and a camera would take it: the PDF's
page size and the marker's drawn size in points, the SVG's page, and OpenCV detecting the
marker (and the ChArUco board) in a raster of it at the true scale."""

from __future__ import annotations

import re
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.vision.dictionaries import aruco_dictionary
from cfvision.vision.sheet import PAPERS_MM, SheetError, charuco_sheet, marker_sheet

PT_PER_MM = 72.0 / 25.4


def _cfvision(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cfvision.cli", "marker", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _filled_paths(pdf: bytes) -> list[list[tuple[float, float]]]:
    """The points of every filled path in the PDF's page content (the streams that clip to the
    page; font glyphs live in streams of their own)."""
    paths: list[list[tuple[float, float]]] = []
    for raw in re.findall(rb"stream\r?\n(.*?)\r?\nendstream", pdf, re.S):
        try:
            text = zlib.decompress(raw).decode("latin-1")
        except zlib.error:
            continue
        if " re W n" not in text:
            continue
        points: list[tuple[float, float]] = []
        for line in text.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[2] in ("m", "l"):
                points.append((float(parts[0]), float(parts[1])))
            elif parts[-1:] == ["f"] and points:
                paths.append(points)
                points = []
            elif parts[-1:] in (["S"], ["n"]):
                points = []
    return paths


@pytest.mark.parametrize("paper", ["a4", "letter"])
def test_pdf_has_the_page_and_the_marker_at_true_size(tmp_path: Path, paper: str) -> None:
    result = _cfvision("--out", "m.pdf", "--paper", paper, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "m.pdf" in result.stdout
    pdf = (tmp_path / "m.pdf").read_bytes()
    box = re.search(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
    assert box is not None
    width_mm, height_mm = PAPERS_MM[paper]
    assert float(box.group(1)) == pytest.approx(width_mm * PT_PER_MM, abs=0.01)
    assert float(box.group(2)) == pytest.approx(height_mm * PT_PER_MM, abs=0.01)
    paths = _filled_paths(pdf)[1:]  # the first is the page's white background
    xs = [x for path in paths for x, _ in path]
    ys = [y for path in paths for _, y in path]
    side_pt = 200.0 * PT_PER_MM
    assert max(xs) - min(xs) == pytest.approx(side_pt, abs=0.01)
    assert max(ys) - min(ys) == pytest.approx(side_pt, abs=0.01)
    assert (min(xs) + max(xs)) / 2 == pytest.approx(width_mm * PT_PER_MM / 2, abs=0.01)
    # The black area is the marker's black modules, no more, no less.
    area = sum(
        abs(sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(p, p[1:] + p[:1], strict=True))) / 2
        for p in paths
    )
    image = cv2.aruco.generateImageMarker(aruco_dictionary("ARUCO_MIP_36h12"), 24, 8, borderBits=1)
    module_pt = side_pt / 8
    assert area == pytest.approx(int((image < 128).sum()) * module_pt**2, rel=1e-6)


def test_svg_page_size(tmp_path: Path) -> None:
    assert _cfvision("--out", "m.svg", cwd=tmp_path).returncode == 0
    svg = (tmp_path / "m.svg").read_text()
    width = re.search(r'<svg[^>]*width="([\d.]+)pt"', svg)
    assert width is not None and float(width.group(1)) == pytest.approx(210 * PT_PER_MM, abs=0.01)


def test_png_raster_is_detected_at_true_scale(tmp_path: Path) -> None:
    dpi = 100
    result = _cfvision("--out", "m.png", "--dpi", str(dpi), "--id", "7", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    gray = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_allclose(gray.shape, (297 / 25.4 * dpi, 210 / 25.4 * dpi), atol=1.0)
    detector = cv2.aruco.ArucoDetector(aruco_dictionary("ARUCO_MIP_36h12"))
    corners, ids, _ = detector.detectMarkers(gray)
    assert ids is not None and ids.ravel().tolist() == [7]
    quad = corners[0].reshape(4, 2)
    sides = np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1)
    np.testing.assert_allclose(sides, 200 / 25.4 * dpi, atol=2.0)


def test_charuco_board_is_detected_with_every_corner(tmp_path: Path) -> None:
    dpi = 100
    result = _cfvision(
        "--charuco", "7x5", "--square-mm", "30", "--marker-mm", "22", "--dict", "DICT_5X5_100",
        "--out", "board.png", "--dpi", str(dpi), cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    gray = cv2.imread(str(tmp_path / "board.png"), cv2.IMREAD_GRAYSCALE)
    board = cv2.aruco.CharucoBoard((5, 7), 0.030, 0.022, aruco_dictionary("DICT_5X5_100"))
    charuco_corners, charuco_ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    assert charuco_ids is not None and len(charuco_ids) == 6 * 4
    points = charuco_corners.reshape(-1, 2)[np.argsort(charuco_ids.ravel())]
    # Neighbouring inner corners are one square apart on the page.
    steps = np.linalg.norm(np.diff(points.reshape(6, 4, 2), axis=1), axis=2)
    np.testing.assert_allclose(steps, 30 / 25.4 * dpi, atol=1.0)


def test_sheets_that_do_not_fit_or_make_sense_are_refused() -> None:
    with pytest.raises(SheetError, match="--size-mm"):
        marker_sheet("ARUCO_MIP_36h12", 24, 250.0, paper="a4")
    assert marker_sheet("ARUCO_MIP_36h12", 24, 250.0, paper="a3").quiet_zone_mm > 5.0
    with pytest.raises(SheetError, match="--id"):
        marker_sheet("ARUCO_MIP_36h12", 250, 100.0)
    with pytest.raises(SheetError, match="--marker-mm"):
        charuco_sheet("DICT_5X5_100", (5, 7), 30.0, 31.0)
    with pytest.raises(SheetError, match="--charuco"):
        charuco_sheet("DICT_4X4_50", (11, 11), 15.0, 11.0)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--size-mm", "250"], "--size-mm"),
        (["--size-mm", "nan"], "--size-mm"),
        (["--id", "-1"], "--id"),
        (["--dict", "NOPE"], "dictionary"),
        (["--out", "m.jpg"], "--out"),
        (["--charuco", "seven"], "--charuco"),
        (["--dpi", "5", "--out", "m.png"], "--dpi"),
    ],
)
def test_bad_arguments_are_one_line_and_write_nothing(
    tmp_path: Path, args: list[str], names: str
) -> None:
    result = _cfvision(*args, cwd=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_existing_file_is_kept_without_force(tmp_path: Path) -> None:
    (tmp_path / "marker.pdf").write_text("mine")
    result = _cfvision(cwd=tmp_path)
    assert result.returncode == 2 and "--force" in result.stderr
    assert (tmp_path / "marker.pdf").read_text() == "mine"
    assert _cfvision("--force", cwd=tmp_path).returncode == 0
    assert (tmp_path / "marker.pdf").read_bytes().startswith(b"%PDF")
