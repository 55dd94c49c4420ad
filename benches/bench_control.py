"""pytest-benchmark of the Kalman filter, the PID controller and the per-frame core on both
backends, plus the core section of `cfvision bench` in quick mode.

CI runs these once with --benchmark-disable (quick mode), so each also checks its result;
`pytest benches/bench_control.py --benchmark-enable` gives the timings."""

from __future__ import annotations

import itertools
import math
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from cfvision.benchmarks.core import (
    CAMERA_MATRIX,
    DIST_COEFFS,
    MARKER_LENGTH_M,
    STAGES,
    marker_corners,
    run_core_bench,
)
from cfvision.core.frame import FrameCoreConfig, make_frame_core

DT = 1.0 / 30.0
CORNERS = marker_corners(np.random.default_rng(1), 16)


def test_bench_kalman_predict_update(benchmark: Any, core: ModuleType) -> None:
    kf = core.PoseKalman(4, [4.0, 1.0, 1.0, 1.0], [2.5e-3, 1e-4, 9e-4, 1e-4], [True] + [False] * 3)
    z = np.array([0.1, 0.05, 1.2, 0.0])
    kf.reset(z)

    def step() -> Any:
        kf.predict(DT)
        return kf.update(z)

    assert benchmark(step).accepted
    np.testing.assert_allclose(kf.x[0::2], z, atol=1e-12)  # a still target stays put


def test_bench_pid_step(benchmark: Any, core: ModuleType) -> None:
    pid = core.Pid(1.0, 0.1, 0.045, beta=0.0, output_min=-1.5, output_max=1.5)
    clock = itertools.count(1)

    def step() -> float:
        return float(pid.step(0.0, 0.2, next(clock) * DT))

    assert benchmark(step) < 0.0  # measurement above the setpoint: negative command


def test_bench_core_frame(benchmark: Any, core: ModuleType) -> None:
    fc = make_frame_core(
        FrameCoreConfig(),
        core,
        camera_matrix=CAMERA_MATRIX,
        dist_coeffs=DIST_COEFFS,
        marker_length_m=MARKER_LENGTH_M,
    )
    clock = itertools.count(1)

    def frame() -> Any:
        k = next(clock)
        return fc.process(CORNERS[k % len(CORNERS)], k * DT, k * DT + 0.1)

    out = benchmark(frame)
    assert out.has_measurement and not out.lost
    assert out.measured[2] == pytest.approx(1.2, abs=0.05)  # forward distance of the view
    assert math.hypot(out.vx_marker_mps, out.vy_marker_mps) <= 0.15 + 1e-12


def test_core_bench_quick_reports_every_stage() -> None:
    report = run_core_bench(quick=True)
    for backend in ("rust", "python"):
        assert set(report["stages"][backend]) == set(STAGES)
        assert all(v > 0.0 for v in report["stages"][backend].values())
    for name in STAGES:
        ratio = report["stages"]["python"][name] / report["stages"]["rust"][name]
        assert report["speedup"][name] == pytest.approx(ratio)
