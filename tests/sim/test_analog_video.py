"""The analog FPV link's artefacts (sim.analog) in the renderer: each changes the frame as
specified, is seeded, is off by default with frames bit for bit as without it, and the
detector still finds the marker through each at the moderate levels of
`sim.analog.MODERATE` (stated in the test ids), with the corner error against the renderer's
ground truth recorded per artefact."""

from __future__ import annotations

import math
import re
from dataclasses import fields, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.frames import rot_z
from cfvision.sim.camera import analog
from cfvision.sim.camera.analog import FPV_RECEIVER, MODERATE, NO_ANALOG, AnalogLink
from cfvision.sim.camera.camera import SimCamera, SimCameraConfig
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.lens import LensModel
from cfvision.sim.camera.render import Renderer, marker_pose_facing, render_marker_view
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.detector import MarkerDetector

ROOT = Path(__file__).resolve().parents[2]
CAL = CameraCalibration.thesis_default()
YAW_RATE = 1.5  # rad/s: a fast yaw, so the geometric artefacts are several pixels
YAW = CameraMotion(omega_W_radps=(0.0, 0.0, YAW_RATE))


def camera_pose(renderer: Renderer, distance_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    R_C_O, t_C_O = marker_pose_facing(distance_m)
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    return R_W_C, p_W_O - R_W_C @ t_C_O


def frame(
    link: AnalogLink,
    seed: int = 1,
    motion: CameraMotion | None = None,
    distance_m: float = 1.0,
    base: Effects | None = None,
) -> np.ndarray:
    """One frame of a fresh renderer (no sensor noise unless `base` has it)."""
    renderer = Renderer(CAL, seed=seed)
    R_W_C, p_W_C = camera_pose(renderer, distance_m)
    fx = replace(base or Effects(), analog=link)
    return renderer.render(R_W_C, p_W_C, effects=fx, motion=motion)


def expected_velocity_px_s(distance_m: float = 1.0) -> float:
    """Horizontal image velocity of the marker centre while the camera yaws at YAW_RATE,
    from the lens model directly (not the renderer's own estimate)."""
    renderer = Renderer(CAL)
    R_W_C, p_W_C = camera_pose(renderer, distance_m)
    _, p_W_O = renderer.marker_pose_W()
    lens = LensModel(CAL)
    dt = 1e-4
    us = []
    for s in (-dt, dt):
        R = rot_z(YAW_RATE * s) @ R_W_C
        us.append(lens.project((R.T @ (p_W_O - p_W_C)).reshape(1, 3))[0, 0])
    return float((us[1] - us[0]) / (2 * dt))


def left_edge_x(img: np.ndarray, rows: slice | np.ndarray, x_guess: float, half: int = 4) -> float:
    """Sub-pixel x of the marker's left outer edge (white quiet zone -> black border): the
    centroid of the row-averaged profile's gradient within +-half px of x_guess."""
    profile = img[rows].astype(np.float64).mean(axis=0)
    x0 = round(x_guess) - half
    seg = profile[x0 : x0 + 2 * half + 2]
    g = -np.diff(seg)  # bright to dark: positive
    xs = x0 + 0.5 + np.arange(g.size)
    return float((xs * g).sum() / g.sum())


def truth_corners(distance_m: float = 1.0) -> np.ndarray:
    R_C_O, t_C_O = marker_pose_facing(distance_m)
    _, corners = render_marker_view(R_C_O, t_C_O, CAL, effects=Effects())
    return corners


# --- off is off -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "base",
    [
        Effects(),
        Effects(noise_sigma=2.0, blur_sigma_px=0.7, exposure_time_s=0.01),
        Effects(shot_noise=3.0, interference_probability=1.0, glare_amplitude=40.0),
    ],
    ids=["clean", "noise_blur_motion", "shot_interference_glare"],
)
def test_off_is_bit_identical(base: Effects) -> None:
    # everything but the on switches changed: still off
    idle = AnalogLink(interlace_jitter_px=2.0, bands_amplitude=80.0, bursts_sigma=90.0)
    assert not idle.active and AnalogLink() == NO_ANALOG
    a, b, c = (Renderer(CAL, seed=4) for _ in range(3))
    R_W_C, p_W_C = camera_pose(a)
    motion = CameraMotion(v_W_mps=(0.1, 0.2, 0.0), omega_W_radps=(0.0, 0.0, 0.5))
    for _ in range(3):  # the noise streams carry on identically
        fa = a.render(R_W_C, p_W_C, effects=base, motion=motion)
        fb = b.render(R_W_C, p_W_C, effects=replace(base, analog=NO_ANALOG), motion=motion)
        fc = c.render(R_W_C, p_W_C, effects=replace(base, analog=idle), motion=motion)
        assert np.array_equal(fa, fb) and np.array_equal(fa, fc)


def test_off_in_the_scenario_is_the_default_camera() -> None:
    assert SimCameraConfig.from_mapping({"analog": {}}) == SimCameraConfig()
    assert Scenario.from_text("[camera.analog]\n").camera == Scenario().camera


def test_analog_on_leaves_the_sensor_noise_as_it_was() -> None:
    base = Effects(noise_sigma=3.0)
    link = AnalogLink(bands_probability=1.0, bands_amplitude=30.0)
    noisy, clean = frame(NO_ANALOG, base=base), frame(NO_ANALOG)
    banded = frame(link, base=base)
    banded_clean = frame(link)
    # the rows no band touched carry exactly the same noise
    untouched = np.all(banded_clean == clean, axis=1)
    assert untouched.sum() > 300
    assert np.array_equal(banded[untouched], noisy[untouched])


# --- each artefact as specified ---------------------------------------------------------------
def test_interlace_odd_rows_are_the_later_field_shifted() -> None:
    clean = frame(NO_ANALOG)
    woven = frame(AnalogLink(interlace=True, interlace_shift_px=(3.0, 0.0)))
    assert np.array_equal(woven[0::2], clean[0::2])  # the even field is the rendered instant
    diff = woven[1::2, 8:-8].astype(int) - clean[1::2, 5:-11].astype(int)
    assert np.abs(diff).max() <= 1  # odd rows: the frame moved 3 px right
    assert np.abs(woven[1::2].astype(int) - clean[1::2]).max() > 50


def test_interlace_with_motion_shifts_the_odd_field_by_velocity_times_field_period() -> None:
    period = 0.02  # PAL
    link = AnalogLink(interlace=True, interlace_field_period_s=period)
    clean = frame(NO_ANALOG)
    woven = frame(link, motion=YAW)
    corners = truth_corners()
    rows = np.arange(int(corners[0, 1]) + 8, int(corners[3, 1]) - 8)
    even, odd = rows[rows % 2 == 0], rows[rows % 2 == 1]
    expected = expected_velocity_px_s() * period
    assert abs(expected) > 3.0
    x_clean = left_edge_x(clean, odd, corners[0, 0])
    x_even = left_edge_x(woven, even, corners[0, 0])
    x_odd = left_edge_x(woven, odd, corners[0, 0] + expected)
    assert x_even == pytest.approx(left_edge_x(clean, even, corners[0, 0]), abs=1e-9)
    assert x_odd - x_clean == pytest.approx(expected, abs=0.1)


def test_rolling_shutter_shift_is_readout_time_times_motion_per_row() -> None:
    readout, dist = 0.08, 0.6
    clean = frame(NO_ANALOG, distance_m=dist)
    skewed = frame(AnalogLink(rolling_shutter_readout_s=readout), motion=YAW, distance_m=dist)
    velocity = expected_velocity_px_s(dist)
    corners = truth_corners(dist)
    h = CAL.height
    top, bottom = int(corners[0, 1]) + 8, int(corners[3, 1]) - 8
    measured, predicted = [], []
    for r in range(top, bottom - 5, 6):
        band = slice(r, r + 6)
        centre = r + 2.5
        want = velocity * readout * (centre / (h - 1) - 0.5)
        got = left_edge_x(skewed, band, corners[0, 0] + want) - left_edge_x(
            clean, band, corners[0, 0]
        )
        measured.append(got)
        predicted.append(want)
    assert np.ptp(predicted) > 3.0  # the skew across the marker is well above the accuracy
    np.testing.assert_allclose(measured, predicted, atol=0.1)


def test_rolling_shutter_and_interlace_together_add_up() -> None:
    rs = AnalogLink(rolling_shutter_readout_s=0.05)
    both = replace(rs, interlace=True, interlace_field_period_s=0.0, interlace_shift_px=(3.0, 0.0))
    a, b = frame(rs, motion=YAW), frame(both, motion=YAW)
    assert np.array_equal(a[0::2], b[0::2])
    assert np.abs(b[1::2, 8:-8].astype(int) - a[1::2, 5:-11]).max() <= 1


def test_bleed_kernel_smears_right_and_rings_with_flat_areas_kept() -> None:
    step = np.zeros((4, 120), np.float32)
    step[:, 60:] = 200.0
    smear = analog.bleed(step, analog.bleed_kernel(1.5, 0.0, 3.0))
    # the edge trails to the right (50 % one pixel later), nothing moves to its left
    assert np.all(smear[:, :60] == 0.0)

    def x50(row: np.ndarray) -> float:
        return float(np.interp(100.0, row[55:80], np.arange(55, 80)))

    assert 0.3 < x50(smear[0]) - x50(step[0]) < 2.0
    assert np.all(np.diff(smear[0]) >= -1e-4)  # a trail alone does not ring
    k = analog.bleed_kernel(0.5, 0.3, 3.0)
    assert k.sum() == pytest.approx(1.0, abs=1e-6)
    out = analog.bleed(step, k)
    # flat levels away from the edge are kept; the ringing follows the edge, fading
    assert np.abs(out[:, :59]).max() < 1e-3 and np.abs(out[:, 85:] - 200).max() < 0.5
    assert out[0].max() > 200 * 1.05
    crossings = np.count_nonzero(np.diff(np.sign(out[0, 61:85] - 200.0)) != 0)
    assert crossings >= 3
    # horizontal only: a horizontal edge (constant along rows) is untouched
    rows = np.zeros((40, 64), np.float32)
    rows[20:] = 150.0
    assert np.abs(analog.bleed(rows, k) - rows).max() < 1e-3


def test_bleed_in_the_renderer_is_that_filter_on_the_frame() -> None:
    link = AnalogLink(bleed_smear_px=1.0, bleed_ringing=0.2)
    renderer = Renderer(CAL, seed=1)
    R_W_C, p_W_C = camera_pose(renderer)
    linear = renderer.render_linear(R_W_C, p_W_C) * np.float32(255.0)
    kernel = analog.bleed_kernel(1.0, 0.2, 3.0)
    want = np.clip(analog.bleed(linear, kernel) + 0.5, 0, 255).astype(np.uint8)
    got = frame(link)
    assert np.abs(got.astype(int) - want).max() <= 1
    assert np.abs(got.astype(int) - frame(NO_ANALOG)).max() > 10


def test_bands_are_full_width_soft_rows_of_one_sign() -> None:
    amplitude = 30.0
    link = AnalogLink(bands_probability=1.0, bands_amplitude=amplitude, bands_max_count=3)
    diff = frame(link).astype(int) - frame(NO_ANALOG)
    touched = np.nonzero(np.any(diff != 0, axis=1))[0]
    assert touched.size > 0
    runs = np.split(touched, np.nonzero(np.diff(touched) > 1)[0] + 1)
    assert 1 <= len(runs) <= 3
    for run in runs:
        assert run.size <= 2 * 1.5 * 12 + 2  # at most 1.5 x bands_height_px (and rounding)
    strong = diff[touched][np.abs(diff[touched]).max(axis=1) > 5]
    for row in strong:  # across the width, of one sign (bright or dark band)
        nz = row[row != 0]
        assert nz.size > 0.9 * row.size
        assert np.all(nz > 0) or np.all(nz < 0)
    assert amplitude * 0.3 <= np.abs(diff).max() <= amplitude + 1


def test_bursts_are_a_streak_of_noise_rows() -> None:
    link = AnalogLink(bursts_probability=1.0, bursts_sigma=50.0, bursts_rows=5, bursts_tear_px=0)
    diff = frame(link).astype(int) - frame(NO_ANALOG)
    touched = np.nonzero(np.any(diff != 0, axis=1))[0]
    assert touched.size == 5 and np.all(np.diff(touched) == 1)
    streak = diff[touched]
    cols = np.nonzero(np.any(streak != 0, axis=0))[0]
    assert cols.size >= CAL.width // 4
    assert 25.0 < streak[:, cols].std() < 60.0  # sigma 50 less what the clipping removes


def test_jpeg_blocks_sit_on_the_8x8_grid_and_match_opencv() -> None:
    clean = frame(NO_ANALOG)
    coded = frame(AnalogLink(jpeg_quality=30))
    ok, buf = cv2.imencode(".jpg", clean, [cv2.IMWRITE_JPEG_QUALITY, 30])
    assert ok and np.array_equal(coded, cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE))
    err = coded.astype(np.float64) - clean
    dx = np.abs(np.diff(err, axis=1)).mean(axis=0)  # between columns j and j + 1
    dy = np.abs(np.diff(err, axis=0)).mean(axis=1)
    at_x = dx[7::8].mean() / np.delete(dx, np.s_[7::8]).mean()
    at_y = dy[7::8].mean() / np.delete(dy, np.s_[7::8]).mean()
    assert at_x > 1.3 and at_y > 1.3  # the error jumps at block boundaries
    fine = frame(AnalogLink(jpeg_quality=95)).astype(np.float64) - clean
    assert np.abs(fine).mean() < np.abs(err).mean()


# --- seeded -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "link",
    [
        AnalogLink(interlace=True, interlace_jitter_px=1.0),
        AnalogLink(bands_probability=1.0),
        AnalogLink(bursts_probability=1.0),
        FPV_RECEIVER,
    ],
    ids=["interlace_jitter", "bands", "bursts", "fpv_receiver"],
)
def test_artefacts_are_seeded(link: AnalogLink) -> None:
    motion = CameraMotion(omega_W_radps=(0.0, 0.0, 0.3))
    a = frame(link, seed=5, motion=motion)
    assert np.array_equal(a, frame(link, seed=5, motion=motion))
    assert not np.array_equal(a, frame(link, seed=6, motion=motion))


# --- the detector through each artefact ---------------------------------------------------------
MOTION = CameraMotion(v_W_mps=(0.0, 0.15, 0.0), omega_W_radps=(0.0, 0.0, 0.35))
# median corner RMS (px) the detector keeps at these levels, against the rendered pose's
# corners (the geometric artefacts move the image, so they set the larger bounds)
# (measured: interlace 0.27, rolling shutter 0.08, bleed 0.35, bands 0.02, bursts 0.02,
# jpeg 0.05, all of them 0.68; without artefacts 0.02)
CORNER_BOUND_PX = {
    "interlace": 0.6,
    "rolling_shutter": 0.3,
    "bleed": 0.7,
    "bands": 0.1,
    "bursts": 0.1,
    "jpeg": 0.15,
    "fpv_receiver": 1.2,
}


@pytest.mark.parametrize("name", [*MODERATE, "fpv_receiver"], ids=lambda n: f"{n}")
def test_detector_finds_the_marker_at_moderate_levels(name: str, record_property) -> None:
    link = FPV_RECEIVER if name == "fpv_receiver" else MODERATE[name]
    detector = MarkerDetector(camera=CAL, marker_length_m=0.2, tracking=False)
    effects = Effects(noise_sigma=2.0, blur_sigma_px=0.7, analog=link)
    rng = np.random.default_rng(11)
    errors = []
    poses = 8
    for k in range(poses):
        dist = 0.5 + 1.0 * k / (poses - 1)
        R, t = marker_pose_facing(
            dist, float(rng.uniform(-25, 25)), 0.0, float(rng.uniform(-10, 10))
        )
        img, truth = render_marker_view(R, t, CAL, effects=effects, seed=300 + k, motion=MOTION)
        found = [d for d in detector.detect(img) if d.id == 24]
        if found:
            errors.append(float(np.sqrt(((found[0].corners - truth) ** 2).sum(axis=1).mean())))
    p50 = float(np.median(errors)) if errors else math.inf
    record_property("recall", len(errors) / poses)
    record_property("corner_rms_px_p50", p50)
    print(f"{name}: recall {len(errors)}/{poses}, corner RMS p50 {p50:.3f} px")
    assert len(errors) >= poses - 1, f"{name}: found {len(errors)} of {poses}"
    assert p50 <= CORNER_BOUND_PX[name]


# --- configuration ----------------------------------------------------------------------------
def test_the_fpv_scenario_file_has_the_receiver_levels() -> None:
    scenario = Scenario.from_file(ROOT / "scenarios" / "analog-fpv.toml")
    assert scenario.camera.analog == FPV_RECEIVER
    assert scenario.camera.effects().analog == FPV_RECEIVER


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[camera.analog]\nwobble = 1", r"scenario\.camera\.analog\.wobble: unknown key"),
        ("[camera.analog]\njpeg_quality = 101", r"scenario\.camera\.analog\.jpeg_quality"),
        ("[camera.analog]\njpeg_quality = 80.0", r"scenario\.camera\.analog\.jpeg_quality"),
        ("[camera.analog]\ninterlace = 1", r"scenario\.camera\.analog\.interlace: must be true"),
        ("[camera.analog]\nbands_probability = -0.1", r"analog\.bands_probability"),
        ("[camera.analog]\nbleed_smear_px = 'a'", r"analog\.bleed_smear_px: must be a number"),
        ("[camera.analog]\ninterlace_shift_px = [1]", r"analog\.interlace_shift_px"),
        ("[camera]\nanalog = 3", r"scenario\.camera\.analog: must be a table"),
    ],
)
def test_bad_analog_keys_are_refused_by_name(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Scenario.from_text(text)


def test_every_analog_key_is_documented_with_its_default() -> None:
    doc = (ROOT / "docs" / "scenario.md").read_text(encoding="utf-8")
    section = doc.split("### `[camera.analog]`", 1)[1].split("\n## ", 1)[0]
    for f in fields(AnalogLink):
        row = re.search(rf"^\| `{f.name}` \| ([^|]+) \|", section, re.MULTILINE)
        assert row is not None, f"camera.analog.{f.name} is not documented"
        default = getattr(NO_ANALOG, f.name)
        cell = row.group(1)
        if isinstance(default, bool):
            assert str(default).lower() in cell
        elif isinstance(default, tuple):
            assert all(f"{v}" in cell for v in default)
        else:
            number = float(re.findall(r"-?\d+\.?\d*", cell)[0])
            assert number == pytest.approx(default, abs=1e-4), f.name


def test_the_sim_camera_passes_its_motion_for_the_geometric_artefacts() -> None:
    """With motion blur off (exposure_time_s 0) the camera still hands the renderer its
    motion when the rolling shutter needs it: a yawing vehicle's frame is skewed."""

    def pose(_t: float):
        R_W_B = rot_z(math.pi)  # facing the marker at the origin from +x
        return R_W_B, np.array([1.2, 0.0, 0.3]), np.zeros(3), 1.5

    base = {"noise_sigma": 0.0, "exposure_time_s": 0.0}
    still = SimCamera(SimCameraConfig.from_mapping(base), pose_source=pose, seed=2)
    skew = SimCamera(
        SimCameraConfig.from_mapping({**base, "analog": {"rolling_shutter_readout_s": 0.03}}),
        pose_source=pose,
        seed=2,
    )
    a, b = still.capture(0.0), skew.capture(0.0)
    assert a is not None and b is not None
    assert not np.array_equal(a[0], b[0])


def test_the_bench_section_reports_every_artefact_against_the_truth(monkeypatch) -> None:
    from cfvision.benchmarks import artefacts

    monkeypatch.setattr(artefacts, "DISTANCES_M", (1.0,))
    monkeypatch.setattr(artefacts, "QUICK_FRAMES_PER_DISTANCE", 1)
    monkeypatch.setattr(artefacts, "QUICK_TIMING_FRAMES", 1)
    out = artefacts.run_artefacts_bench(CAL, quick=True)
    assert set(out["rows"]) == {"none", *MODERATE, "fpv_receiver"}
    assert out["levels"]["none"] == {} and out["levels"]["jpeg"] == {"jpeg_quality": 60}
    for row in out["rows"].values():
        assert row["frames"] == 1 and 0.0 <= row["recall"] <= 1.0 and row["render_ms_p50"] > 0
    none, fpv = out["rows"]["none"], out["rows"]["fpv_receiver"]
    assert none["recall"] == 1.0 and none["corner_rms_px_p50"] < 0.1
    # the receiver's mix moves the image (interlacing, smear): its corners are further off
    assert fpv["corner_rms_px_p50"] > 2 * none["corner_rms_px_p50"]
