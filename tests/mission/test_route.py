"""Route files (mission.route): what they say, the legs the mission flies, and clear errors
naming the key for bad ones."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfvision.mission.config import load_config
from cfvision.mission.route import RouteError, configure, legs_for, load_route, route_from_mapping

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
MISSIONS = Path(__file__).resolve().parents[2] / "missions"
MAP = str(MISSIONS / "markers-map.yaml")


def route_data(**over: object) -> dict[str, object]:
    data: dict[str, object] = {
        "map_file": MAP,
        "waypoints": [{"marker": 7, "offset_m": 0.5}, {"marker": 12, "lateral_m": 0.1}],
        "land_at": 24,
    }
    data.update(over)
    return data


def test_the_shipped_route_reads_and_its_legs_end_in_a_landing() -> None:
    route = load_route(MISSIONS / "markers-route.toml")
    config = configure(route, load_config(None))
    # the map is relative to the route file; the first leg's marker is the target
    assert Path(config.marker.map_file) == MISSIONS / "markers-map.yaml"
    assert config.marker.id == 7
    assert config.marker.length_m == pytest.approx(0.15)
    legs = legs_for(route, config)
    assert [leg.marker_id for leg in legs] == [7, 12, 24]
    assert [leg.lands for leg in legs] == [False, False, True]
    assert legs[0].servo_standoff_m == 0.5 and legs[0].height_m == 0.35
    # the landing leg servos to where the blind stretch begins, at the hover height
    assert legs[-1].servo_standoff_m == pytest.approx(config.approach.vision_standoff_m)
    assert legs[-1].height_m == config.flight.hover_height_m


def test_land_at_as_a_table_and_defaults() -> None:
    route = route_from_mapping(route_data(land_at={"marker": 24, "lateral_m": -0.05}))
    assert route.land_at.marker == 24 and route.land_at.lateral_m == -0.05
    w = route.waypoints[1]
    assert (w.marker, w.offset_m, w.lateral_m, w.hold_s) == (12, 0.5, 0.1, 1.0)
    assert math.isnan(w.height_m)


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"map_file": ""}, "map_file: expected"),
        ({"waypoints": {"marker": 7}}, "waypoints: expected a list"),
        ({"waypoints": [{"offset_m": 0.5}]}, r"waypoints\[0\].marker: missing"),
        ({"waypoints": [{"marker": 7, "offset_m": 0.05}]}, r"waypoints\[0\].offset_m"),
        ({"waypoints": [{"marker": 7, "hold": 1}]}, r"waypoints\[0\].hold: unknown key"),
        ({"waypoints": [{"marker": 7.5}]}, r"waypoints\[0\].marker: expected an integer"),
        ({"land_at": "24"}, "land_at: expected a table"),
        ({"speed": 1}, "speed: unknown key"),
    ],
)
def test_bad_route_files_name_the_key(over: dict[str, object], message: str) -> None:
    with pytest.raises(RouteError, match=message):
        route_from_mapping(route_data(**over))


def test_land_at_is_required() -> None:
    data = route_data()
    del data["land_at"]
    with pytest.raises(RouteError, match="land_at: missing"):
        route_from_mapping(data)


def test_a_marker_not_in_the_map_is_refused() -> None:
    route = route_from_mapping(route_data(land_at=5))
    with pytest.raises(RouteError, match=r"land_at.marker: marker 5 is not in .*ids"):
        configure(route, load_config(None))
    route = route_from_mapping(route_data(waypoints=[{"marker": 9}]))
    with pytest.raises(RouteError, match=r"waypoints\[0\].marker: marker 9"):
        configure(route, load_config(None))


def test_a_height_above_the_allowed_volume_is_refused() -> None:
    route = route_from_mapping(route_data(waypoints=[{"marker": 7, "height_m": 1.3}]))
    with pytest.raises(RouteError, match=r"waypoints\[0\].height_m: 1.3 m must be below"):
        configure(route, load_config(None))


def test_an_unreadable_map_and_a_bad_file_say_where(tmp_path: Path) -> None:
    route = route_from_mapping(route_data(map_file=str(tmp_path / "none.yaml")))
    with pytest.raises(RouteError, match="map_file: "):
        configure(route, load_config(None))
    bad = tmp_path / "route.toml"
    bad.write_text('map_file = "m.yaml"\nland_at = 24\n[[waypoints]]\nmarker = -1\n')
    with pytest.raises(RouteError, match=rf"{bad}: waypoints\[0\].marker"):
        load_route(bad)


def test_fly_refuses_a_bad_mission_file_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cfvision import cli

    bad = tmp_path / "route.toml"
    bad.write_text(f'map_file = "{MAP}"\nland_at = 5\n')
    log_dir = tmp_path / "log"
    code = cli.main(["fly", "--mission", str(bad), "--log-dir", str(log_dir)])
    assert code == 2
    err = capsys.readouterr().err
    assert f"--mission {bad}: land_at.marker: marker 5 is not in" in err
    assert not log_dir.exists()
