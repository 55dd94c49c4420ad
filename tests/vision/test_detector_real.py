"""The detector on real photographs (not rendered) and on scenes with several markers of one
id.

The real photos are the development set described in its README (manifest.json, images/): the
folder is $CFVISION_REAL_PHOTOS, else shared/data/real-photos beside the repository; the test
is skipped without it."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from cfvision.benchmarks.vision import load_manifest, match_reference
from cfvision.vision import MarkerDetector
from cfvision.vision.dictionaries import aruco_dictionary, safe_correction_bits

F64 = npt.NDArray[np.float64]
REPO = Path(__file__).resolve().parents[2]


def _real_photos() -> Path:
    """$CFVISION_REAL_PHOTOS, else shared/data/real-photos beside the repository (or beside a
    folder holding it, for a git worktree)."""
    if os.environ.get("CFVISION_REAL_PHOTOS"):
        return Path(os.environ["CFVISION_REAL_PHOTOS"])
    for parent in REPO.parents:
        candidate = parent / "shared" / "data" / "real-photos"
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "data" / "real-photos"


REAL_PHOTOS = _real_photos()
# The reference is the union of OpenCV's default detector and AprilTag 3 (436 markers); the
# detector must find all but this many (it finds 434; OpenCV's default 423, 13 short).
RECALL_TOLERANCE = 4
# Markers found outside the reference that are real (looked at): the chessboard's marker 24,
# set in the board and missed by both reference detectors in these frames.
REAL_OUTSIDE_REFERENCE = {
    ("paroj+aruco/testdata_chessboard_chessboard_f084.png", 24),
    ("paroj+aruco/testdata_chessboard_chessboard_f108.png", 24),
}


@pytest.mark.skipif(not (REAL_PHOTOS / "manifest.json").is_file(), reason="no real photos")
def test_recall_on_real_photos_reaches_the_reference_union() -> None:
    found = total = 0
    false: list[tuple[str, int]] = []
    per_source: dict[str, list[int]] = {}
    for e in load_manifest(REAL_PHOTOS):
        gray = cv2.imread(str(REAL_PHOTOS / "images" / e["file"]), cv2.IMREAD_GRAYSCALE)
        assert gray is not None, e["file"]
        det = MarkerDetector(dictionary=e["dictionary"], tracking=False)
        hits, outside = match_reference(
            [(d.id, d.corners) for d in det.detect(gray)], e["reference"]
        )
        found += hits
        total += len(e["reference"])
        row = per_source.setdefault(e["repo"], [0, 0])
        row[0] += hits
        row[1] += len(e["reference"])
        false.extend(
            (e["file"], mid) for mid, _ in outside if (e["file"], mid) not in REAL_OUTSIDE_REFERENCE
        )
    assert found >= total - RECALL_TOLERANCE, per_source
    assert false == []


def _same_id_scene(rng: np.random.Generator) -> tuple[npt.NDArray[np.uint8], list[F64]]:
    """A 640x480 photo-like frame with five markers of id 7 (36h12), each at its own size and
    turn, blurred and noisy; their true corners in OpenCV's order."""
    canvas = np.full((480, 640), 200.0)
    dictionary = aruco_dictionary("ARUCO_MIP_36h12")
    truths = []
    for k, (cx, cy, side) in enumerate(
        [(110, 120, 70), (320, 110, 50), (520, 140, 90), (180, 350, 40), (450, 360, 110)]
    ):
        tile = cv2.aruco.generateImageMarker(dictionary, 7, 160).astype(np.float64)
        pad = 20  # the quiet zone
        tile = np.pad(tile, pad, constant_values=255.0)
        a = np.deg2rad(rng.uniform(-35, 35))
        s = side / 160.0
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) * s
        centre_tile = np.array([pad + 80.0, pad + 80.0])
        M = np.hstack([R, (np.array([cx, cy]) - R @ centre_tile)[:, None]])
        warped = cv2.warpAffine(tile, M, (640, 480), flags=cv2.INTER_AREA, borderValue=-1.0)
        canvas = np.where(warped >= 0, warped * 0.8 + 20, canvas)
        # Pixel (col, row) covers [col - 0.5, col + 0.5): the tile's corner is at -0.5.
        square = np.array([[0, 0], [160, 0], [160, 160], [0, 160]], dtype=np.float64) + pad - 0.5
        truths.append((R @ square.T).T + M[:, 2])
        del k
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.8) + rng.normal(0, 2.0, canvas.shape)
    return np.clip(canvas, 0, 255).astype(np.uint8), truths


def test_several_markers_of_one_id_are_each_detected_and_tracked() -> None:
    rng = np.random.default_rng(3)
    img, truths = _same_id_scene(rng)
    det = MarkerDetector(tracking=True)
    for frame in range(3):
        shifted = np.roll(img, 2 * frame, axis=1)
        dets = det.detect(shifted)
        assert len(dets) == len(truths)
        for truth in truths:
            t = truth + np.array([2.0 * frame, 0.0])
            near = [d for d in dets if np.linalg.norm(d.corners.mean(axis=0) - t.mean(axis=0)) < 5]
            assert len(near) == 1
            assert near[0].id == 7
            assert float(np.sqrt(((near[0].corners - t) ** 2).sum(axis=1).mean())) < 0.5
        # One track per marker, followed from frame to frame (none started anew).
        assert len(det._tracks) == len(truths)
        assert det._next_track == len(truths)


def test_safe_correction_bits_follow_the_dictionary_distance() -> None:
    # 36h11 (minimum distance 11) and the 6x6 dictionaries correct 2 bits, as AprilTag 3 does
    # by default; the dense 4x4/5x5 ones none.
    assert safe_correction_bits("APRILTAG_36h11") == 2
    assert safe_correction_bits("DICT_6X6_250") == 2
    assert safe_correction_bits("DICT_ARUCO_ORIGINAL") == 0
    assert safe_correction_bits("DICT_4X4_50") == 0


def test_near_corners_without_calibration_beat_opencv_subpix(backend: str) -> None:
    """At 0.2-0.5 m the thesis lens bends the border; with no calibration to straighten it
    the corners must still be no worse than OpenCV's SUBPIX on the same frames (straight
    lines on the curved edges were 0.68 px median against OpenCV's 0.2)."""
    from cfvision.sim.camera.effects import Effects
    from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
    from cfvision.vision.calibration import CameraCalibration

    camera = CameraCalibration.thesis_default()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    opencv = cv2.aruco.ArucoDetector(aruco_dictionary("ARUCO_MIP_36h12"), params)
    det = MarkerDetector(tracking=False, backend=backend)
    rng = np.random.default_rng(1)
    ours, theirs = [], []
    for k in range(8):
        R, t = marker_pose_facing(
            float(rng.uniform(0.2, 0.5)),
            float(rng.uniform(-30, 30)),
            float(rng.uniform(-10, 10)),
            0.0,
            (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.04, 0.04))),
        )
        img, truth = render_marker_view(
            R, t, camera, effects=Effects(noise_sigma=2.0, blur_sigma_px=0.7), seed=300 + k
        )
        corners, ids, _ = opencv.detectMarkers(img)
        (d,) = det.detect(img)
        assert ids is not None and d.id == 24
        ours.append(float(np.sqrt(((d.corners - truth) ** 2).sum(axis=1).mean())))
        c = np.asarray(corners[0], dtype=np.float64).reshape(4, 2)
        theirs.append(float(np.sqrt(((c - truth) ** 2).sum(axis=1).mean())))
    assert np.median(ours) <= np.median(theirs), (ours, theirs)
    assert max(ours) <= max(theirs), (ours, theirs)


def test_the_mission_flies_to_the_target_marker_nearest_the_last_one() -> None:
    from cfvision.mission.build import VisionDetector
    from cfvision.mission.config import load_config
    from cfvision.vision.calibration import CameraCalibration

    config = load_config(None).replace("marker", id=7, dictionary="ARUCO_MIP_36h12")
    vision = VisionDetector(config, CameraCalibration.thesis_default(), "rust")
    img, truths = _same_id_scene(np.random.default_rng(3))
    first = vision.locate(img)
    assert first is not None and first.candidates == len(truths)
    # None flown to yet: the largest.
    largest = max(truths, key=lambda t: float(np.linalg.norm(t[1] - t[0])))
    assert np.linalg.norm(first.corners_px.mean(axis=0) - largest.mean(axis=0)) < 2.0
    # Then the one nearest it, as the scene moves.
    for shift in (3.0, 6.0):
        moved = np.roll(img, int(shift), axis=1)
        s = vision.locate(moved)
        assert s is not None and s.centre_px is not None
        assert abs(s.centre_px[0] - (largest.mean(axis=0)[0] + shift)) < 2.0
