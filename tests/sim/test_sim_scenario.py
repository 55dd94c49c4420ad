"""Scenario files: thesis defaults, every key documented, bad keys and values refused by name."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfvision.sim.faults import FAULT_KINDS
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import World

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenario.md"


def test_defaults_are_the_thesis_scenario() -> None:
    s = Scenario()
    assert (s.marker.dictionary, s.marker.id, s.marker.size_m) == ("ARUCO_MIP_36h12", 24, 0.2)
    # 1.5 m from the marker centre's foot, 30 degrees off its axis, facing the marker.
    assert math.hypot(s.start.x_m, s.start.y_m) == pytest.approx(1.5)
    assert math.degrees(math.atan2(s.start.y_m, s.start.x_m)) == pytest.approx(30.0)
    facing = math.atan2(-s.start.y_m, -s.start.x_m)
    assert math.radians(s.start.yaw_deg) == pytest.approx(facing)
    assert World(s).truth().on_ground


def test_a_full_file_is_read(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(
        """
name = "windy"
physics_rate_hz = 400

[marker]
dictionary = "DICT_4X4_50"
id = 7
size_m = 0.15
height_m = 0.4

[start]
x_m = 2.0
y_m = -0.5
z_m = 0.1
yaw_deg = 166

[vehicle]
camera = false
flow_scale_error = -0.1

[battery]
initial_charge = 0.4

[room]
front_x_m = 5

[camera]
frame_rate_hz = 25

[[faults]]
kind = "gust"
at_s = 10
duration_s = 2
vy_mps = 0.4

[[faults]]
kind = "link_drop"
at_s = 20
""",
        encoding="utf-8",
    )
    s = Scenario.from_file(path)
    assert s.name == "windy" and s.physics_rate_hz == 400.0
    assert (s.marker.dictionary, s.marker.id, s.marker.height_m) == ("DICT_4X4_50", 7, 0.4)
    assert (s.start.x_m, s.start.y_m, s.start.yaw_deg) == (2.0, -0.5, 166.0)
    assert s.vehicle.camera is False and s.vehicle.flow_scale_error == -0.1
    assert s.battery.initial_charge == 0.4 and s.room.front_x_m == 5.0
    assert [f.kind for f in s.faults] == ["gust", "link_drop"]
    assert s.faults[0].param("vy_mps") == 0.4 and s.faults[1].duration_s == math.inf
    assert s.camera.frame_rate_hz == 25
    assert s.source_dir == tmp_path
    world = World(s, seed=1)
    assert world.dt_s == pytest.approx(1 / 400)
    assert world.truth().z_m == pytest.approx(0.1)  # standing on its take-off platform
    assert world.vehicle.estimate.z_m == pytest.approx(0.01, abs=0.02)  # the ToF sees the platform


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("colour = 1", r"scenario\.colour: unknown key"),
        ("[start]\nx_m = 'a'", r"scenario\.start\.x_m: must be a number"),
        ("[start]\nheight = 1", r"scenario\.start\.height: unknown key"),
        ("[start]\nx_m = 9.0", r"scenario\.start\.x_m: must be inside the room"),
        ("[start]\nx_m = 0.02\ny_m = 0.0", r"scenario\.start\.x_m: .*marker stand"),
        ("[marker]\nid = 1.5", r"scenario\.marker\.id: must be an integer"),
        ("[marker]\nsize_m = 0", r"scenario\.marker\.size_m"),
        ("[marker]\nheight_m = 0.05", r"scenario\.marker\.height_m"),
        ("[marker]\ndictionary = 'NOPE'", r"scenario\.marker\.dictionary"),
        ("[vehicle]\nmax_tilt_deg = 80", r"scenario\.vehicle\.max_tilt_deg"),
        ("[vehicle]\nwings = 2", r"scenario\.vehicle\.wings: unknown key"),
        ("[battery]\ncapacity_mah = -1", r"scenario\.battery\.capacity_mah"),
        ("[battery]\ninitial_charge = 2", r"scenario\.battery\.initial_charge"),
        ("[room]\nback_x_m = 1", r"scenario\.room\.back_x_m"),
        ("[[faults]]\nkind = 'meteor'\nat_s = 1", r"scenario\.faults\.kind"),
        ("[[faults]]\nkind = 'gust'\nat_s = -1", r"scenario\.faults\.at_s"),
        ("faults = 3", r"scenario\.faults"),
        ("marker = 3", r"scenario\.marker: must be a table"),
        ("physics_rate_hz = 50", r"scenario\.physics_rate_hz"),
        ("[goal]\nmax_axis_std_m = 0", r"scenario\.goal\.max_axis_std_m"),
        ("[goal]\nmin_landed_fraction = 1.5", r"scenario\.goal\.min_landed_fraction"),
        ("[goal]\nwithin = 1", r"scenario\.goal\.within: unknown key"),
        ("[start", r"scenario: not valid TOML"),
    ],
)
def test_bad_scenarios_are_refused_by_name(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Scenario.from_text(text)


def test_every_fault_kind_is_documented_with_its_parameters() -> None:
    # The key tables are generated from the fields (tests/test_reference_docs.py checks them);
    # the faults table is prose.
    doc = DOC.read_text(encoding="utf-8")
    for kind, (_, params) in FAULT_KINDS.items():
        assert f"| `{kind}` |" in doc
        for name in params:
            assert f"`{name}`" in doc


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml")), ids=str
)
def test_the_shipped_scenarios_load(path: Path) -> None:
    scenario = Scenario.from_file(path)
    assert scenario.name and scenario.source_dir == path.parent


def test_the_realistic_scenario_switches_every_error_source_on() -> None:
    s = Scenario.from_file(Path(__file__).resolve().parents[2] / "scenarios" / "realistic.toml")
    assert s.marker.size_m != s.marker.nominal_size_m and s.marker.sag_mm > 0
    assert s.camera.mount_yaw_deg and s.camera.mount_roll_deg and s.camera.mount_pitch_deg
    assert s.camera.frame_timestamps == "receiver" and s.camera.blur_body_rates
    assert s.camera.calibration_error.focal_rel > 0 and s.camera.analog.interlace
    assert s.vehicle.flow_drift_m_per_min > 0 and s.vehicle.flow_scale_error != 0
    assert s.vehicle.ground_effect > 0
    assert s.wind.vy_mps and s.wind.turbulence_mps and any(f.kind == "gust" for f in s.faults)
    # and holds its landings to the goal for real air, not the still-air one
    assert (s.goal.min_within_5cm_fraction, s.goal.max_axis_std_m) == (0.95, 0.02)
    assert Scenario().goal.max_axis_std_m == 0.015


def test_a_scenario_names_a_built_in_calibration() -> None:
    """camera.calibration_file may name a built-in calibration: the whole-frame thesis lens
    is the camera's lens (and the mission's calibration), at the scenario's resolution."""
    s = Scenario.from_text('[camera]\ncalibration_file = "thesis_whole_frame"\n')
    cal = s.camera.calibration()
    assert cal.model == "rational" and cal.name == "thesis_whole_frame"
    assert cal.max_valid_radius() == math.inf
    half = Scenario.from_text(
        '[camera]\ncalibration_file = "thesis_whole_frame"\nresolution = [320, 240]\n'
    ).camera.calibration()
    assert half.model == "rational" and half.image_size == (320, 240)
    assert half.fx == pytest.approx(cal.fx / 2)
    with pytest.raises(ValueError, match="calibration_file"):
        Scenario.from_text('[camera]\ncalibration_file = "no_such_lens"\n')
