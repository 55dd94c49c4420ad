"""Precision landing on a marker below (scenarios/downward.toml: the marker face up on the
floor, the camera pitched straight down), flown in lockstep with the `cfvision fly` mission
code. The landing error is the simulator's ground truth: the touchdown point against the
marker centre. A marker hidden during the descent (the `marker_occluded` fault) makes the
mission climb back and search again, and once the retries are used up or the search times
out, fall back (land in place, or abort)."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Any

import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import ConfigError, MissionConfig, load_config
from cfvision.mission.states import Outcome
from cfvision.sim.faults import Fault
from cfvision.sim.world.scenario import Scenario, StartPose

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "downward.toml"
TOLERANCE_M = 0.05  # the landing goal: within 5 cm of the marker centre


def fly(start: StartPose | None = None, faults: tuple[Fault, ...] = (), **precland: Any) -> Any:
    sc = Scenario.from_file(SCENARIO)
    sc = dataclasses.replace(sc, start=start or sc.start, faults=faults)
    config: MissionConfig = load_config().replace("flight", mission_timeout_s=90.0)
    if precland:
        config = config.replace("precland", **precland)
    return fly_lockstep(sc, config, seed=3, charge_processing=False)


@functools.cache
def t_occlude_s() -> float:
    """Mid-descent: halfway through the DESCEND state of the nominal flight, which a flight
    with a later fault flies identically up to the fault (the same seed)."""
    tr = fly().result.transitions
    start = next(t["t_s"] for t in tr if (t["from"], t["to"]) == ("converge", "descend"))
    end = next(t["t_s"] for t in tr if t["from"] == "descend")
    return 0.5 * (start + end)


def path_of(flight: LockstepFlight) -> list[str]:
    return [f"{t['from']}->{t['to']}" for t in flight.result.transitions]


@pytest.mark.parametrize(
    ("x_m", "y_m", "yaw_deg"),
    [(0.3, 0.0, 180.0), (0.0, -0.4, 45.0), (-0.35, 0.35, -120.0)],
)
def test_lands_on_the_floor_marker_from_an_offset_start(
    x_m: float, y_m: float, yaw_deg: float
) -> None:
    flight = fly(StartPose(x_m=x_m, y_m=y_m, yaw_deg=yaw_deg))
    assert not flight.crashed
    assert flight.result.outcome is Outcome.LANDED, flight.result.reason
    assert path_of(flight) == [
        "preflight->takeoff", "takeoff->search", "search->converge", "converge->descend",
        "descend->land", "land->done",
    ]  # fmt: skip
    assert flight.target_xy_m == (0.0, 0.0)
    assert flight.landing is not None
    assert flight.landing.distance_m < TOLERANCE_M, flight.landing
    # The yaw loop turned the body along the marker's x axis (relative yaw 0 on the floor).
    assert abs(flight.landing.yaw_rel_rad) < math.radians(10.0), flight.landing
    assert flight.world.truth().on_ground
    # The allowed volume held: never above the safety height (simulator truth).
    assert max(p.z_m for p in flight.world._history) < load_config().safety.max_height_m


def test_marker_hidden_during_the_descent_retries_then_lands_on_it() -> None:
    flight = fly(faults=(Fault("marker_occluded", t_occlude_s(), 2.0),))
    path = path_of(flight)
    reasons = [t["reason"] for t in flight.result.transitions]
    assert "descend->search" in path, path
    assert any("climbing back to search (retry 1 of 3)" in r for r in reasons)
    # Found again after the occlusion, converged and descended once more.
    assert path[path.index("descend->search") :][:4] == [
        "descend->search", "search->converge", "converge->descend", "descend->land",
    ]  # fmt: skip
    assert flight.result.outcome is Outcome.LANDED, flight.result.reason
    assert flight.landing is not None and flight.landing.distance_m < TOLERANCE_M


def test_marker_gone_for_good_retries_then_aborts_in_place() -> None:
    """Lost during the descent, retried once: the search at the search height times out and
    the fallback 'abort' lands where it is, outcome aborted."""
    flight = fly(
        faults=(Fault("marker_occluded", t_occlude_s()),),
        max_retries=1,
        search_timeout_s=3.0,
        fallback="abort",
    )
    path = path_of(flight)
    assert path[-4:] == ["converge->descend", "descend->search", "search->land", "land->done"]
    assert "retry 1 of 1" in flight.result.transitions[-3]["reason"]
    assert flight.result.outcome is Outcome.ABORTED
    assert flight.result.reason.startswith("precision landing aborted: marker 24 not found")
    assert not flight.crashed and flight.world.truth().on_ground


def test_no_retries_left_falls_back_to_landing_in_place() -> None:
    flight = fly(faults=(Fault("marker_occluded", t_occlude_s()),), max_retries=0)
    path = path_of(flight)
    assert path[-3:] == ["converge->descend", "descend->land", "land->done"]
    assert flight.result.outcome is Outcome.LANDED  # fallback 'land', as PX4 lands
    assert "fallback: marker lost while descending, 0 retries used" in flight.result.reason
    assert not flight.crashed and flight.world.truth().on_ground


def test_precland_config_is_checked_by_key() -> None:
    config = load_config()
    assert config.precland.mode == "off" and not config.precland.enabled  # forward mission
    with pytest.raises(ConfigError, match=r"^precland\.mode: "):
        config.replace("precland", mode="sideways")
    with pytest.raises(ConfigError, match=r"^precland\.fallback: "):
        config.replace("precland", fallback="pray")
    with pytest.raises(ConfigError, match=r"^precland\.search_height_m: "):
        config.replace("precland", mode="floor", search_height_m=1.5)
    with pytest.raises(ConfigError, match=r"^precland\.final_height_m: "):
        config.replace("precland", mode="floor", search_height_m=0.5, final_height_m=0.6)
    assert math.isclose(config.replace("precland", mode="floor").precland.search_height_m, 1.0)


def test_eval_trials_start_beside_the_floor_marker() -> None:
    """`cfvision eval` on a floor marker: random starts 0.3-0.5 m from its centre, every
    direction and heading; a wall scenario's starts are the ones it always had."""
    from cfvision.evaluation.trials import generate_trials, trial_scenario

    sc = Scenario.from_file(SCENARIO)
    specs = generate_trials(40, 0)
    starts = [trial_scenario(spec, sc).start for spec in specs]
    offsets = [math.hypot(s.x_m, s.y_m) for s in starts]
    assert min(offsets) >= 0.3 and max(offsets) <= 0.5
    assert max(offsets) - min(offsets) > 0.1
    bearings = [math.atan2(s.y_m, s.x_m) for s in starts]
    assert min(bearings) < -2.0 and max(bearings) > 2.0  # all around it
    wall = trial_scenario(specs[0], Scenario()).start
    x, y, yaw = specs[0].start_pose_W()
    assert (wall.x_m, wall.y_m) == (x, y) and math.radians(wall.yaw_deg) == pytest.approx(yaw)
