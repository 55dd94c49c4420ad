"""Land on a charging pad, recharge, fly again: `cfvision fly --cycles N`.

Drives a `MissionRunner` through N missions on one link. After each landing at the stand-off
it judges the landing against the pad (`recharge.pad_tolerance_m`): the blind stretch's aim
(the stand-off as vision last placed it relative to the marker) against the flow deck's
odometry at rest. Off the pad it lifts, re-aligns and lands again (a new mission from take-off,
at most `max_retries` times). On the pad it waits, motors off and the link kept, reading
pm.state and the battery, until the battery reaches the resume level, then flies again. A
pm.state that never says charging (no pad, a landing beside it) ends the flight with that
reason. While it waits the camera is not needed: a feed that can (the lockstep simulator's)
stops rendering frames meanwhile.
"""

from __future__ import annotations

import gc
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cfvision.link.base import Telemetry
from cfvision.mission.runner import (
    INTERRUPTED_BY_USER,
    MissionResult,
    MissionRunner,
    Status,
    transition_dicts,
)
from cfvision.mission.ticks import Outcome

# pm.state values (crazyflie-firmware src/hal/interface/pm.h, PMStates).
PM_CHARGING = 1
PM_CHARGED = 2
PM_NAMES = {0: "battery", 1: "charging", 2: "charged", 3: "lowPower", 4: "shutDown"}
# After the motors stop, the odometry is read this long later (the vehicle settles).
SETTLE_S = 1.0


def pm_state_name(value: float) -> str:
    if not math.isfinite(value):
        return "unknown"
    return PM_NAMES.get(int(value), f"{int(value)}")


@dataclass
class CycleRecord:
    """One landing of a cycled flight, for the flight JSON."""

    cycle: int
    attempt: int
    outcome: str
    reason: str
    landing_error_m: float = math.nan  # vision (aim) against odometry at rest
    on_pad: bool = False
    charge_s: float = math.nan
    battery_start_v: float = math.nan
    battery_end_v: float = math.nan
    pm_states: list[str] = field(default_factory=list)  # pm.state values seen while waiting
    sim: dict[str, Any] | None = None  # the simulator's ground truth of this landing

    def as_dict(self) -> dict[str, Any]:
        return {
            "cycle": self.cycle,
            "attempt": self.attempt,
            "retries": self.attempt - 1,
            "outcome": self.outcome,
            "reason": self.reason,
            "landing_error_m": self.landing_error_m,
            "on_pad": self.on_pad,
            "charge_s": self.charge_s,
            "battery_start_v": self.battery_start_v,
            "battery_end_v": self.battery_end_v,
            "pm_states": list(self.pm_states),
            "sim": self.sim,
        }


class RechargeLoop:
    """`run()` like `MissionRunner.run()`, for `cycles` missions with charging between.

    `stop_requested` returns a reason once the user asked to stop while the vehicle waits
    landed (in flight the runner's own Ctrl-C handling lands it); `judge` (a simulator's)
    gives the ground truth of each landing, for the record."""

    def __init__(
        self,
        runner: MissionRunner,
        cycles: int,
        *,
        stop_requested: Callable[[], str] | None = None,
        judge: Callable[[], dict[str, Any]] | None = None,
        on_wait: Callable[[bool], None] | None = None,
    ) -> None:
        if cycles < 1:
            raise ValueError(f"cycles: must be at least 1, got {cycles}")
        self.runner = runner
        self.cycles = cycles
        self.cfg = runner.cfg.recharge
        self.stop_requested = stop_requested or (lambda: "")
        self.judge = judge  # the simulator's truth of a landing, once settled
        self.on_wait = on_wait or (lambda waiting: None)  # told when a charge wait starts, ends
        self.records: list[CycleRecord] = []
        self._end: tuple[Outcome, str] | None = None
        self._transitions: list[dict[str, Any]] = []  # of the missions before the current one

    # --- the camera while waiting --------------------------------------------------------
    def _rendering(self, on: bool) -> None:
        set_rendering = getattr(self.runner.feed, "set_rendering", None)
        if callable(set_rendering):
            set_rendering(on)

    def _poll(self, period_s: float) -> None:
        """One wait step landed: `period_s` in the feed's wait (a camera that still delivers
        returns early; its frames are not needed). Not counted as loop time."""
        r = self.runner
        t0 = r.mission_time_s()
        t_end = t0 + period_s
        while True:
            left = t_end - r.mission_time_s()
            # within a nanosecond is there: a simulated clock may not be able to step by a
            # remainder that small (t + left == t in floating point), and would spin here
            if left <= 1e-9:
                break
            r.feed.wait(left)
        r.stats.idle_s += r.mission_time_s() - t0

    # --- the loop ----------------------------------------------------------------------
    def run(self) -> MissionResult:
        r = self.runner
        gc.collect()
        gc.freeze()
        try:
            if r.preflight():
                self._fly_cycles()
        finally:
            gc.unfreeze()
            self._rendering(True)
        result = r.finish()
        result.transitions = self._transitions + self._tagged(result.transitions)
        result.cycles = [rec.as_dict() for rec in self.records]
        if self._end is not None and result.outcome is not Outcome.CRASHED:
            result.outcome, result.reason = self._end
        return result

    def _tagged(self, transitions: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Transitions with the cycle and attempt they belong to."""
        r = self.runner
        attempt = self.records[-1].attempt if self.records else 1
        return [{**tr, "cycle": r.cycle, "attempt": attempt} for tr in transitions]

    def _next_mission(self, count: bool) -> None:
        self._transitions += self._tagged(transition_dicts(self.runner.mission))
        self._rendering(True)
        self.runner.new_cycle(count=count)

    def _fly_cycles(self) -> None:
        r = self.runner
        cycle, attempt = 1, 1
        while True:
            while r.tick():
                pass
            m = r.mission
            assert m.outcome is not None
            rec = CycleRecord(cycle, attempt, m.outcome.value, m.reason)
            self.records.append(rec)
            if m.outcome is not Outcome.LANDED:
                # the mission's own ending (an abort, a crash) ends the flight
                self._end = (m.outcome, f"cycle {cycle}: {m.reason}")
                return
            try:
                release = getattr(r.link, "release", None)
                if callable(release):
                    release()
                self._rendering(False)
                rec.landing_error_m = self._landing_error_m()
                if self.judge is not None:
                    rec.sim = self.judge()
                tol = self.cfg.pad_tolerance_m
                rec.on_pad = rec.landing_error_m <= tol
                if not rec.on_pad:
                    what = (
                        f"landing {100 * rec.landing_error_m:.1f} cm from the pad centre"
                        f" (tolerance {100 * tol:.1f} cm)"
                    )
                    if attempt > self.cfg.max_retries:
                        self._end = (
                            Outcome.ABORTED,
                            f"cycle {cycle}: {what} after {attempt - 1} retries",
                        )
                        return
                    attempt += 1
                    self._next_mission(count=False)
                    continue
                if cycle >= self.cycles:
                    self._end = (Outcome.LANDED, f"{self.cycles} cycles flown: {m.reason}")
                    return
                self.on_wait(True)
                stop = self._charge(rec)
            except KeyboardInterrupt as exc:
                stop = str(exc) or INTERRUPTED_BY_USER
            finally:
                self.on_wait(False)
                self._rendering(True)
            if stop:
                self._end = (Outcome.ABORTED, f"cycle {cycle}: {stop}")
                return
            cycle, attempt = cycle + 1, 1
            self._next_mission(count=True)

    def _landing_error_m(self) -> float:
        """The aim vision set for the stand-off against where the odometry rests."""
        r = self.runner
        t_end = r.mission_time_s() + SETTLE_S
        while r.mission_time_s() < t_end:
            self._poll(min(self.cfg.poll_period_s, SETTLE_S))
        tel = r.link.telemetry()
        ax, ay = r.mission.landing_aim_O
        if tel is None:
            return math.nan
        error = math.hypot(tel.x_m - ax, tel.y_m - ay)
        return error if math.isfinite(error) else math.inf

    def _charge(self, rec: CycleRecord) -> str:
        """Waits landed until the battery reaches the resume level; the reason to stop, or ""
        to fly again."""
        r, c = self.runner, self.cfg
        t0 = r.mission_time_s()
        battery: deque[float] = deque(maxlen=max(1, round(1.0 / c.poll_period_s)))
        saw_charging = False
        while True:
            stop = self.stop_requested()
            if stop:
                return f"{stop} while charging"
            self._poll(c.poll_period_s)
            t = r.mission_time_s() - t0
            tel = r.link.telemetry()
            health = r.link.health()
            state = math.nan if tel is None else tel.pm_state
            name = pm_state_name(state)
            if not rec.pm_states or rec.pm_states[-1] != name:
                rec.pm_states.append(name)
            if tel is not None and math.isfinite(tel.battery_v):
                battery.append(tel.battery_v)
                if math.isnan(rec.battery_start_v):
                    rec.battery_start_v = tel.battery_v
                rec.battery_end_v = tel.battery_v
            rec.charge_s = t
            r.log_row(
                {
                    "state": "charge",
                    "event": "",
                    "battery_v": math.nan if tel is None else tel.battery_v,
                    "pm_state": state,
                    "telemetry_age_s": health.telemetry_age_s,
                }
            )
            if r.on_status is not None and battery:
                mean_v = sum(battery) / len(battery)
                r.on_status(Status(r.mission_time_s(), "charge", math.nan, math.nan, mean_v))
            if not health.ok:
                return f"link lost while charging: {health.reason}"
            charging = state in (PM_CHARGING, PM_CHARGED)
            if charging:
                saw_charging = True
            elif saw_charging:
                return f"charging stopped: pm.state {name} after {t:.0f} s on the pad"
            elif t > c.charge_start_s:
                return (
                    f"not charging: pm.state {name} {c.charge_start_s:g} s after landing"
                    " (no charging pad under the vehicle?)"
                )
            if charging and self._level_reached(state, battery, tel):
                return ""
            if t > c.charge_timeout_s:
                return f"charge timeout: level not reached after {c.charge_timeout_s:g} s"

    def _level_reached(self, state: float, battery: deque[float], tel: Telemetry | None) -> bool:
        c = self.cfg
        if state == PM_CHARGED:
            return True
        if c.resume_percent > 0:
            return bool(tel is not None and tel.battery_level_percent >= c.resume_percent)
        return len(battery) == battery.maxlen and sum(battery) / len(battery) >= c.resume_v
