"""The recharge loop's endings on the fake clock (the kinematic vehicle of
test_mission_runner): it waits landed reading pm.state and the battery, and stops with a
clear reason when charging stops, times out or the user asks; the lockstep flights in
tests/flights/test_lockstep_recharge.py fly the whole cycle against the simulator."""

from __future__ import annotations

import math
import signal
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from cfvision.flightlog.writer import FlightLogWriter
from cfvision.flights.signals import FlightSignals
from cfvision.link.base import Telemetry
from cfvision.mission.config import ConfigError, MissionConfig, config_from_mapping, load_config
from cfvision.mission.recharge import SETTLE_S, RechargeLoop
from cfvision.mission.runner import MissionRunner
from cfvision.mission.states import Mission, Outcome, State
from tests.mission.test_mission_runner import Core, Detector, FakeClock, Feed, KinematicLink, Pose


class PoweredLink(KinematicLink):
    """Reports pm.state and pm.vbat from functions of the time since the first landing."""

    pm: Callable[[float], float]
    vbat: Callable[[float], float]
    level: Callable[[float], float]
    t_landed: float = math.nan
    released: int = 0

    def stop_motors(self) -> None:
        super().stop_motors()
        if math.isnan(self.t_landed):
            self.t_landed = self.clock.now_s()

    def release(self) -> None:
        self.released += 1

    def telemetry(self) -> Telemetry | None:
        tel = super().telemetry()
        if tel is None or math.isnan(self.t_landed):
            return tel
        t = self.clock.now_s() - self.t_landed
        return replace(
            tel, pm_state=self.pm(t), battery_v=self.vbat(t), battery_level_percent=self.level(t)
        )


def loop(
    tmp_path: Path,
    pm: Callable[[float], float],
    vbat: Callable[[float], float] = lambda t: 4.0,
    config: MissionConfig | None = None,
    stop_after_s: float = math.inf,
) -> tuple[RechargeLoop, PoweredLink]:
    cfg = config or load_config()
    clock = FakeClock()
    link = PoweredLink(clock)
    link.pose = Pose()
    link.pm, link.vbat = pm, vbat
    link.level = lambda t: math.nan
    feed = Feed(clock, link)
    core = Core(link, clock, cfg.approach.vision_standoff_m)
    runner = MissionRunner(
        cfg, link, feed, Detector(), core, clock, flight_log=FlightLogWriter(tmp_path)
    )

    def stop_requested() -> str:
        landed = link.t_landed
        return "interrupted by the user (Ctrl-C)" if clock.t - landed > stop_after_s else ""

    return RechargeLoop(runner, 2, stop_requested=stop_requested), link


def test_charging_that_stops_ends_with_the_reason(tmp_path: Path) -> None:
    rl, link = loop(tmp_path, pm=lambda t: 1.0 if t < 20.0 else 0.0)
    result = rl.run()
    assert result.outcome is Outcome.ABORTED
    assert "charging stopped: pm.state battery" in result.reason, result.reason
    assert result.cycles[0]["pm_states"] == ["charging", "battery"]
    # the wait begins once the vehicle has settled, SETTLE_S after the motors stopped
    assert 20.0 - SETTLE_S - 1e-6 <= result.cycles[0]["charge_s"] < 21.0 - SETTLE_S
    assert link.released == 1  # control handed back to the high-level commander


def test_a_charge_that_never_reaches_the_level_times_out(tmp_path: Path) -> None:
    cfg = load_config().replace("recharge", charge_timeout_s=60.0)
    rl, _ = loop(tmp_path, pm=lambda t: 1.0, vbat=lambda t: 3.9, config=cfg)
    result = rl.run()
    assert result.outcome is Outcome.ABORTED
    assert "charge timeout" in result.reason, result.reason
    assert result.cycles[0]["charge_s"] == pytest.approx(60.0, abs=1.0)
    assert result.cycles[0]["pm_states"] == ["charging"]


def test_ctrl_c_while_charging_stops_there(tmp_path: Path) -> None:
    rl, link = loop(tmp_path, pm=lambda t: 1.0, vbat=lambda t: 3.9, stop_after_s=10.0)
    result = rl.run()
    assert result.outcome is Outcome.ABORTED
    assert result.reason.endswith("interrupted by the user (Ctrl-C) while charging")
    assert [n for n in link.names() if n == "take_off"] == ["take_off"]  # never again


def test_the_level_reached_takes_off_again(tmp_path: Path) -> None:
    """pm.vbat rising past resume_v (averaged): the second cycle takes off; pm.state
    `charged` would do too."""
    rl, link = loop(tmp_path, pm=lambda t: 1.0, vbat=lambda t: 3.9 + 0.01 * t)
    result = rl.run()
    first = result.cycles[0]
    # 4.1 V at 20 s after the stop; the one-second average a little later
    assert 20.0 - SETTLE_S - 1e-6 <= first["charge_s"] <= 22.0 - SETTLE_S
    assert link.names().count("take_off") == 2
    assert [tr["cycle"] for tr in result.transitions if tr["to"] == "takeoff"] == [1, 2]


def test_cycles_must_be_positive(tmp_path: Path) -> None:
    rl, _ = loop(tmp_path, pm=lambda t: 1.0)
    with pytest.raises(ValueError, match="cycles"):
        RechargeLoop(rl.runner, 0)


def test_bad_recharge_keys_are_refused_by_name() -> None:
    with pytest.raises(ConfigError, match=r"recharge\.resume_v: 5\.0 is out of range"):
        config_from_mapping({"recharge": {"resume_v": 5.0}})
    with pytest.raises(ConfigError, match=r"recharge\.max_retries: expected an integer"):
        config_from_mapping({"recharge": {"max_retries": 1.5}})
    with pytest.raises(ConfigError, match=r"recharge\.pad_tol: unknown key"):
        config_from_mapping({"recharge": {"pad_tol": 0.1}})


def test_a_signal_while_waiting_on_the_pad_ends_the_wait() -> None:
    """`cfvision fly --cycles` (FlightSignals): landed and waiting, a Ctrl-C is noted and
    says what it does; the loop's stop_requested then ends the wait."""
    notices: list[str] = []
    signals = FlightSignals(notices.append)
    mission = Mission(load_config())
    mission.state = State.DONE  # the cycle's mission is over while it charges
    signals.mission = mission
    signals.waiting = True
    signals._handle(signal.SIGINT, None)  # never raises while waiting
    signals.deliver()
    assert signals.received == ["SIGINT"]
    assert notices == ["Ctrl-C: ending the recharge wait (landed, motors off)"]


def test_resume_percent_waits_for_the_battery_level(tmp_path: Path) -> None:
    """With resume_percent the level is pm.batteryLevel's (the voltage stays below resume_v)."""
    cfg = load_config().replace("recharge", resume_percent=70)
    rl, link = loop(tmp_path, pm=lambda t: 1.0, vbat=lambda t: 3.9, config=cfg)
    link.level = lambda t: 60.0 if t < 30.0 else 70.0
    result = rl.run()
    assert 30.0 - SETTLE_S - 1e-6 <= result.cycles[0]["charge_s"] <= 31.0 - SETTLE_S
    assert link.names().count("take_off") == 2
