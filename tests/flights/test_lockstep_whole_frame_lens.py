"""The thesis mission in lockstep through the thesis camera's whole-frame lens model
(`CameraCalibration.thesis_whole_frame`, a scenario's `camera.calibration_file`): the
simulated camera and the mission share the rational model; judged on the simulator's ground
truth."""

from __future__ import annotations

import math
from pathlib import Path

from cfvision.flights.lockstep import fly_lockstep
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED

WHOLE_FRAME = '[camera]\ncalibration_file = "thesis_whole_frame"\n'


def test_the_thesis_mission_lands_through_the_whole_frame_lens(tmp_path: Path) -> None:
    scenario = Scenario.from_text(WHOLE_FRAME)
    assert scenario.camera.calibration().model == "rational"
    flight = fly_lockstep(
        scenario,
        load_config(None),
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path,
    )
    r = flight.result
    assert r.outcome.value == "landed", r.reason
    assert not flight.crashed and flight.landing is not None
    assert flight.landing.distance_m < 0.05
    assert abs(math.degrees(flight.landing.yaw_rel_rad)) < 5.0
    states = [tr["to"] for tr in r.transitions]
    for state in ("search", "align", "lock", "approach", "land", "done"):
        assert state in states


def test_with_the_whole_frame_lens_vision_reaches_the_stand_off(tmp_path: Path) -> None:
    """No blind stretch (approach.blind_final_m = 0): the mission servos on vision down to the
    0.15 m stand-off (the 200 mm marker's corners about 45 degrees off the axis, at the edge
    of where the thesis's Brown model is one-to-one) and lands there without flying on
    odometry."""
    config = load_config(None).replace("approach", blind_final_m=0.0)
    flight = fly_lockstep(
        Scenario.from_text(WHOLE_FRAME),
        config,
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path,
    )
    r = flight.result
    assert r.outcome.value == "landed", r.reason
    assert flight.landing is not None and flight.landing.distance_m < 0.05
    states = [tr["to"] for tr in r.transitions]
    assert "approach" in states and "final" not in states
