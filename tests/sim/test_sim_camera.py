"""The simulated camera: frame clock, latency, the pose at exposure, faults, both drive modes."""

from __future__ import annotations

import math
import threading
import time

import cv2
import numpy as np
import pytest

from cfvision.frames import camera_in_world, rotation_zyx
from cfvision.sim.camera.camera import SimCamera, SimCameraConfig, scaled_calibration
from cfvision.sim.camera.render import Renderer
from cfvision.sim.faults import Fault, FaultSchedule
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.dictionaries import dictionary_id

CLEAN = {"noise_sigma": 0.0, "exposure_time_s": 0.0}


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CameraCalibration.thesis_default(), seed=2)


class Approach:
    """The vehicle flying at the marker from 1.5 m at 0.1 m/s, yawing slowly; records the
    times it is asked for."""

    def __init__(self) -> None:
        self.asked: list[float] = []

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        self.asked.append(t_s)
        yaw = math.pi + 0.1 * math.sin(t_s)
        return (
            rotation_zyx(yaw),
            np.array([1.5 - 0.1 * t_s, 0.0, 0.3]),
            np.array([-0.1, 0.0, 0.0]),
            0.1 * math.cos(t_s),
        )


def make_camera(
    renderer: Renderer, faults: list[Fault] | None = None, seed: int = 0, **cfg: object
) -> tuple[SimCamera, Approach]:
    vehicle = Approach()
    config = SimCameraConfig.from_mapping({**CLEAN, **cfg})
    cam = SimCamera(config, renderer, vehicle.pose, FaultSchedule(faults or []), seed=seed)
    return cam, vehicle


def detect_ids(image: np.ndarray) -> list[int]:
    aruco = cv2.aruco.getPredefinedDictionary(dictionary_id("ARUCO_MIP_36h12"))
    _, ids, _ = cv2.aruco.ArucoDetector(aruco).detectMarkers(image)
    return [] if ids is None else ids.ravel().tolist()


def test_config_defaults_and_errors() -> None:
    cfg = SimCameraConfig()
    assert (cfg.frame_rate_hz, cfg.latency_s, cfg.resolution) == (30.0, 0.1, (640, 480))
    cfg = SimCameraConfig.from_mapping({"resolution": [320, 240], "mount_offset_m": [0.01, 0, 0]})
    assert cfg.resolution == (320, 240) and cfg.mount_offset_m == (0.01, 0.0, 0.0)
    cases = {
        "frame_rte_hz": 30,
        "frame_rate_hz": 0.0,
        "latency_s": -0.1,
        "drop_probability": 1.5,
        "resolution": [641, 480],
        "blackout_mode": "grey",
        "noise_sigma": -1.0,
        "contrast": 0.0,
        "mount_offset_m": [0.0, 0.0],
        "latency_jitter_s": "a lot",
    }
    for key, value in cases.items():
        with pytest.raises(ValueError, match=rf"scenario\.camera\.{key}"):
            SimCameraConfig.from_mapping({key: value})


def test_frame_clock() -> None:
    cam = SimCamera(SimCameraConfig(frame_rate_hz=30.0), Renderer(), lambda t: Approach().pose(t))
    times = cam.capture_times_s(0.0, 1.0)
    assert (
        len(times) == 30 and times[0] == pytest.approx(1 / 30) and times[-1] == pytest.approx(1.0)
    )
    assert cam.capture_times_s(-0.01, 0.0) == [0.0]
    shifted = SimCamera(
        SimCameraConfig(frame_rate_hz=10.0, first_exposure_s=0.05), Renderer(), Approach().pose
    )
    assert shifted.capture_times_s(0.0, 0.3) == pytest.approx([0.05, 0.15, 0.25])


def test_frames_arrive_one_latency_later_with_the_pose_at_exposure(renderer: Renderer) -> None:
    cam, vehicle = make_camera(renderer, frame_rate_hz=10.0, latency_s=0.1)
    assert cam.frame_at(0.05) is None  # exposed at 0, not here before 0.1
    first = cam.frame_at(0.1)
    assert first is not None and first.t_capture_s == 0.0 and first.latency_s == pytest.approx(0.1)
    frame = cam.frame_at(0.55)
    assert frame is not None and frame.t_capture_s == pytest.approx(0.4)
    assert frame.t_arrival_s == pytest.approx(0.5)
    assert vehicle.asked == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    # the image is the world as the vehicle saw it at the exposure
    R_W_B, p_W_B, _, _ = Approach().pose(0.4)
    R_W_C, p_W_C = camera_in_world(p_W_B, R_W_B)
    np.testing.assert_array_equal(frame.image, renderer.render(R_W_C, p_W_C))
    assert cam.frame_at(0.55) is frame  # nothing new


def test_lockstep_protocol(renderer: Renderer) -> None:
    cam, _ = make_camera(renderer, latency_s=0.08)
    t = cam.capture_times_s(0.0, 0.1)[0]
    shot = cam.capture(t)
    assert shot is not None
    image, t_delivery, corrupt = shot
    assert image.shape == (480, 640) and image.dtype == np.uint8
    assert t_delivery == pytest.approx(t + 0.08) and corrupt == ""


def test_blackout_black_snow_and_none(renderer: Renderer) -> None:
    blackout = [Fault("camera_blackout", at_s=0.25, duration_s=0.3)]
    cam, _ = make_camera(renderer, blackout, frame_rate_hz=10.0, latency_s=0.0)
    assert cam.frame_at(0.2) is not None and cam.frame_at(0.2).image.max() > 0
    assert cam.frame_at(0.4).image.max() == 0
    assert cam.frame_at(0.6).image.max() > 0
    cam, _ = make_camera(
        renderer, blackout, frame_rate_hz=10.0, latency_s=0.0, blackout_mode="snow"
    )
    snow = cam.frame_at(0.4).image
    assert detect_ids(snow) == [] and 100 < snow.mean() < 155 and snow.std() > 60
    cam, _ = make_camera(
        renderer, blackout, frame_rate_hz=10.0, latency_s=0.0, blackout_mode="none"
    )
    before = cam.frame_at(0.2)
    assert cam.frame_at(0.5) is before  # nothing arrives during the blackout
    assert cam.frame_at(0.6).t_capture_s == pytest.approx(0.6)
    assert cam.counts["blackout"] == 3


def test_freeze_repeats_the_last_frame(renderer: Renderer) -> None:
    freeze = [Fault("camera_freeze", at_s=0.25, duration_s=0.5)]
    cam, _ = make_camera(renderer, freeze, frame_rate_hz=10.0, latency_s=0.0)
    last = cam.frame_at(0.2)
    frozen = [cam.frame_at(t) for t in (0.3, 0.4, 0.7)]
    for f in frozen:
        np.testing.assert_array_equal(f.image, last.image)
    assert [f.t_capture_s for f in frozen] == pytest.approx([0.3, 0.4, 0.7])
    assert not np.array_equal(cam.frame_at(0.8).image, last.image)


def test_corrupt_frames_are_broken_in_several_ways(renderer: Renderer) -> None:
    corrupt = [Fault("corrupt_frames", at_s=0.0, duration_s=10.0)]
    cam, _ = make_camera(renderer, corrupt, frame_rate_hz=30.0, latency_s=0.0)
    clean, _ = make_camera(renderer, frame_rate_hz=30.0, latency_s=0.0)
    shapes, damaged = set(), 0
    for k in range(30):
        t = k / 30.0
        bad, good = cam.capture(t), clean.capture(t)
        assert bad is not None and good is not None
        shapes.add(bad[0].shape)
        if bad[0].shape != good[0].shape or not np.array_equal(bad[0], good[0]):
            damaged += 1
    assert damaged == 30
    assert {(480, 640), (240, 320)} <= shapes and len(shapes) >= 3


def test_drops_are_seeded(renderer: Renderer) -> None:
    def arrivals(seed: int) -> list[bool]:
        cam, _ = make_camera(renderer, seed=seed, drop_probability=0.5, latency_s=0.0)
        return [cam.capture(k / 30.0) is not None for k in range(60)]

    a, b = arrivals(4), arrivals(4)
    assert a == b and 15 < sum(a) < 45
    assert arrivals(5) != a


def test_world_faults_reach_the_image(renderer: Renderer) -> None:
    faults = [
        Fault("marker_occluded", at_s=1.0, duration_s=1.0),
        Fault("marker_moved", at_s=3.0, params={"dy_m": 0.3}),
    ]
    cam, _ = make_camera(renderer, faults, frame_rate_hz=10.0, latency_s=0.0)
    assert detect_ids(cam.frame_at(0.5).image) == [24]
    assert detect_ids(cam.frame_at(1.5).image) == []
    assert detect_ids(cam.frame_at(2.5).image) == [24]
    home = renderer.true_corners(*camera_in_world(*Approach().pose(2.5)[1::-1]))[0]
    aruco = cv2.aruco.getPredefinedDictionary(dictionary_id("ARUCO_MIP_36h12"))
    found, ids, _ = cv2.aruco.ArucoDetector(aruco).detectMarkers(cam.frame_at(3.5).image)
    assert ids is not None
    # moved 0.3 m to the viewer's right: the marker shows up well right of where it was
    assert found[0].reshape(4, 2)[:, 0].mean() > home[:, 0].mean() + 40


def test_scaled_calibration_keeps_the_field_of_view() -> None:
    cal = CameraCalibration.thesis_default()
    half = scaled_calibration(cal, (320, 240))
    pts = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 1.5]])
    np.testing.assert_allclose(half.project(pts), (cal.project(pts) + 0.5) / 2 - 0.5, atol=1e-9)


def test_threaded_mode_pushes_frames_after_the_latency(renderer: Renderer) -> None:
    cam, _ = make_camera(renderer, frame_rate_hz=50.0, latency_s=0.05)
    t0 = time.monotonic()
    got: list[tuple[tuple[int, ...], float, float]] = []
    done = threading.Event()

    def on_frame(image: np.ndarray, t_capture_s: float) -> None:
        got.append((image.shape, t_capture_s, time.monotonic() - t0))
        if len(got) >= 5:
            done.set()

    with cam.start(on_frame, clock=lambda: time.monotonic() - t0):
        assert done.wait(10.0)
    assert all(shape == (480, 640) for shape, _, _ in got)
    captures = [t for _, t, _ in got]
    assert captures == sorted(captures)
    steps = np.diff(captures) * 50.0
    assert np.allclose(steps, np.round(steps)) and np.all(np.round(steps) >= 1)  # on the 50 Hz grid
    assert all(arrival >= t + 0.05 for _, t, arrival in got)
