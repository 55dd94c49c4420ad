"""pytest-benchmark of the whole loop, frame in -> setpoint out, on a rendered approach frame
(thesis camera, one OpenCV thread): cfvision's detector + per-frame core + state machine on
both backends, and the thesis-style baseline (full-frame undistort, full-resolution
detectMarkers, solvePnP, filterpy, simple-pid).

CI runs these once with --benchmark-disable, so each also checks its result;
`pytest benches/bench_loop.py --benchmark-enable` gives the timings, and
`cfvision bench --only loop` the side-by-side report with its speed targets."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import pytest

from cfvision.benchmarks.loop import (
    FRAME_PERIOD_S,
    BenchFrame,
    ThesisLoop,
    _cfvision_step,
    render_approach,
)
from cfvision.sim.camera.scene import MarkerSpec

FRAMES, CAM = render_approach(6)
FRAME = FRAMES[2]  # about 1.1 m from the marker, 18 deg off its axis


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(threads)


def stamped(step: Callable[[BenchFrame], bool]) -> Callable[[], bool]:
    """The same image again and again, at the frame rate (capture times must increase)."""
    counter = itertools.count(1)

    def run() -> bool:
        return step(BenchFrame(FRAME.image, next(counter) * FRAME_PERIOD_S))

    return run


def test_cfvision_loop(benchmark: Any, backend: str) -> None:
    step = _cfvision_step(backend, CAM)
    assert all(step(BenchFrame(f.image, -1.0 + k * FRAME_PERIOD_S)) for k, f in enumerate(FRAMES))
    assert benchmark(stamped(step)) is True


def test_thesis_baseline_loop(benchmark: Any) -> None:
    loop = ThesisLoop(CAM, MarkerSpec())
    assert benchmark(stamped(loop.step)) is True
    yaw_cmd, lateral_cmd = loop.command
    # the marker is to one side and turned: the thesis loop commands a turn
    assert yaw_cmd != 0.0
    assert abs(lateral_cmd) <= 20.0
