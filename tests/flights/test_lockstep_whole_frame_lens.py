"""The thesis mission in lockstep through the simulator's default lens, the thesis camera
modelled over its whole frame (`CameraCalibration.thesis_whole_frame`), against the thesis's
own Brown fit, which folds inside the frame: with `approach.blind_from_lens` and the
whole-frame model the mission sees the marker down to the stand-off and flies no blind
stretch; with the Brown fit it keeps one.
Judged on the simulator's ground truth."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.build import config_for_lens
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.calibration import CameraCalibration
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED

BROWN = '[camera]\ncalibration_file = "thesis"\n'


FROM_LENS = load_config(None).replace("approach", blind_from_lens=True)


def fly(scenario: Scenario, log_dir: Path) -> LockstepFlight:
    flight = fly_lockstep(
        scenario,
        FROM_LENS,
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=log_dir,
    )
    r = flight.result
    assert r.outcome.value == "landed", r.reason
    assert not flight.crashed and flight.landing is not None
    assert flight.landing.distance_m < 0.05
    assert abs(math.degrees(flight.landing.yaw_rel_rad)) < 5.0
    return flight


def vision_at_handover(log_dir: Path) -> float:
    """The vision estimate's forward distance on the last approach tick: where the odometry
    took over."""
    with open(log_dir / "flight.csv", newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["state"] == "approach" and r["est_forward_m"]]
    return float(rows[-1]["est_forward_m"])


def test_with_blind_from_lens_the_default_lens_sees_the_marker_to_the_stand_off(
    tmp_path: Path,
) -> None:
    scenario = Scenario()
    assert scenario.camera.calibration().model == "rational"
    flight = fly(scenario, tmp_path)
    a = flight.config.approach
    assert a.blind_final_m == 0.0 and a.vision_standoff_m == a.standoff_m
    # vision brought it to the stand-off itself; the odometry only its last millimetres
    assert vision_at_handover(tmp_path) == pytest.approx(a.standoff_m, abs=0.02)


def test_the_thesis_brown_fit_keeps_the_blind_stretch(tmp_path: Path) -> None:
    scenario = Scenario.from_text(BROWN)
    assert scenario.camera.calibration().model == "brown5"
    flight = fly(scenario, tmp_path)
    a = flight.config.approach
    assert a.blind_final_m == FROM_LENS.approach.blind_final_m > 0.0
    assert vision_at_handover(tmp_path) == pytest.approx(a.vision_standoff_m, abs=0.02)


def test_the_stretch_follows_the_lens_unless_the_file_sets_it() -> None:
    whole, brown = CameraCalibration.thesis_whole_frame(), CameraCalibration.thesis_default()
    # on by default; off, the configured stretch whatever the lens
    assert load_config(None).approach.blind_from_lens
    off = load_config(None).replace("approach", blind_from_lens=False)
    assert config_for_lens(off, whole).approach.blind_final_m == off.approach.blind_final_m
    config = FROM_LENS
    standoff = config.approach.standoff_m
    assert whole.sees_square(0.2, standoff) and not brown.sees_square(0.2, standoff)
    assert config_for_lens(config, whole).approach.blind_final_m == 0.0
    assert config_for_lens(config, brown).approach.blind_final_m == config.approach.blind_final_m
    # a user's own choice stands, whatever the lens
    chosen = config.replace("approach", blind_final_m=0.05)
    assert config_for_lens(chosen, whole).approach.blind_final_m == 0.05
    # a marker three times as large is not in the frame at the stand-off, whatever the model
    assert not whole.sees_square(0.6, standoff)
    assert config_for_lens(config.replace("marker", length_m=0.6), whole).approach.blind_final_m > 0
