"""A moving marker stand: the scenario's [[marker.path]], checked by key, and one displacement
that the camera, the stand's collision slab and the graded landing spot all share."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.flights.simulated import sim_camera_for
from cfvision.sim.faults import Fault
from cfvision.sim.physics.geometry import STAND_NAME
from cfvision.sim.stand import STILL, MarkerPath, StandOffset
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import World
from tests.helpers.physics_probe import hit_at

DRIFT_TURN_STOP = """
[[marker.path]]
duration_s = 4.0
vy_mps = 0.05
[[marker.path]]
duration_s = 2.0
yaw_rate_deg_s = 5.0
[[marker.path]]
duration_s = 1.0
"""


def test_no_path_is_a_still_stand() -> None:
    s = Scenario()
    assert s.marker.path == MarkerPath()
    world = World(s)
    world.run_for(0.5)
    assert world.stand_offset(0.3) is STILL
    # the vehicle's geometry is the scenario's own: the stand never moved
    assert world.vehicle.geometry == s.geometry()


def test_the_path_integrates_its_segments() -> None:
    path = Scenario.from_text(DRIFT_TURN_STOP).marker.path
    assert path.end_s == pytest.approx(7.0)
    assert path.offset_at(2.0) == StandOffset(0.0, pytest.approx(0.1), 0.0, 0.0)
    at5 = path.offset_at(5.0)
    assert (at5.dy_m, at5.dyaw_deg) == (pytest.approx(0.2), pytest.approx(5.0))
    # after the last segment the stand stays where it ended
    assert path.offset_at(100.0) == path.offset_at(7.0)
    assert path.offset_at(100.0).dyaw_deg == pytest.approx(10.0)
    assert path.velocity_at(1.0) == (0.0, 0.05, 0.0)
    assert path.velocity_at(4.5) == (0.0, 0.0, 5.0)
    assert path.velocity_at(6.5) == path.velocity_at(8.0) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[marker.path]]\nvy_mps = 0.1\n", "scenario.marker.path[0].duration_s: every segment"),
        ("[[marker.path]]\nduration_s = 1\nvz_mps = 1\n", "path[0].vz_mps: unknown"),
        ('[[marker.path]]\nduration_s = 1\nvx_mps = "a"\n', "scenario.marker.path[0].vx_mps:"),
        ("[[marker.path]]\nduration_s = 0\n", "scenario.marker.path[0].duration_s: 0.0 is out"),
        ("[[marker.path]]\nduration_s = 1\nvy_mps = 3\n", "scenario.marker.path[0].vy_mps: 3.0"),
        ("[[marker.path]]\nduration_s = 1\n[[marker.path]]\nduration_s = 10\nvy_mps = 1\n",
         "scenario.marker.path[1]: takes the stand out of the room"),
        ("[marker]\npath = 3\n", "scenario.marker.path: must be an array of tables"),
    ],
)  # fmt: skip
def test_bad_segments_are_refused_by_key(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Scenario.from_text(text)


def test_the_stand_moves_for_the_camera_the_physics_and_the_grade() -> None:
    s = Scenario.from_text(DRIFT_TURN_STOP)
    world = World(s)
    world.run_for(3.0)
    offset = world.stand_offset(3.0)
    assert offset.dy_m == pytest.approx(0.15)
    # the slab went with it: the physics hits a point inside its new place (where nothing
    # was before the move), and not in the unmoved stand
    board = s.marker.board_half_m
    inside = (-0.02, 0.15 + board - 0.01, 0.2)
    assert hit_at(world.vehicle.geometry, inside) == f"hit the {STAND_NAME}"
    assert hit_at(s.geometry(), inside) == ""
    # the camera is told the same displacement
    camera = sim_camera_for(world, s, 0)
    assert camera.stand_source is not None and camera.stand_source(3.0) == offset
    # the landing spot 0.15 m in front of the face moves with the stand (before a touchdown:
    # where it is now)
    x, y = world.landing_spot(0.15, 0.0)
    assert (x, y) == (pytest.approx(0.15), pytest.approx(0.15))


def test_a_turned_stand_turns_the_spot_and_the_slab() -> None:
    world = World(Scenario.from_text("[[marker.path]]\nduration_s = 2.0\nyaw_rate_deg_s = 45\n"))
    world.run_for(2.5)
    x, y = world.landing_spot(0.2, 0.0)
    assert (x, y) == (pytest.approx(0.2 * math.cos(math.pi / 2)), pytest.approx(0.2))
    turned = world.vehicle.geometry
    # turned by 90 degrees, the slab's face now looks along +y: behind it is -y
    assert hit_at(turned, (0.0, -0.02, 0.3)) == f"hit the {STAND_NAME}"
    # and where its edge was, just behind the face, is clear now
    assert hit_at(world.scenario.geometry(), (-0.02, 0.14, 0.3)) == f"hit the {STAND_NAME}"
    assert hit_at(turned, (-0.02, 0.14, 0.3)) == ""


def test_the_fault_adds_to_the_path() -> None:
    s = Scenario.from_text("[[marker.path]]\nduration_s = 1.0\nvx_mps = -0.1\n")
    world = World(s)
    world.faults.add(Fault("marker_moved", at_s=2.0, params={"dy_m": 0.2, "dyaw_deg": 3.0}))
    assert world.stand_offset(1.5) == StandOffset(pytest.approx(-0.1), 0.0, 0.0, 0.0)
    moved = world.stand_offset(2.5)
    assert (moved.dx_m, moved.dy_m, moved.dyaw_deg) == (
        pytest.approx(-0.1),
        pytest.approx(0.2),
        pytest.approx(3.0),
    )
    # to_home undoes to_world
    p = moved.to_world(0.3, -0.1)
    back = moved.to_home(p[0], p[1], 0.5)
    np.testing.assert_allclose(back, (0.3, -0.1, 0.5), atol=1e-12)
