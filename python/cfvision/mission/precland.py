"""Precision landing on a marker lying on the floor, seen by a downward camera: the states that
replace the forward mission's search and approach when `[precland] mode = "floor"`.

After PX4's precision landing (navigator/precland.cpp; its PLD_* parameters): SEARCH climbs to
the search height and holds it (hovering, or turning slowly) until the marker is seen, or
falls back after the search timeout; CONVERGE flies over the marker centre at that height;
DESCEND goes down while the horizontal offset stays within the acceptance radius (outside it
the height is held while the servo brings it back); below the final height the firmware's
landing takes it straight down. A marker lost while converging or descending climbs back to
SEARCH, up to `max_retries` times; then the fallback: land in place, or abort.

The horizontal servo is the per-frame core's (its marker_geometry is "floor": the forward and
lateral loops drive the offset over the marker to zero, the yaw loop the relative yaw); the
height is a ramped setpoint of the flow deck's height hold. The exits that apply in every
flying state (battery, link, frames, the allowed volume) are the mission's, unchanged.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from cfvision.mission.handlers import StateHandler
from cfvision.mission.ticks import Command, CommandKind, FrameEvent, State, TickInputs

if TYPE_CHECKING:
    from cfvision.mission.states import Mission

# A tick longer than this (a stalled loop) moves the height setpoint no further than this.
_MAX_RAMP_STEP_S = 0.2


def precland_handlers(enabled: bool) -> dict[State, StateHandler]:
    """The handlers of the precision landing, by state: CONVERGE and DESCEND always (the
    table has every state), and with `enabled` its SEARCH in place of the yaw sweep."""
    search = _PrecSearch()
    table: dict[State, StateHandler] = {
        State.CONVERGE: _Converge(search),
        State.DESCEND: _Descend(search),
    }
    if enabled:
        table[State.SEARCH] = search
    return table


class _PrecState(StateHandler):
    """What the precision-landing states share: a height setpoint ramped from the height at
    entry, and the last servo command (repeated on ticks without a frame)."""

    z_cmd_m: float  # the height setpoint (NaN: not yet set, taken from telemetry)
    t_prev_s: float  # the tick that last moved it
    last_cmd: tuple[float, float, float]  # body vx, vy (m/s) and yaw rate (rad/s)
    t_last_cmd_s: float

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.z_cmd_m = math.nan
        self.t_prev_s = math.nan
        self.last_cmd = (0.0, 0.0, 0.0)
        self.t_last_cmd_s = -math.inf

    # --- the height setpoint -----------------------------------------------------------
    def ramp(self, m: Mission, inp: TickInputs, target_m: float, speed_mps: float) -> float:
        """The height setpoint moved toward `target_m` (NaN: hold) at `speed_mps` since the
        last tick; it starts from the height the telemetry reports."""
        if math.isnan(self.z_cmd_m):
            tel = inp.telemetry
            z = tel.z_m if tel is not None and math.isfinite(tel.z_m) else math.nan
            self.z_cmd_m = z if math.isfinite(z) else m.cfg.flight.hover_height_m
            self.t_prev_s = inp.t_s
        if math.isnan(target_m):
            target_m = self.z_cmd_m
        dt = min(max(inp.t_s - self.t_prev_s, 0.0), _MAX_RAMP_STEP_S)
        self.t_prev_s = inp.t_s
        step = speed_mps * dt
        self.z_cmd_m += max(-step, min(step, target_m - self.z_cmd_m))
        return self.z_cmd_m

    # --- the horizontal servo ----------------------------------------------------------
    def servo(self, m: Mission, inp: TickInputs, z_m: float) -> Command:
        """The core's command on a new frame; on a frame-less tick the last one for a short
        while (a late frame is not a lost marker), then a hover."""
        est = inp.estimate
        m._forward_enabled = True  # the floor geometry's forward loop is the offset's x
        if inp.frame is FrameEvent.NEW and est is not None:
            self.last_cmd = (est.cmd_vx_body_mps, est.cmd_vy_body_mps, est.cmd_yaw_rate_rad_s)
            self.t_last_cmd_s = inp.t_s
        elif inp.t_s - self.t_last_cmd_s > 2.0 * m.cfg.flight.setpoint_period_s:
            self.last_cmd = (0.0, 0.0, 0.0)
        vx, vy, yaw_rate = self.last_cmd
        return Command(CommandKind.HOVER, vx, vy, yaw_rate, z_m)

    def hover(self, z_m: float, yaw_rate_rad_s: float = 0.0) -> Command:
        self.last_cmd = (0.0, 0.0, 0.0)
        return Command(CommandKind.HOVER, 0.0, 0.0, yaw_rate_rad_s, z_m)

    # --- losing the marker, the fallback -----------------------------------------------
    def lost(self, m: Mission, inp: TickInputs) -> bool:
        p = m.cfg.precland
        return (
            inp.estimate is None
            or inp.filter_lost
            or inp.t_s - m._t_last_accepted > p.lost_timeout_s
        )

    def offset_m(self, inp: TickInputs) -> float:
        est = inp.estimate
        return math.inf if est is None else math.hypot(est.forward_m, est.lateral_m)

    def within(self, m: Mission, inp: TickInputs) -> bool:
        """The offset within the acceptance radius at the estimated height."""
        est = inp.estimate
        if est is None:
            return False
        return self.offset_m(inp) <= m.cfg.precland.acceptance_at(est.up_m)


def fallback(m: Mission, inp: TickInputs, why: str) -> Command:
    """Land in place: as a landing ('land', as PX4 lands when it cannot find the target) or
    as an abort ('abort')."""
    if m.cfg.precland.fallback == "land":
        return m._land_now(f"precision landing fallback: {why}; landed in place", inp, True)
    return m._land_now(f"precision landing aborted: {why}; landing in place", inp)


class _PrecSearch(_PrecState):
    """Climb to the search height and hold it (hovering, or turning) until the marker is
    confirmed; the fallback after the search timeout from entry. It counts the retries: a
    search after take-off starts them afresh, one after a lost marker does not."""

    confirm: int
    retries: int  # searches again after the marker was lost

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.confirm = 0
        if prev in (State.PREFLIGHT, State.TAKEOFF):
            self.retries = 0

    def observe(self, inp: TickInputs) -> None:
        if inp.frame is FrameEvent.NEW:
            self.confirm = self.confirm + 1 if inp.detected else 0

    def step(self, m: Mission, inp: TickInputs) -> Command:
        c = m.cfg
        p = c.precland
        z = self.ramp(m, inp, p.search_height_m, p.climb_speed_mps)
        if self.confirm >= c.search.confirm_frames and inp.estimate is not None and inp.accepted:
            m._go(State.CONVERGE, inp.t_s, f"marker {c.marker.id} found below")
            return m._step_state(inp)
        if inp.t_s - self.t_entered_s > p.search_timeout_s:
            return fallback(
                m, inp, f"marker {c.marker.id} not found within {p.search_timeout_s:g} s"
            )
        return self.hover(z, p.search_yaw_rate_rad_s)


class _OverMarker(_PrecState):
    """CONVERGE and DESCEND: servo over the marker; a lost marker retries the search."""

    def __init__(self, search: _PrecSearch) -> None:
        self.search = search
        super().__init__()

    def retry(self, m: Mission, inp: TickInputs, where: str) -> Command:
        """The marker lost while `where`: climb back and search, or the fallback."""
        p = m.cfg.precland
        search = self.search
        if search.retries >= p.max_retries:
            return fallback(m, inp, f"marker lost while {where}, {p.max_retries} retries used")
        search.retries += 1
        m._go(
            State.SEARCH,
            inp.t_s,
            f"marker lost while {where}: climbing back to search (retry {search.retries} of"
            f" {p.max_retries})",
        )
        return m._step_state(inp)


class _Converge(_OverMarker):
    """Over the marker centre at the height reached; within the acceptance radius for the
    converge time, descend."""

    t_within_s: float  # since when within the acceptance radius (NaN: not)

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.t_within_s = math.nan

    def step(self, m: Mission, inp: TickInputs) -> Command:
        p = m.cfg.precland
        t = inp.t_s
        if self.lost(m, inp):
            return self.retry(m, inp, "converging")
        if t - self.t_entered_s > p.converge_timeout_s:
            return fallback(m, inp, f"not over the marker within {p.converge_timeout_s:g} s")
        z = self.ramp(m, inp, math.nan, p.climb_speed_mps)  # hold the height
        r = self.offset_m(inp)
        if self.within(m, inp):
            if math.isnan(self.t_within_s):
                self.t_within_s = t
            if t - self.t_within_s >= p.converge_time_s:
                m._go(State.DESCEND, t, f"over the marker ({100 * r:.1f} cm): descending")
                return m._step_state(inp)
        else:
            self.t_within_s = math.nan
        return self.servo(m, inp, z)


class _Descend(_OverMarker):
    """Down at the descent speed while within the acceptance radius (the height held outside
    it); at the final height, the firmware's landing."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        p = m.cfg.precland
        est = inp.estimate
        tel = inp.telemetry
        height = tel.z_m if tel is not None and math.isfinite(tel.z_m) else math.nan
        if not math.isfinite(height) and est is not None:
            height = est.up_m
        r = self.offset_m(inp)
        # At the final height the landing goes on even without the marker (PLD_FAPPR_ALT).
        if height <= p.final_height_m or self.z_cmd_m <= p.final_height_m:
            where = "" if math.isinf(r) else f" (offset {100 * r:.1f} cm)"
            return m._land_now(f"over the marker at {height:.2f} m{where}: landing", inp, True)
        if self.lost(m, inp):
            return self.retry(m, inp, "descending")
        target = 0.0 if self.within(m, inp) else math.nan
        z = self.ramp(m, inp, target, p.descent_speed_mps)
        return self.servo(m, inp, z)
