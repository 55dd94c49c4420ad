"""MarkerDetector on rendered frames (the simulator's renderer, thesis camera): corners against
the renderer's ground truth, pose against the true pose, both backends, dictionaries, tracking,
ids, the pose ambiguity, and argument checks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.sim.camera.scene import MarkerSpec
from cfvision.vision import Detection, MarkerDetector
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.decode import read_code
from cfvision.vision.dictionaries import aruco_dictionary, dictionary_id, dictionary_names

F64 = npt.NDArray[np.float64]
CAM = CameraCalibration.thesis_default()
FX = Effects(noise_sigma=2.0, blur_sigma_px=0.7)


def corner_rms(a: F64, b: F64) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def rotation_deg(a: F64, b: F64) -> float:
    return math.degrees(math.acos(np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0)))


def only(dets: list[Detection]) -> Detection:
    assert len(dets) == 1, dets
    return dets[0]


@pytest.mark.parametrize("distance_m", [0.3, 1.0, 2.0])
def test_corners_and_pose_match_the_rendered_truth(distance_m: float) -> None:
    R, t = marker_pose_facing(distance_m, yaw_deg=25, roll_deg=10)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=3)
    det = only(MarkerDetector(camera=CAM).detect(img))
    assert det.id == 24
    assert det.corners.shape == (4, 2)
    assert det.corners.dtype == np.float64
    assert det.quality.refined
    assert corner_rms(det.corners, truth) < 0.15
    # The refined corners beat OpenCV's own by a wide margin.
    assert corner_rms(det.corners, truth) < 0.5 * corner_rms(det.rough_corners, truth)
    assert det.pose is not None
    assert len(det.poses) == 2
    assert abs(det.pose.distance_m / float(np.linalg.norm(t)) - 1) < 0.006
    assert rotation_deg(det.pose.rotation, R) < 2.0


def test_backends_give_the_same_corners_and_pose() -> None:
    for k, (dist, yaw) in enumerate([(0.5, 10.0), (1.2, 40.0), (2.2, 5.0)]):
        R, t = marker_pose_facing(dist, yaw_deg=yaw, pitch_deg=8)
        img, _ = render_marker_view(R, t, CAM, effects=FX, seed=k)
        a = only(MarkerDetector(camera=CAM, backend="rust").detect(img))
        b = only(MarkerDetector(camera=CAM, backend="python").detect(img))
        assert a.id == b.id
        assert float(np.abs(a.corners - b.corners).max()) < 1e-6
        assert a.pose is not None and b.pose is not None
        np.testing.assert_allclose(a.pose.tvec, b.pose.tvec, atol=1e-9)


def test_reaches_farther_than_opencv_error_correction_free() -> None:
    # At 3 m the marker is 16 px (2 px per module): OpenCV reads its code wrong unless it
    # corrects bits; the re-read from refined corners gets it exactly.
    R, t = marker_pose_facing(3.0, yaw_deg=10, pitch_deg=5)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=4)
    det = only(MarkerDetector(camera=CAM).detect(img))
    assert det.id == 24
    assert corner_rms(det.corners, truth) < 0.35
    assert det.pose is not None
    assert abs(det.pose.distance_m / float(np.linalg.norm(t)) - 1) < 0.03


def test_without_camera_reports_corners_only() -> None:
    R, t = marker_pose_facing(0.8, yaw_deg=15)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=5)
    det = only(MarkerDetector().detect(img))
    assert det.pose is None and det.poses == ()
    # Without the lens model the curved edges are fitted as straight lines: still sub-pixel.
    assert corner_rms(det.corners, truth) < 0.3


@pytest.mark.parametrize(
    ("dictionary", "marker_id"),
    [("APRILTAG_36h11", 5), ("DICT_4X4_50", 7), ("ARUCO_ORIGINAL", 300)],
)
def test_other_dictionaries(dictionary: str, marker_id: int) -> None:
    spec = MarkerSpec(dictionary=dictionary, marker_id=marker_id, size_m=0.2)
    R, t = marker_pose_facing(0.9, yaw_deg=20)
    img, truth = render_marker_view(R, t, CAM, marker=spec, effects=FX, seed=1)
    det = only(MarkerDetector(dictionary, camera=CAM).detect(img))
    assert det.id == marker_id
    assert corner_rms(det.corners, truth) < 0.15


def test_dictionary_names_cover_opencv() -> None:
    names = dictionary_names()
    for n in ("ARUCO_MIP_36h12", "APRILTAG_36h11", "APRILTAG_16h5", "DICT_4X4_50"[5:]):
        assert n in names
    assert dictionary_id("aruco_mip_36h12") == cv2.aruco.DICT_ARUCO_MIP_36H12
    assert dictionary_id("DICT_APRILTAG_36H11") == cv2.aruco.DICT_APRILTAG_36h11
    with pytest.raises(ValueError, match="dictionary"):
        dictionary_id("DICT_3X3_10")


def test_read_code_turns_corners_into_opencv_order() -> None:
    R, t = marker_pose_facing(0.8, yaw_deg=20, roll_deg=35)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=2)
    d = aruco_dictionary("ARUCO_MIP_36h12")
    for k in range(4):
        got = read_code(img, np.roll(truth, k, axis=0), d)
        assert got is not None
        assert got[0] == 24
        np.testing.assert_array_equal(got[1], truth)
    # A quad on the white board beside the marker spells nothing.
    assert read_code(img, truth + [[60.0, 0.0]] * 4, d) is None


def test_tracking_searches_a_region_around_the_last_marker() -> None:
    det = MarkerDetector(camera=CAM)
    for k, x in enumerate([0.0, 0.01, 0.02, 0.03]):
        R, t = marker_pose_facing(1.0, yaw_deg=15, offset_C_m=(x, 0.0))
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=10 + k)
        d = only(det.detect(img))
        assert corner_rms(d.corners, truth) < 0.15
        if k == 0:
            assert d.quality.roi is None
        else:
            assert d.quality.roi is not None
            x0, y0, x1, y1 = d.quality.roi
            assert x1 - x0 < 200 and y1 - y0 < 200
            assert (truth[:, 0] > x0).all() and (truth[:, 0] < x1).all()
    # A marker that jumped out of the region is found by the full search in the same frame.
    R, t = marker_pose_facing(1.0, yaw_deg=15, offset_C_m=(-0.2, 0.1))
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=20)
    d = only(det.detect(img))
    assert d.quality.roi is None
    assert corner_rms(d.corners, truth) < 0.15


def test_large_tracked_marker_is_searched_decimated() -> None:
    det = MarkerDetector(camera=CAM)
    R, t = marker_pose_facing(0.35, yaw_deg=10)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=30)
    first = only(det.detect(img))
    assert first.quality.decimation == 1
    second = only(det.detect(img))
    assert second.quality.decimation >= 2
    assert corner_rms(second.corners, truth) < 0.1


def test_fixed_decimation_is_used_for_the_full_search() -> None:
    R, t = marker_pose_facing(0.5, yaw_deg=10)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=31)
    d = only(MarkerDetector(camera=CAM, decimation=2, tracking=False).detect(img))
    assert d.quality.decimation == 2
    assert corner_rms(d.corners, truth) < 0.1


def test_predicted_rotation_resolves_an_ambiguous_pose() -> None:
    # Far and nearly fronto-parallel: the two IPPE solutions fit the corners almost equally.
    R, t = marker_pose_facing(3.0, yaw_deg=4, pitch_deg=3)
    img, _ = render_marker_view(R, t, CAM, effects=FX, seed=40)
    base = only(MarkerDetector(camera=CAM, ambiguity_ratio=0.0).detect(img))
    assert base.pose is not None and len(base.poses) == 2
    assert base.quality.ambiguous
    # Whichever solution is nearer the prediction wins, for either prediction.
    for sol in base.poses:
        det = only(
            MarkerDetector(camera=CAM, ambiguity_ratio=0.0).detect(
                img, predicted_rotation=sol.rotation
            )
        )
        assert det.pose is not None
        assert det.quality.resolved_by == "reference"
        np.testing.assert_allclose(det.pose.rotation, sol.rotation, atol=1e-9)


def test_argument_errors() -> None:
    with pytest.raises(ValueError, match="dictionary"):
        MarkerDetector("NO_SUCH_DICT")
    with pytest.raises(ValueError, match="marker_length_m"):
        MarkerDetector(marker_length_m=0.0)
    with pytest.raises(ValueError, match="target_id"):
        MarkerDetector(target_id=250)
    with pytest.raises(ValueError, match="decimation"):
        MarkerDetector(decimation=0)
    with pytest.raises(ValueError, match="backend"):
        MarkerDetector(backend="cuda")
    with pytest.raises(TypeError, match="camera"):
        MarkerDetector(camera=np.eye(3))  # type: ignore[arg-type]
    det = MarkerDetector()
    with pytest.raises(TypeError, match="gray"):
        det.detect(np.zeros((48, 64), np.float32))
    with pytest.raises(TypeError, match="gray"):
        det.detect([[0, 1]])
    with pytest.raises(ValueError, match="gray"):
        det.detect(np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="gray"):
        det.detect(np.zeros((4, 4), np.uint8))


def test_strided_gray_input_is_accepted() -> None:
    R, t = marker_pose_facing(0.8, yaw_deg=15)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=6)
    bgr = np.dstack([img, img, img])
    d = only(MarkerDetector(camera=CAM).detect(bgr[:, :, 1]))
    assert corner_rms(d.corners, truth) < 0.15


def test_marker_past_the_lens_model_keeps_corner_accuracy(backend: str) -> None:
    # At 15 cm the corners lie where the thesis polynomial has folded back: no straight
    # edges and no pose there, but the corners come from curved edges in the image.
    R, t = marker_pose_facing(0.15, yaw_deg=10, pitch_deg=5)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=8)
    det = only(MarkerDetector(camera=CAM, backend=backend).detect(img))
    assert det.id == 24
    assert det.quality.refined
    assert det.quality.refine_method == "curves"
    assert det.pose is None
    # OpenCV's own corner refinement (cornerSubPix) is at about 0.17 px here.
    assert corner_rms(det.corners, truth) < 0.15


def test_annotated_axes_follow_the_calibration_with_skew() -> None:
    from cfvision.vision.draw import annotate

    R, t = marker_pose_facing(0.8, yaw_deg=20)
    img, _ = render_marker_view(R, t, CAM, seed=2)
    det = only(MarkerDetector(camera=CAM).detect(img))
    assert det.pose is not None
    out = annotate(np.zeros_like(img), [det], CAM, marker_length_m=0.2)
    # Half way along the x axis (red) as the calibration projects it, skew included.
    mid = CAM.project(det.pose.rotation @ np.array([0.05, 0.0, 0.0]) + det.pose.tvec)[0]
    b, g, r = out[round(mid[1]), round(mid[0])].astype(int)
    assert r > 150 and g < 60 and b < 60


def test_far_small_marker_keeps_its_distance() -> None:
    """At 3 m the 0.2 m marker is ~16 px wide and its border one 2 px module: white code
    modules blurred into the border must not push the edges outward (the marker would look
    larger and nearer: a -1.5 % distance error with the edges located by their gradient)."""
    rng = np.random.default_rng(4)
    errors = []
    det = MarkerDetector(camera=CAM, tracking=False)
    for k in range(8):
        R, t = marker_pose_facing(
            3.0, float(rng.uniform(-30, 30)), float(rng.uniform(-10, 10)), 0.0, (0.1, -0.1)
        )
        img, _ = render_marker_view(R, t, CAM, effects=FX, seed=40 + k)
        d = only(det.detect(img))
        assert d.pose is not None
        errors.append(d.pose.distance_m / float(np.linalg.norm(t)) - 1.0)
    assert abs(float(np.median(errors))) < 0.0075, errors
