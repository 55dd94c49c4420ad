"""pytest-benchmark of the vision path on a rendered 640x480 frame (thesis camera), one OpenCV
thread: quad refinement on both backends, our detector tracking and in full search, and the
thesis-style path (full-frame undistort, full-resolution detection, solvePnP).

CI runs these once with --benchmark-disable, so each also checks its result;
`pytest benches/bench_vision.py --benchmark-enable` gives the timings, and
`cfvision bench --only vision` the side-by-side report."""

from __future__ import annotations

from collections.abc import Iterator
from types import ModuleType
from typing import Any

import cv2
import numpy as np
import pytest

from cfvision.benchmarks.vision import EFFECTS, MARKER_LENGTH_M, _thesis_step
from cfvision.core import load_backend
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.vision import MarkerDetector
from cfvision.vision.calibration import CameraCalibration

CAM = CameraCalibration.thesis_default()
R_TRUE, T_TRUE = marker_pose_facing(1.2, yaw_deg=20, pitch_deg=5, roll_deg=8)
FRAME, TRUTH = render_marker_view(R_TRUE, T_TRUE, CAM, effects=EFFECTS, seed=7)
ROUGH = TRUTH + np.array([[0.6, -0.4], [-0.5, 0.7], [0.3, 0.5], [-0.7, -0.2]])


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(threads)


def test_refine_quad(benchmark: Any, backend: str) -> None:
    core: ModuleType = load_backend(backend)
    res = benchmark(core.refine_quad, FRAME, ROUGH, CAM.camera_matrix, CAM.dist_coeffs, 2.5)
    assert res.ok
    assert float(np.abs(res.corners - TRUTH).max()) < 0.2


def test_detector_tracking(benchmark: Any, backend: str) -> None:
    det = MarkerDetector(camera=CAM, marker_length_m=MARKER_LENGTH_M, backend=backend)
    det.detect(FRAME)
    out = benchmark(det.detect, FRAME)
    assert [d.id for d in out] == [24]
    assert out[0].quality.roi is not None


def test_detector_full_search(benchmark: Any) -> None:
    det = MarkerDetector(camera=CAM, marker_length_m=MARKER_LENGTH_M, tracking=False)
    out = benchmark(det.detect, FRAME)
    assert [d.id for d in out] == [24]
    assert out[0].pose is not None
    assert abs(out[0].pose.distance_m / float(np.linalg.norm(T_TRUE)) - 1) < 0.005


def test_thesis_baseline(benchmark: Any) -> None:
    poses = benchmark(_thesis_step(CAM), FRAME)
    assert len(poses) == 1
