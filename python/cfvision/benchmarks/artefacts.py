"""`vision.artefacts` of `cfvision bench`: our detector on frames with the analog FPV link's
artefacts (sim.camera.analog), one artefact at a time at the moderate levels the tests use
(`sim.camera.analog.MODERATE`) and all of them at an FPV receiver's levels
(`sim.camera.analog.FPV_RECEIVER`, as in scenarios/analog-fpv.toml), against the renderer's
ground truth.

Frames: the thesis camera, sensor noise and blur as in the accuracy sweep, the marker at
0.5-2 m, and the camera moving (yawing and sliding sideways, as in the search and the align
phases) so that the rolling shutter and the interlacing have something to show. The truth is
the rendered pose's corners (the middle of the readout, the even field), so the corner error
includes the artefact's displacement of the image. Per artefact: recall, corner RMS (median
and p90, pixels), the median distance error (%), and the renderer's time per frame.
"""

from __future__ import annotations

import time
from dataclasses import fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.sim.camera.analog import FPV_RECEIVER, MODERATE, NO_ANALOG, AnalogLink
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.render import Renderer, marker_pose_facing, render_marker_view
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.detector import MarkerDetector

F64 = npt.NDArray[np.float64]

MARKER_LENGTH_M = 0.2
MARKER_ID = 24
BASE_EFFECTS = Effects(noise_sigma=2.0, blur_sigma_px=0.7)
# 20 deg/s of yaw and 0.15 m/s sideways: a search sweep or an align correction.
MOTION = CameraMotion(v_W_mps=(0.0, 0.15, 0.0), omega_W_radps=(0.0, 0.0, 0.35))
DISTANCES_M = (0.5, 0.75, 1.0, 1.5, 2.0)
FRAMES_PER_DISTANCE = 6
QUICK_FRAMES_PER_DISTANCE = 2
TIMING_FRAMES = 20
QUICK_TIMING_FRAMES = 5


def artefact_levels() -> dict[str, AnalogLink]:
    """The rows of the section: none, each artefact alone, and the FPV receiver's mix."""
    return {"none": NO_ANALOG, **MODERATE, "fpv_receiver": FPV_RECEIVER}


def _poses(quick: bool) -> list[tuple[F64, F64]]:
    rng = np.random.default_rng(7)
    n = QUICK_FRAMES_PER_DISTANCE if quick else FRAMES_PER_DISTANCE
    out = []
    for dist in DISTANCES_M:
        for _ in range(n):
            off = rng.uniform(-0.08, 0.08, 2) * dist
            out.append(
                marker_pose_facing(
                    dist,
                    float(rng.uniform(-30, 30)),
                    float(rng.uniform(-10, 10)),
                    float(rng.uniform(-15, 15)),
                    (float(off[0]), float(off[1])),
                )
            )
    return out


def _corner_rms(a: F64, b: F64) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def _render_ms(renderer: Renderer, effects: dict[str, Effects], frames: int) -> dict[str, float]:
    """Median time of one `Renderer.render` (the marker at 1 m, moving) per set of effects,
    the sets taken in turn so that a busy machine slows them alike."""
    R_C_O, t_C_O = marker_pose_facing(1.0, 15.0, 5.0, 3.0)
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    p_W_C = p_W_O - R_W_C @ t_C_O
    times: dict[str, list[float]] = {name: [] for name in effects}
    for fx in effects.values():
        renderer.render(R_W_C, p_W_C, effects=fx, motion=MOTION)  # warm the caches
    for _ in range(frames):
        for name, fx in effects.items():
            t0 = time.perf_counter()
            renderer.render(R_W_C, p_W_C, effects=fx, motion=MOTION)
            times[name].append((time.perf_counter() - t0) * 1e3)
    return {name: float(np.median(ts)) for name, ts in times.items()}


def _row(camera: CameraCalibration, link: AnalogLink, poses: list[tuple[F64, F64]]) -> dict:
    detector = MarkerDetector(camera=camera, marker_length_m=MARKER_LENGTH_M, tracking=False)
    effects = replace(BASE_EFFECTS, analog=link)
    corner: list[float] = []
    dist_err: list[float] = []
    hits = 0
    for k, (R, t) in enumerate(poses):
        img, truth = render_marker_view(R, t, camera, effects=effects, seed=900 + k, motion=MOTION)
        found = [d for d in detector.detect(img) if d.id == MARKER_ID]
        if not found:
            continue
        hits += 1
        d = found[0]
        corner.append(_corner_rms(d.corners, truth))
        if d.pose is not None:
            dist_err.append(100.0 * abs(d.pose.distance_m / float(np.linalg.norm(t)) - 1.0))
    return {
        "frames": len(poses),
        "recall": hits / len(poses),
        "corner_rms_px_p50": float(np.median(corner)) if corner else None,
        "corner_rms_px_p90": float(np.percentile(corner, 90)) if corner else None,
        "distance_error_pct_p50": float(np.median(dist_err)) if dist_err else None,
    }


def run_artefacts_bench(camera: CameraCalibration, quick: bool) -> dict[str, Any]:
    """{"levels": the AnalogLink keys that differ from off, per row; "rows": per artefact
    recall, corner RMS, distance error and render time; the motion and base effects}."""
    poses = _poses(quick)
    timing = QUICK_TIMING_FRAMES if quick else TIMING_FRAMES
    rows: dict[str, Any] = {}
    levels: dict[str, Any] = {}
    for name, link in artefact_levels().items():
        rows[name] = _row(camera, link, poses)
        levels[name] = {
            f.name: getattr(link, f.name)
            for f in fields(link)
            if getattr(link, f.name) != getattr(NO_ANALOG, f.name)
        }
    effects = {name: replace(BASE_EFFECTS, analog=link) for name, link in artefact_levels().items()}
    for name, ms in _render_ms(Renderer(camera, seed=3), effects, timing).items():
        rows[name]["render_ms_p50"] = ms
    return {
        "truth": "renderer ground truth at the rendered pose (mid readout, even field)",
        "motion": {"v_W_mps": list(MOTION.v_W_mps), "omega_W_radps": list(MOTION.omega_W_radps)},
        "base_effects": {
            "noise_sigma": BASE_EFFECTS.noise_sigma,
            "blur_sigma_px": BASE_EFFECTS.blur_sigma_px,
        },
        "distances_m": list(DISTANCES_M),
        "levels": levels,
        "rows": rows,
    }
