"""MarkerDetector under the failure modes of vision-notes.md, on rendered frames: blur, low
contrast, glare, occlusion, the image border, other markers, empty scenes, and a sequence on
which OpenCV's single-marker pose flips."""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.sim.camera.scene import MarkerSpec
from cfvision.vision import MarkerDetector
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
CAM = CameraCalibration.thesis_default()
FX = Effects(noise_sigma=2.0, blur_sigma_px=0.7)
# A reported corner set further than this from the truth (RMS) counts as a wrong detection.
WRONG_CORNERS_PX = 0.5


def corner_rms(a: F64, b: F64) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def rotation_deg(a: F64, b: F64) -> float:
    return math.degrees(math.acos(np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0)))


def motion_blur(img: U8, length_px: int, angle_rad: float, seed: int) -> U8:
    k = np.zeros((length_px, length_px), np.float32)
    c = (length_px - 1) / 2
    for s in np.linspace(-c, c, 4 * length_px):
        k[round(c + s * math.sin(angle_rad)), round(c + s * math.cos(angle_rad))] += 1
    out = cv2.filter2D(img.astype(np.float32), -1, k / k.sum())
    out += np.random.default_rng(seed).normal(0, 2.0, out.shape).astype(np.float32)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def test_motion_blur() -> None:
    R, t = marker_pose_facing(1.0, yaw_deg=30)
    clean, truth = render_marker_view(R, t, CAM, effects=Effects(blur_sigma_px=0.5), seed=1)
    for length in (3, 5, 7):
        img = motion_blur(clean, length, 0.3, length)
        dets = MarkerDetector(camera=CAM).detect(img)
        assert [d.id for d in dets] == [24], length
        # Motion blur is symmetric about the mid-exposure position: corners stay close
        # (at 7 px the smear merges the border with the code next to it).
        assert corner_rms(dets[0].corners, truth) < (0.25 if length < 7 else 0.6), length


def test_low_contrast() -> None:
    R, t = marker_pose_facing(1.2, yaw_deg=20)
    img, truth = render_marker_view(
        R, t, CAM, effects=Effects(noise_sigma=2.0, blur_sigma_px=0.7, contrast=0.25), seed=2
    )
    dets = MarkerDetector(camera=CAM).detect(img)
    assert [d.id for d in dets] == [24]
    assert corner_rms(dets[0].corners, truth) < 0.2


def test_glare_spot_on_an_edge() -> None:
    R, t = marker_pose_facing(0.8, yaw_deg=20)
    _, truth = render_marker_view(R, t, CAM, effects=FX, seed=3)
    spot = truth[[0, 1]].mean(axis=0)  # middle of the top edge
    glare = Effects(
        noise_sigma=2.0,
        blur_sigma_px=0.7,
        glare_amplitude=160.0,
        glare_radius_px=6.0,
        glare_position_px=(float(spot[0]), float(spot[1])),
    )
    img, truth = render_marker_view(R, t, CAM, effects=glare, seed=3)
    dets = MarkerDetector(camera=CAM).detect(img)
    assert [d.id for d in dets] == [24]
    for det in dets:
        assert det.id == 24
        assert corner_rms(det.corners, truth) < WRONG_CORNERS_PX


def test_partial_occlusion_never_gives_wrong_corners() -> None:
    R, t = marker_pose_facing(1.0, yaw_deg=30)
    # The renderer's occluder is a sheet over the board's left side: it hides both left
    # corners at every fraction, so nothing may be reported (any corners would be wrong).
    for k, frac in enumerate((0.05, 0.15, 0.3)):
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=4 + k, occlusion_fraction=frac)
        for det in MarkerDetector(camera=CAM).detect(img):
            assert det.id == 24
            assert corner_rms(det.corners, truth) < WRONG_CORNERS_PX, frac
    # A bright object over a fifth of the top edge, corners in view: found, corners right.
    found = 0
    for k, along in enumerate((0.3, 0.5, 0.7)):
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=7 + k)
        centre = truth[0] + along * (truth[1] - truth[0])
        half = 0.1 * float(np.linalg.norm(truth[1] - truth[0]))
        x, y = round(float(centre[0])), round(float(centre[1]))
        h = max(2, round(half))
        img[y - 4 : y + 5, x - h : x + h + 1] = 235
        for det in MarkerDetector(camera=CAM).detect(img):
            assert det.id == 24
            assert corner_rms(det.corners, truth) < WRONG_CORNERS_PX, along
            found += 1
    assert found >= 2


def test_marker_cut_by_the_image_border_gives_no_wrong_corners() -> None:
    # Slide the marker across the left image border (the lens model holds out to about
    # 220 px from the centre; the marker stays inside it here).
    det = MarkerDetector(camera=CAM, tracking=False)
    # Crop so that the image border cuts the marker where the lens is still exact.
    x0 = 150
    whole = 0
    for k, shift_px in enumerate(np.linspace(-60, 100, 9)):
        # The marker's centre shift_px right of the crop's left border.
        x_m = (x0 + shift_px - CAM.cx) / CAM.fx * 0.6
        R, t = marker_pose_facing(0.6, yaw_deg=10, offset_C_m=(x_m, 0.0))
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=20 + k)
        crop = np.ascontiguousarray(img[:, x0:])
        inside = truth[:, 0] - x0
        for d in det.detect(crop):
            assert d.id == 24
            assert inside.min() >= 0, f"marker cut at {inside.min():.1f} px was reported"
            assert corner_rms(d.corners, truth - [x0, 0]) < WRONG_CORNERS_PX
            whole += 1
    assert whole >= 3


def test_other_markers_in_view_and_target_id() -> None:
    left = marker_pose_facing(1.0, yaw_deg=10, offset_C_m=(-0.18, 0.0))
    right = marker_pose_facing(1.0, yaw_deg=-10, offset_C_m=(0.18, 0.0))
    img_a, truth_a = render_marker_view(*left, CAM, effects=FX, seed=5)
    other = MarkerSpec(dictionary="ARUCO_MIP_36h12", marker_id=7, size_m=0.2)
    img_b, truth_b = render_marker_view(*right, CAM, marker=other, effects=FX, seed=5)
    # Composite: the right half of the view from the second scene.
    split = round((truth_a[:, 0].max() + truth_b[:, 0].min()) / 2)
    img = img_a.copy()
    img[:, split:] = img_b[:, split:]
    both = MarkerDetector(camera=CAM).detect(img)
    assert sorted(d.id for d in both) == [7, 24]
    target = MarkerDetector(camera=CAM, target_id=24).detect(img)
    assert [d.id for d in target] == [24]
    assert corner_rms(target[0].corners, truth_a) < 0.15
    target7 = MarkerDetector(camera=CAM, target_id=7).detect(img)
    assert [d.id for d in target7] == [7]
    assert corner_rms(target7[0].corners, truth_b) < 0.15


def test_no_false_detections_without_a_marker() -> None:
    det = MarkerDetector(camera=CAM)
    # The marker behind the camera: only the room is in view.
    R, t = marker_pose_facing(1.0)
    for k in range(3):
        R_away = np.diag([-1.0, 1.0, -1.0]) @ R
        img, _ = render_marker_view(R_away, -t, CAM, effects=FX, seed=50 + k)
        assert det.detect(img) == []
    rng = np.random.default_rng(0)
    for _ in range(3):
        noise = rng.integers(0, 256, (480, 640), dtype=np.uint8)
        assert det.detect(noise) == []
        blocks = cv2.resize(
            rng.integers(0, 2, (60, 80), dtype=np.uint8) * 255, (640, 480), interpolation=0
        )
        assert det.detect(cv2.GaussianBlur(blocks, (0, 0), 0.8)) == []


def test_pose_does_not_flip_where_opencv_flips() -> None:
    # Far and nearly fronto-parallel: OpenCV's SUBPIX corners + IPPE_SQUARE flip between the
    # two planar solutions frame to frame; ours stays on the true one.
    R, t = marker_pose_facing(2.5, yaw_deg=12, pitch_deg=5)
    L = 0.2
    obj = np.array([[-L / 2, L / 2, 0], [L / 2, L / 2, 0], [L / 2, -L / 2, 0], [-L / 2, -L / 2, 0]])
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    opencv = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12), params
    )
    ours = MarkerDetector(camera=CAM)
    flips_cv = flips_ours = frames_cv = frames_ours = 0
    # One renderer of its own (seed 6060): its noise stream goes on frame to frame, and no
    # other test draws from it, so the sequence is the same whatever runs before.
    for _ in range(30):
        img, _ = render_marker_view(
            R, t, CAM, effects=Effects(noise_sigma=3.0, blur_sigma_px=0.8), seed=6060
        )
        corners, _ids, _ = opencv.detectMarkers(img)
        if len(corners):
            _, rvec, _ = cv2.solvePnP(
                obj,
                corners[0].reshape(4, 2).astype(np.float64),
                CAM.camera_matrix,
                CAM.dist_coeffs,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            frames_cv += 1
            flips_cv += rotation_deg(cv2.Rodrigues(rvec)[0], R) > 12
        for d in ours.detect(img):
            assert d.pose is not None
            frames_ours += 1
            flips_ours += rotation_deg(d.pose.rotation, R) > 12
    assert frames_cv >= 25 and frames_ours == 30
    assert flips_cv >= 3, "the sequence should make OpenCV's pose flip"
    assert flips_ours == 0


def test_near_marker_across_the_lens_fold_gives_no_wrong_corners() -> None:
    # Close up, the corners of a marker sliding sideways cross the region where the thesis
    # polynomial is about to fold (squeezed, not trusted) and then fold itself.
    det = MarkerDetector(camera=CAM, tracking=False)
    found = 0
    for k, (dist, shift) in enumerate(
        (d, s) for d in (0.16, 0.2) for s in (-0.04, -0.02, 0.0, 0.02, 0.04)
    ):
        R, t = marker_pose_facing(dist, yaw_deg=5, offset_C_m=(shift * dist / 0.16, 0.0))
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=40 + k)
        for d in det.detect(img):
            assert d.id == 24
            assert corner_rms(d.corners, truth) < WRONG_CORNERS_PX, (dist, shift)
            found += 1
    assert found >= 5


def test_small_marker_at_the_frame_edge_past_the_fold_gives_no_wrong_corners() -> None:
    # 1-2 m away, near the corner of the frame: a small marker (20-40 px, squeezed by the lens)
    # whose thin border has the code's white cells right behind it.
    det = MarkerDetector(camera=CAM, tracking=False)
    curved = 0
    for k, (dist, angle_deg) in enumerate(
        (d, a) for d in (1.0, 1.5, 2.0) for a in (38.0, 40.0, 42.0)
    ):
        off = math.tan(math.radians(angle_deg)) * dist
        R, t = marker_pose_facing(dist, offset_C_m=(0.8 * off, 0.6 * off))
        img, truth = render_marker_view(R, t, CAM, effects=FX, seed=60 + k)
        for d in det.detect(img):
            assert d.id == 24
            assert corner_rms(d.corners, truth) < WRONG_CORNERS_PX, (dist, angle_deg)
            curved += d.quality.refine_method == "curves"
    assert curved >= 4
