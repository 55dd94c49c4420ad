"""Renderer speed: one 640x480 frame on one core, from far to close (the thesis flight range).

Run: `pytest benches/bench_render.py --benchmark-enable` (pytest-benchmark), or
`python benches/bench_render.py` for a table. CI runs this file once with benchmarks disabled
(each case renders a frame, checked for shape), so it stays working.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from cfvision.frames import camera_in_world, rotation_zyx
from cfvision.sim.camera.analog import FPV_RECEIVER
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.render import Renderer

DISTANCES_M = (3.0, 2.0, 1.0, 0.6, 0.35, 0.25)
TYPICAL = Effects(noise_sigma=2.0)
HEAVY = Effects(
    noise_sigma=3.0,
    blur_sigma_px=1.0,
    exposure_time_s=0.01,
    glare_amplitude=80.0,
    interference_probability=0.2,
)
# TYPICAL through the analog FPV link at a receiver's levels (scenarios/analog-fpv.toml), with
# every random artefact forced on so each frame pays for all of them.
ANALOG = Effects(
    noise_sigma=2.0,
    analog=replace(FPV_RECEIVER, bands_probability=1.0, bursts_probability=1.0),
)
YAWING = CameraMotion(v_W_mps=(0.0, 0.15, 0.0), omega_W_radps=(0.0, 0.0, 0.35))


def _pose(distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    return camera_in_world(
        np.array([distance_m, 0.05, 0.3]), rotation_zyx(math.pi + math.radians(8.0))
    )


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    cv2.setNumThreads(1)
    return Renderer(seed=1)


@pytest.mark.parametrize("distance_m", DISTANCES_M)
def test_bench_render(benchmark, renderer: Renderer, distance_m: float) -> None:  # type: ignore[no-untyped-def]
    R_W_C, p_W_C = _pose(distance_m)
    frame = benchmark(renderer.render, R_W_C, p_W_C, TYPICAL)
    assert frame.shape == (480, 640)


def test_bench_render_heavy_effects(benchmark, renderer: Renderer) -> None:  # type: ignore[no-untyped-def]
    R_W_C, p_W_C = _pose(1.0)
    motion = CameraMotion(v_W_mps=(-0.1, 0.0, 0.0), omega_W_radps=(0.0, 0.0, 0.5))
    frame = benchmark(renderer.render, R_W_C, p_W_C, HEAVY, motion)
    assert frame.shape == (480, 640)


def test_bench_render_analog_link(benchmark, renderer: Renderer) -> None:  # type: ignore[no-untyped-def]
    R_W_C, p_W_C = _pose(1.0)
    frame = benchmark(renderer.render, R_W_C, p_W_C, ANALOG, YAWING)
    assert frame.shape == (480, 640)


def main() -> None:
    cv2.setNumThreads(1)
    r = Renderer(seed=1)
    cases = [(f"{d} m, noise", _pose(d), TYPICAL, None) for d in DISTANCES_M]
    cases.append(
        ("1.0 m, all effects", _pose(1.0), HEAVY, CameraMotion(omega_W_radps=(0.0, 0.0, 0.5)))
    )
    cases.append(("1.0 m, noise, moving", _pose(1.0), TYPICAL, YAWING))
    cases.append(("1.0 m, analog FPV link", _pose(1.0), ANALOG, YAWING))
    for name, (R_W_C, p_W_C), fx, motion in cases:
        r.render(R_W_C, p_W_C, fx, motion)
        times = []
        for _ in range(100):
            t0 = time.perf_counter()
            r.render(R_W_C, p_W_C, fx, motion)
            times.append(time.perf_counter() - t0)
        ms = np.array(times) * 1e3
        print(f"{name:22s} p50 {np.median(ms):5.2f} ms  p99 {np.percentile(ms, 99):5.2f} ms")


if __name__ == "__main__":
    main()
