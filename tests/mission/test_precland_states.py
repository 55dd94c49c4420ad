"""The precision-landing states on synthetic ticks (no simulator): the search climbs to the
search height at the climb speed and hovers, or turns at the configured rate; the converge
waits within the acceptance radius; the descent holds its height outside it; the fallback
lands after the search timeout."""

from __future__ import annotations

import math

import pytest

from cfvision.link.base import Telemetry
from cfvision.mission.config import MissionConfig, load_config
from cfvision.mission.states import Mission
from cfvision.mission.ticks import (
    Command,
    CommandKind,
    Estimate,
    FrameEvent,
    Outcome,
    State,
    TickInputs,
)

DT = 1.0 / 30.0


class Run:
    """A mission fed a vehicle that follows its height setpoint exactly, with or without a
    view of the marker at a given offset."""

    def __init__(self, config: MissionConfig) -> None:
        self.mission = Mission(config)
        self.t = 0.0
        self.z = 0.0
        self.offset = (0.0, 0.0)  # forward, lateral over the marker
        self.visible = False
        self.mission.start(self.t)
        self.last = Command(CommandKind.NOTHING)

    def tick(self) -> Command:
        self.t += DT
        fwd, lat = self.offset
        est = Estimate(0.0, lat, fwd, self.z) if self.visible else None
        inp = TickInputs(
            self.t,
            FrameEvent.NEW,
            detected=self.visible,
            accepted=self.visible,
            estimate=est,
            telemetry=Telemetry(self.t, battery_v=4.0, roll_rad=0.0, pitch_rad=0.0,
                                yaw_rad=0.0, x_m=0.0, y_m=0.0, z_m=self.z),
        )  # fmt: skip
        cmd = self.mission.step(inp)
        if cmd.kind is CommandKind.TAKEOFF:
            self.z = cmd.z_m  # as if the take-off had already arrived
        elif cmd.kind is CommandKind.HOVER:
            self.z = cmd.z_m
        self.last = cmd
        return cmd

    def until(self, state: State, max_s: float = 60.0) -> None:
        t_end = self.t + max_s
        while self.mission.state is not state and self.t < t_end:
            self.tick()
        assert self.mission.state is state, self.mission.transitions


def config(**precland: object) -> MissionConfig:
    return load_config().replace("precland", mode="floor", **precland)


def test_search_climbs_at_the_climb_speed_and_hovers() -> None:
    run = Run(config())
    run.until(State.SEARCH)
    z0, t0 = run.z, run.t
    for _ in range(30):
        cmd = run.tick()
        assert cmd.kind is CommandKind.HOVER and cmd.yaw_rate_rad_s == 0.0
        assert cmd.vx_body_mps == 0.0 and cmd.vy_body_mps == 0.0
    p = run.mission.cfg.precland
    assert (run.z - z0) / (run.t - t0) == pytest.approx(p.climb_speed_mps, rel=0.05)
    run.until(State.LAND, max_s=p.search_timeout_s + 1.0)  # never seen: the fallback
    assert run.z == pytest.approx(p.search_height_m)


def test_search_may_turn_and_times_out_into_the_abort() -> None:
    run = Run(config(search_yaw_rate_deg_s=15.0, search_timeout_s=2.0, fallback="abort"))
    run.until(State.SEARCH)
    assert run.tick().yaw_rate_rad_s == pytest.approx(math.radians(15.0))
    run.until(State.DONE, max_s=10.0)
    assert run.mission.outcome is Outcome.ABORTED
    assert run.mission.reason.startswith("precision landing aborted: marker 24 not found")


def test_converge_waits_inside_the_radius_and_the_descent_holds_outside_it() -> None:
    run = Run(config())
    run.until(State.SEARCH)
    run.offset = (0.2, 0.0)  # far outside the acceptance radius
    run.visible = True
    run.until(State.CONVERGE, max_s=2.0)
    for _ in range(90):  # 3 s outside the radius: no descent
        run.tick()
    assert run.mission.state is State.CONVERGE
    run.offset = (0.01, 0.0)
    run.until(State.DESCEND, max_s=3.0)
    z0 = run.z
    for _ in range(30):
        run.tick()
    assert run.z < z0 - 0.05  # descending within the radius
    run.offset = (0.15, 0.0)
    z1 = run.z
    for _ in range(30):
        run.tick()
    assert run.z == pytest.approx(z1)  # held outside it
    run.offset = (0.0, 0.0)
    run.until(State.LAND, max_s=20.0)
    assert run.z <= run.mission.cfg.precland.final_height_m + 0.01
