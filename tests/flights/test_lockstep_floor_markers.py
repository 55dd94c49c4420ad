"""A marker on the floor (scenarios/downward.toml: precision landing, camera looking down) in
a world with more markers: a further marker on its own stand (`[[markers]]`), and a mission
localising against a marker map (`marker.map_file`, the core's marker-set solve). Both fly
and land on the floor marker in lockstep, judged on the simulator's ground truth."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import MissionConfig, load_config, load_marker_map
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.marker_map import single_marker_map
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S

pytestmark = [pytest.mark.sim, pytest.mark.slow]

DOWNWARD = (Path(__file__).resolve().parents[2] / "scenarios" / "downward.toml").read_text(
    encoding="utf-8"
)
# A further marker on a stand beside the floor marker, as scenarios/markers.toml places them.
STAND = "\n[[markers]]\nid = 7\nsize_m = 0.15\nx_m = -1.0\ny_m = 0.8\nheight_m = 0.5\n"
SEED = 3


def fly(scenario: Scenario, config: MissionConfig) -> LockstepFlight:
    return fly_lockstep(
        scenario, config, seed=SEED, charge_processing=False, fixed_processing_s=FIXED_PROCESSING_S
    )


def assert_landed_on_the_floor_marker(flight: LockstepFlight) -> None:
    assert flight.result.outcome.value == "landed", flight.result.reason
    assert not flight.crashed
    rest = flight.world.truth()
    assert rest.on_ground
    m = flight.world.scenario.marker
    assert math.hypot(rest.x_m - m.floor_x_m, rest.y_m - m.floor_y_m) < 0.03
    assert flight.landing is not None and flight.landing.distance_m < 0.03


def test_a_floor_marker_with_a_further_marker_on_a_stand_lands_on_it() -> None:
    scenario = Scenario.from_text(DOWNWARD + STAND)
    assert scenario.marker.on_floor and [m.id for m in scenario.markers] == [7]
    # the stand is in the world the vehicle flies in (it collides with it)
    assert any("7" in box.name for box in scenario.geometry().obstacles)
    assert_landed_on_the_floor_marker(fly(scenario, load_config(None)))


def test_a_floor_marker_flown_with_a_marker_map_lands_on_it(tmp_path: Path) -> None:
    config = load_config(None)
    path = tmp_path / "map.yaml"
    single_marker_map(config.marker.dictionary, 24, 0.2).save(path)
    config = config.replace("marker", map_file=str(path))
    scenario = Scenario.from_text(DOWNWARD)
    flight = fly(scenario, config)
    # flown with the map: the core's marker-set solve gave the poses (FrameCoreAdapter)
    assert flight.config.marker.map_file == str(path)
    assert flight.config.precland.enabled  # the floor's precision landing, set by the sim
    assert load_marker_map(flight.config.marker) is not None
    assert_landed_on_the_floor_marker(flight)
