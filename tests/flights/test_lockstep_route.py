"""A route between markers in lockstep (`cfvision fly --mission`): scenarios/markers.toml,
7 -> 12 -> land at 24 over the map `cfvision map --sim` built (missions/markers-map.yaml),
judged on the simulator's ground truth."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.flights.route_truth import spot_in_world
from cfvision.mission.config import load_config
from cfvision.mission.route import load_route, route_from_mapping
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.marker_map import MapMarker, MarkerMap, maps_agree
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.fixture(scope="module")
def route_flight(tmp_path_factory: pytest.TempPathFactory) -> LockstepFlight:
    return fly_lockstep(
        Scenario.from_file(SCENARIOS / "markers.toml"),
        load_config(None),
        seed=0,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path_factory.mktemp("route"),
        route=load_route(MISSIONS / "markers-route.toml"),
    )


def test_the_shipped_map_is_the_scenarios_markers() -> None:
    scenario = Scenario.from_file(SCENARIOS / "markers.toml")
    built = MarkerMap.load(MISSIONS / "markers-map.yaml")
    truth = [
        MapMarker(i, built.marker(i).length_m, R, t)
        for i, (R, t) in scenario.true_marker_poses().items()
    ]
    for marker_id, dt_m, angle_deg in maps_agree(truth, built):
        assert dt_m < 0.005 and angle_deg < 0.5, marker_id


def test_waypoint_spots_from_the_true_marker_poses() -> None:
    # the spot in W from the scenario's own placement of each stand (x, y, yaw)
    scenario = Scenario.from_file(SCENARIOS / "markers.toml")
    for m in scenario.markers:
        yaw = math.radians(m.yaw_deg)
        normal = np.array([math.cos(yaw), math.sin(yaw)])
        side = np.array([-math.sin(yaw), math.cos(yaw)])
        want = np.array([m.x_m, m.y_m]) + 0.6 * normal + 0.1 * side
        x, y, heading = spot_in_world(scenario, m.id, 0.6, 0.1)
        assert np.allclose([x, y], want, atol=1e-9)
        assert math.cos(heading - yaw) == pytest.approx(-1.0)  # facing the marker


def test_a_route_reaches_each_waypoint_and_lands_at_the_last(route_flight: LockstepFlight) -> None:
    f = route_flight
    r = f.result
    assert r.outcome.value == "landed", r.reason
    assert not f.crashed
    route = f.summary["route"]
    assert [leg["marker"] for leg in route["legs"]] == [7, 12, 24]
    assert route["waypoints_reached"] == route["waypoints_planned"] == 2
    for w, marker in zip(route["waypoints"], (7, 12), strict=True):
        assert w["marker"] == marker
        truth = w["truth"]
        assert truth["error_m"] < 0.03, w
        assert abs(truth["z_m"]) < 0.03, w
        assert abs(truth["yaw_error_deg"]) < 5.0, w
    times = [w["t_s"] for w in route["waypoints"]]
    assert times == sorted(times)
    # the landing, judged by the simulator against the spot in front of marker 24
    assert f.landing is not None and f.landing.distance_m < 0.05
    assert route["landing"]["truth"]["error_m"] == pytest.approx(f.landing.distance_m)
    rest = f.world.truth()
    assert rest.on_ground
    x, y, _ = spot_in_world(f.world.scenario, 24, f.config.approach.standoff_m, 0.0)
    assert math.hypot(rest.x_m - x, rest.y_m - y) < 0.05
    # each leg re-targets and searches with the existing states
    reasons = [tr["reason"] for tr in r.transitions if tr["to"] == "search"]
    assert any("on to marker 12" in why for why in reasons)
    assert any("on to marker 24" in why for why in reasons)


def test_the_log_has_the_leg_of_every_tick(route_flight: LockstepFlight) -> None:
    assert route_flight.log_dir is not None
    with (route_flight.log_dir / "flight.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    legs = [(r["leg"], r["leg_marker"]) for r in rows if r["state"] not in ("preflight",)]
    seen = list(dict.fromkeys(legs))
    assert seen == [("0", "7"), ("1", "12"), ("2", "24")]


def test_lateral_offsets_put_the_vehicle_beside_the_markers_axis() -> None:
    # the core's map is shifted by the offset; the truth is the scenario's marker pose moved
    # along the marker's own y: they agree only if the shift has the right sign and axis
    route = route_from_mapping(
        {
            "map_file": str(MISSIONS / "markers-map.yaml"),
            "waypoints": [
                {"marker": 7, "offset_m": 0.5, "lateral_m": 0.1, "height_m": 0.35, "hold_s": 0.5}
            ],
            "land_at": {"marker": 24, "lateral_m": -0.05},
        }
    )
    f = fly_lockstep(
        Scenario.from_file(SCENARIOS / "markers.toml"),
        load_config(None),
        seed=1,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        route=route,
    )
    assert f.result.outcome.value == "landed", f.result.reason
    (w,) = f.summary["route"]["waypoints"]
    assert w["truth"]["error_m"] < 0.03, w
    rest = f.world.truth()
    x, y, _ = spot_in_world(f.world.scenario, 24, f.config.approach.standoff_m, -0.05)
    assert math.hypot(rest.x_m - x, rest.y_m - y) < 0.05
    # 5 cm to the side of where a landing on the axis would be
    x0, y0, _ = spot_in_world(f.world.scenario, 24, f.config.approach.standoff_m, 0.0)
    assert math.hypot(rest.x_m - x0, rest.y_m - y0) > 0.03
