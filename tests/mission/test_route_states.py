"""A route's legs through the state machine, with the synthetic world of
test_mission_states: each waypoint reached, held for its hold time at its height, then a
search for the next marker; the last leg lands as a mission without a route does."""

from __future__ import annotations

import math

from cfvision.mission.config import load_config
from cfvision.mission.route import Leg
from cfvision.mission.states import CommandKind, Estimate, Mission, Outcome, State
from tests.mission.test_mission_states import Run, World


class LegWorld(World):
    """The synthetic core servos to the current leg's stand-off."""

    leg_standoff_m = math.nan

    def estimate(self, forward_enabled: bool, standoff_m: float) -> Estimate:
        return super().estimate(forward_enabled, self.leg_standoff_m)


class RouteRun(Run):
    """The world's pose is relative to the leg's marker: on a switch it jumps to where the
    next marker is seen from (as the re-targeted core's estimate does)."""

    def tick(self) -> None:
        m, w = self.mission, self.world
        assert isinstance(w, LegWorld)
        w.leg_standoff_m = m.servo_standoff_m
        leg = m.leg
        super().tick()
        if m.leg != leg:
            w.forward_m, w.lateral_m, w.yaw_rel_rad = 0.9, -0.2, math.radians(-15.0)


LEGS = (
    Leg(0, 7, 0.5, 0.0, 0.45, 1.0, False),
    Leg(1, 12, 0.6, 0.0, 0.35, 0.5, False),
    Leg(2, 24, load_config().approach.vision_standoff_m, 0.0, 0.3, 0.0, True),
)


def test_each_waypoint_is_reached_held_and_left_then_the_route_lands() -> None:
    m = Mission(load_config(), LEGS)
    m.start(0.0)
    run = RouteRun(m, LegWorld())
    heights: dict[int, set[float]] = {0: set(), 1: set(), 2: set()}
    end = 300.0
    while not m.finished and run.t < end:
        run.tick()
        if m.state in (State.APPROACH, State.ALIGN, State.LOCK):
            heights[m.leg].add(m._hover().z_m)
    assert m.outcome is Outcome.LANDED, m.reason
    assert [r["marker"] for r in m.route_log] == [7, 12]
    for r, leg in zip(m.route_log, LEGS, strict=False):
        assert abs(float(r["est_forward_m"]) - leg.servo_standoff_m) <= 0.02
    # held for the hold time, then on to the next marker by a search
    switches = [tr for tr in m.transitions if tr.to_state is State.SEARCH][1:]
    assert [tr.reason for tr in switches] == [
        "waypoint 1 held: on to marker 12",
        "waypoint 2 held: on to marker 24",
    ]
    for r, tr, leg in zip(m.route_log, switches, LEGS, strict=False):
        assert tr.t_s - float(r["t_s"]) >= leg.hold_s - 1e-9
    # each leg at its own height; only the last leg has a blind stretch and a landing
    assert heights == {0: {0.45}, 1: {0.35}, 2: {0.3}}
    assert [tr.to_state for tr in m.transitions].count(State.FINAL) == 1
    assert run.kinds()[-2:] == [CommandKind.LAND, CommandKind.STOP]


def test_without_legs_the_mission_is_the_one_target_of_the_config() -> None:
    m = Mission(load_config())
    assert m.current_leg is None and not m.at_waypoint_leg
    assert m.target_id == m.cfg.marker.id
    assert m.servo_standoff_m == m.cfg.approach.vision_standoff_m
    assert m._hover().z_m == m.cfg.flight.hover_height_m
