"""The mission's state machine (thesis Fig. 4.6, extended; docs ARCHITECTURE "Mission").

takeoff -> search (slow yaw sweep, bounded) -> align -> lock (within tolerance for the lock
time) -> approach (servo yaw and lateral while closing to the stand-off; forward only while
yaw and lateral errors are small) -> land -> done. After the marker is found, losing it holds
position, then searches again, then lands after a timeout. Every other exit (low battery, link
lost, stale or corrupt frames, leaving the allowed volume, the user's Ctrl-C, an exception)
lands, or stops the motors where landing is impossible, and records why.

The machine is a table: one handler per state (`Mission.handlers`), each with an entry action
that starts the timers the state owns, and one check of the exits that apply in every flying
state before the dispatch (as PX4's navigator/precland.cpp does it). It is pure: `step` maps
one tick's inputs (time, the filtered estimate and the core's velocity command, frame and link
status, telemetry) to one `Command`. It never touches the link, the camera or a clock, so tests
drive it with synthetic inputs and both the real-time runner and a lockstep simulator reuse it
unchanged. Its units are SI (metres, seconds, radians): degrees exist only where people read
them (the config file's `_deg` keys, through their `_rad` properties; the reasons' text) and
at the link, which speaks the firmware's degrees.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from cfvision.frames import (
    body_velocity_from_marker_velocity,
    wrap_angle,
    yaw_in_marker_from_relative,
)
from cfvision.link.base import LinkHealth, Telemetry
from cfvision.mission.config import MissionConfig


class State(enum.Enum):
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    SEARCH = "search"
    ALIGN = "align"
    LOCK = "lock"
    APPROACH = "approach"
    FINAL = "final"  # the blind stretch to the stand-off on the flow deck's odometry
    HOLD = "hold"  # marker lost: hold position
    RESEARCH = "research"  # marker lost: search again
    LAND = "land"
    DONE = "done"


FLYING = frozenset(
    {State.TAKEOFF, State.SEARCH, State.ALIGN, State.LOCK, State.APPROACH, State.FINAL,
     State.HOLD, State.RESEARCH}
)  # fmt: skip
SERVOING = frozenset({State.ALIGN, State.LOCK, State.APPROACH})


class Outcome(enum.Enum):
    LANDED = "landed"  # landed at the target after a completed approach
    ABORTED = "aborted"  # ended early, landed or motors stopped
    CRASHED = "crashed"  # tumbled, or the simulator says it crashed


class FrameEvent(enum.Enum):
    NEW = "new"  # a good new frame was processed this tick
    NONE = "none"  # no new frame (a setpoint-only tick)
    CORRUPT = "corrupt"  # a new frame that could not be used
    FROZEN = "frozen"  # a new frame identical to the previous one


@dataclass(frozen=True)
class Estimate:
    """The filtered relative pose (docs/frames.md) at the tick's send time, and the core's
    command for it (body frame)."""

    yaw_rel_rad: float
    lateral_m: float
    forward_m: float
    up_m: float
    yaw_rate_rad_s: float = 0.0
    lateral_mps: float = 0.0
    forward_mps: float = 0.0
    cmd_vx_body_mps: float = 0.0
    cmd_vy_body_mps: float = 0.0
    cmd_yaw_rate_rad_s: float = 0.0


HEALTHY = LinkHealth(True)


@dataclass(frozen=True)
class TickInputs:
    t_s: float
    frame: FrameEvent
    detected: bool = False  # the target marker was seen in this tick's frame
    accepted: bool = False  # and the filter accepted the measurement
    estimate: Estimate | None = None  # None until the filter has been initialised
    filter_lost: bool = False  # the filter's own verdict (too many predictions)
    frame_problem: str = ""  # why a CORRUPT/FROZEN frame was refused
    telemetry: Telemetry | None = None
    health: LinkHealth = HEALTHY


class CommandKind(enum.Enum):
    NOTHING = "nothing"  # the high-level commander is flying a trajectory: send nothing
    TAKEOFF = "takeoff"
    HOVER = "hover"
    LAND = "land"
    STOP = "stop"


@dataclass(frozen=True)
class Command:
    kind: CommandKind
    vx_body_mps: float = 0.0
    vy_body_mps: float = 0.0
    yaw_rate_rad_s: float = 0.0
    z_m: float = 0.0
    duration_s: float = 0.0


NOTHING = Command(CommandKind.NOTHING)


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: State
    to_state: State
    reason: str


def _without_forward(
    vx_body_mps: float, vy_body_mps: float, yaw_rel_rad: float
) -> tuple[float, float]:
    """A body-frame velocity with its component along the marker's x axis removed."""
    yaw = yaw_in_marker_from_relative(yaw_rel_rad)
    c, s = math.cos(yaw), math.sin(yaw)
    vy_M = s * vx_body_mps + c * vy_body_mps  # v_M = Rz(yaw) v_B, keep only y
    return body_velocity_from_marker_velocity(0.0, vy_M, yaw_rel_rad)


def turn_to_marker_rad(est: Estimate) -> float:
    """The yaw turn that points the body x axis (the camera) at the marker centre.

    The body sits at (forward_m, lateral_m) in M and the marker centre at M's origin, so the
    heading toward it is atan2(-lateral, -forward) = atan2(lateral, forward) + pi (mod 2 pi);
    the body heading is yaw_rel + pi (docs/frames.md). A positive yaw rate increases yaw_rel,
    so a positive result means "turn counter-clockwise"."""
    return wrap_angle(math.atan2(est.lateral_m, est.forward_m) - est.yaw_rel_rad)


# The blind stretch turns at the full sweep rate while its yaw error exceeds this, and in
# proportion to the error inside it.
_FINAL_FULL_RATE_YAW_RAD = math.radians(10.0)


def _has_odometry(tel: Telemetry) -> bool:
    return all(math.isfinite(v) for v in (tel.x_m, tel.y_m, tel.yaw_rad))


def _final_aim(standoff_m: float, est: Estimate, tel: Telemetry) -> tuple[float, float, float]:
    """The blind stretch's target on the flow deck's odometry: (x_m, y_m) of the stand-off and
    the odometry yaw (rad) at which the relative yaw is zero."""
    # remaining displacement in M, into the body frame, into the odometry frame
    dx_M = standoff_m - est.forward_m
    dy_M = -est.lateral_m
    dx_B, dy_B = body_velocity_from_marker_velocity(dx_M, dy_M, est.yaw_rel_rad)
    yaw_O = tel.yaw_rad
    c, s = math.cos(yaw_O), math.sin(yaw_O)
    return (tel.x_m + c * dx_B - s * dy_B, tel.y_m + s * dx_B + c * dy_B, yaw_O - est.yaw_rel_rad)


# --- the states ------------------------------------------------------------------------------
class StateHandler:
    """One state of the machine. `enter` runs on every entry into the state and starts the
    timers the state owns (a fresh handler is as if entered at an unknown time, NaN);
    `observe` sees every tick's inputs while the state is current, before the exits that
    apply in every flying state; `step` maps the tick to the state's command."""

    t_entered_s: float

    def __init__(self) -> None:
        self.enter(math.nan, State.PREFLIGHT)

    def enter(self, t_s: float, prev: State) -> None:
        self.t_entered_s = t_s

    def observe(self, inp: TickInputs) -> None:
        return None

    def step(self, m: Mission, inp: TickInputs) -> Command:
        raise NotImplementedError


class _Idle(StateHandler):
    """PREFLIGHT (the runner checks the vehicle) and DONE: nothing to send."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        return NOTHING


class _Takeoff(StateHandler):
    """The high-level commander's take-off, then a short hover; then search."""

    sent: bool

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.sent = False

    def step(self, m: Mission, inp: TickInputs) -> Command:
        f = m.cfg.flight
        if not self.sent:
            self.sent = True
            return Command(
                CommandKind.TAKEOFF, z_m=f.hover_height_m, duration_s=f.takeoff_duration_s
            )
        elapsed = inp.t_s - self.t_entered_s
        if elapsed < f.takeoff_duration_s:
            return NOTHING
        if elapsed < f.takeoff_duration_s + f.takeoff_settle_s:
            return m._hover()
        m._go(State.SEARCH, inp.t_s, "hovering at take-off height")
        return m._step_state(inp)


class _Searching(StateHandler):
    """SEARCH, RESEARCH and HOLD count consecutive detections from their entry on."""

    confirm: int

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.confirm = 0

    def observe(self, inp: TickInputs) -> None:
        if inp.frame is FrameEvent.NEW:
            self.confirm = self.confirm + 1 if inp.detected else 0

    def confirmed(self, m: Mission) -> bool:
        return self.confirm >= m.cfg.search.confirm_frames


class _Search(_Searching):
    """The first yaw sweep, bounded from its entry."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        c = m.cfg
        if self.confirmed(m) and inp.estimate is not None:
            return m._found(inp)
        if inp.t_s - self.t_entered_s > c.search.timeout_s:
            return m._land_now(
                f"marker {c.marker.id} not found within {c.search.timeout_s:g} s", inp
            )
        return m._sweep()


class _Hold(_Searching):
    """The marker lost: hold position. Entered when it was lost, so its entry time is also
    where RESEARCH's timeout counts from."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        lost = m.cfg.lost
        if self.confirmed(m) and inp.accepted:
            m._go(State.ALIGN, inp.t_s, "marker back in view")
            return m._servo(inp)
        if inp.t_s - self.t_entered_s > lost.hold_s:
            m._go(State.RESEARCH, inp.t_s, f"marker lost for {lost.hold_s:g} s: searching")
            return m._sweep()
        return m._hover()


class _Research(_Searching):
    """Search again after a hold; land when the marker has been lost too long in all."""

    def __init__(self, hold: _Hold) -> None:
        self.hold = hold
        super().__init__()

    def step(self, m: Mission, inp: TickInputs) -> Command:
        timeout_s = m.cfg.lost.timeout_s
        if self.confirmed(m) and inp.estimate is not None:
            return m._found(inp)
        lost_s = inp.t_s - self.hold.t_entered_s
        if lost_s > timeout_s:
            return m._land_now(f"marker lost for {lost_s:.1f} s (> {timeout_s:g} s)", inp)
        return m._sweep()


class _Servoing(StateHandler):
    """ALIGN, LOCK and APPROACH servo on the estimate; without one, hold."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        est = inp.estimate
        if est is None or m._marker_lost(inp):
            return m._lose_marker(inp)
        return self.servo(m, inp, est)

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        raise NotImplementedError


class _Align(_Servoing):
    """Yaw and lateral into the alignment tolerances. The align timeout runs from the first
    ALIGN: a lock that breaks back to ALIGN does not restart it."""

    t_align_s: float

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        if prev is not State.LOCK:
            self.t_align_s = t_s

    def timed_out(self, m: Mission, inp: TickInputs) -> Command | None:
        timeout_s = m.cfg.align.timeout_s
        if inp.t_s - self.t_align_s > timeout_s:
            return m._land_now(f"not locked on within {timeout_s:g} s", inp)
        return None

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        landing = self.timed_out(m, inp)
        if landing is not None:
            return landing
        if m._within_align(est):
            m._go(State.LOCK, inp.t_s, "within tolerance: locking on")
        return m._servo(inp)


class _Lock(_Servoing):
    """Within tolerance for the lock time from entry; beyond the wider break tolerance, back
    to ALIGN."""

    def __init__(self, align: _Align) -> None:
        self.align = align
        super().__init__()

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        a = m.cfg.align
        landing = self.align.timed_out(m, inp)
        if landing is not None:
            return landing
        if not m._within_align(est, a.lock_break_factor):
            m._go(State.ALIGN, inp.t_s, "out of tolerance")
            return m._servo(inp)
        if inp.t_s - self.t_entered_s >= a.lock_time_s:
            m._go(State.APPROACH, inp.t_s, f"locked for {a.lock_time_s:g} s: approaching")
            m._forward_enabled = m._gate(est)
        return m._servo(inp)


class _Approach(_Servoing):
    """Close to where the blind stretch begins (forward only while the gate allows), bounded
    from entry; arrived for the arrival time, hand over to FINAL (or land)."""

    t_arrived_s: float  # since when the arrival tolerances have held (NaN: they do not)

    def __init__(self, final: _Final) -> None:
        self.final = final
        super().__init__()

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.t_arrived_s = math.nan

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        p = m.cfg.approach
        t = inp.t_s
        m._forward_enabled = m._gate(est)
        if t - self.t_entered_s > p.timeout_s:
            return m._land_now(f"stand-off not reached within {p.timeout_s:g} s", inp)
        yaw_err_rad, lat_err_m, fwd_err_m = m._errors(est)
        speed = math.hypot(est.forward_mps, est.lateral_mps)
        arrived = (
            abs(fwd_err_m) <= p.arrive_forward_tol_m
            and lat_err_m <= p.arrive_lateral_tol_m
            and yaw_err_rad <= p.arrive_yaw_tol_rad
            and speed <= p.arrive_speed_mps
        )
        if not arrived:
            self.t_arrived_s = math.nan
            return m._servo(inp)
        if math.isnan(self.t_arrived_s):
            self.t_arrived_s = t
        if t - self.t_arrived_s < p.arrive_time_s:
            return m._servo(inp)
        where = f"{est.forward_m:.3f} m, lateral {est.lateral_m:+.3f} m"
        tel = inp.telemetry
        if p.blind_final_m > 0.0 and tel is not None and _has_odometry(tel):
            m._go(State.FINAL, t, f"at {where}: blind stretch to the stand-off")
            self.final.aim = _final_aim(p.standoff_m, est, tel)
            return self.final.step(m, inp)
        # no blind stretch, or no odometry to fly it on: land where we are
        return m._land_now(f"at the stand-off ({where})", inp, success=True)


class _Final(StateHandler):
    """The blind stretch to the stand-off on the flow deck's odometry, toward the aim APPROACH
    set when it handed over; bounded from entry."""

    aim: tuple[float, float, float]  # odometry x_m, y_m and yaw_rad to reach
    t_arrived_s: float  # since when within the final tolerance (NaN: not)

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.aim = (math.nan, math.nan, math.nan)
        self.t_arrived_s = math.nan

    def step(self, m: Mission, inp: TickInputs) -> Command:
        p = m.cfg.approach
        t = inp.t_s
        tel = inp.telemetry
        if tel is None or not _has_odometry(tel):
            return m._land_now("blind stretch: no odometry", inp)
        x_m, y_m, yaw_rad = self.aim
        ex = x_m - tel.x_m
        ey = y_m - tel.y_m
        dist = math.hypot(ex, ey)
        yaw_O = tel.yaw_rad
        if dist <= p.final_tol_m:
            if math.isnan(self.t_arrived_s):
                self.t_arrived_s = t
            if t - self.t_arrived_s >= p.arrive_time_s:
                return m._land_now(
                    f"at the stand-off (odometry error {dist:.3f} m)", inp, success=True
                )
        else:
            self.t_arrived_s = math.nan
        if t - self.t_entered_s > p.final_timeout_s:
            return m._land_now(
                f"blind stretch: {dist:.3f} m short after {p.final_timeout_s:g} s", inp
            )
        # odometry-frame error into the body frame, proportional speed, limited
        c, s = math.cos(yaw_O), math.sin(yaw_O)
        ex_B, ey_B = c * ex + s * ey, -s * ex + c * ey
        speed = min(p.final_speed_mps, p.final_gain_per_s * dist)
        scale = speed / dist if dist > 0.0 else 0.0
        yaw_rate = m.cfg.search.yaw_rate_rad_s * max(
            -1.0, min(1.0, wrap_angle(yaw_rad - yaw_O) / _FINAL_FULL_RATE_YAW_RAD)
        )
        return m._hover(ex_B * scale, ey_B * scale, yaw_rate)


class _Land(StateHandler):
    """The high-level commander's landing, then the motors off; or the motors off at once
    when a stop has been asked for (a tumble, a second abort)."""

    success: bool  # a landing at the target (set by whoever began the landing)
    sent: bool
    t_sent_s: float  # when the landing was sent

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.success = False
        self.sent = False
        self.t_sent_s = math.nan

    def step(self, m: Mission, inp: TickInputs) -> Command:
        f = m.cfg.flight
        t = inp.t_s
        m._check_tilt(inp)
        if m._stop_requested:
            stop = m._stop_requested
            reason = stop if m.reason in ("", stop) else f"{m.reason}; then {stop}"
            outcome = Outcome.CRASHED if m._crashed else Outcome.ABORTED
            m._finish(outcome, f"{reason}: motors stopped", t)
            return Command(CommandKind.STOP)
        if not self.sent:
            self.sent = True
            self.t_sent_s = t
            return Command(CommandKind.LAND, duration_s=f.land_duration_s)
        elapsed = t - self.t_sent_s
        tel = inp.telemetry
        down = tel is not None and math.isfinite(tel.z_m) and tel.z_m <= f.landed_height_m
        if (elapsed >= f.land_duration_s and (down or not inp.health.ok)) or (
            elapsed >= f.land_duration_s + f.land_timeout_s
        ):
            m._finish(Outcome.LANDED if self.success else Outcome.ABORTED, m.reason, t)
            return Command(CommandKind.STOP)
        return NOTHING


# --- the machine -----------------------------------------------------------------------------
class Mission:
    """The state machine. Call `start(t)` once after preflight, then `step` every tick until
    `finished`. `abort(reason, t)` lands from anywhere (Ctrl-C, an exception).

    Each tick: track frames, measurements and battery; let the current state observe the
    inputs; in a flying state, check the exits that apply everywhere (`_safety_exit`); then
    dispatch to the current state's handler (the table in `__init__`)."""

    def __init__(self, config: MissionConfig) -> None:
        self.cfg = config
        self.state = State.PREFLIGHT
        self.outcome: Outcome | None = None
        self.reason = ""
        self.transitions: list[Transition] = []
        self.event = ""  # the transition reason of the last step (for the log)
        align, hold, final = _Align(), _Hold(), _Final()
        self._land = _Land()
        self._handlers: dict[State, StateHandler] = {
            State.PREFLIGHT: _Idle(),
            State.TAKEOFF: _Takeoff(),
            State.SEARCH: _Search(),
            State.ALIGN: align,
            State.LOCK: _Lock(align),
            State.APPROACH: _Approach(final),
            State.FINAL: final,
            State.HOLD: hold,
            State.RESEARCH: _Research(hold),
            State.LAND: self._land,
            State.DONE: _Idle(),
        }
        # What every state shares: the mission clock, the frame, measurement and battery
        # trackers behind the safety exits, and the servo's memory.
        self._t_start = 0.0
        self._t_last_accepted = -math.inf
        self._t_last_frame = 0.0
        self._recent_frames: deque[bool] = deque()  # corrupt or not, the recent frames
        self._corrupt_run = 0  # corrupt frames among the recent ones
        self._corrupt_why = ""
        self._frozen_run = 0
        self._battery: deque[tuple[float, float]] = deque()
        self._start_xy: tuple[float, float] | None = None
        # The yaw turn (rad, positive: counter-clockwise) that would have put the marker in
        # the image centre at the last accepted measurement: a re-search sweeps that way.
        self._turn_to_marker_rad = math.nan
        self._sweep_sign = 1.0
        self._last_servo = Command(CommandKind.HOVER)
        self._t_last_servo = -math.inf
        self._forward_enabled = False
        self._stop_requested = ""
        self._crashed = False

    # --- public -------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state is State.DONE

    @property
    def forward_enabled(self) -> bool:
        """Whether the core may command forward motion on the next frame."""
        return self._forward_enabled

    @property
    def handlers(self) -> Mapping[State, StateHandler]:
        """The state table: each state's handler."""
        return MappingProxyType(self._handlers)

    def start(self, t_s: float) -> None:
        self._t_start = t_s
        self._t_last_frame = t_s
        self._go(State.TAKEOFF, t_s, "preflight passed")

    def refuse(self, reason: str, t_s: float) -> None:
        """Preflight failed: the vehicle never took off."""
        self._finish(Outcome.ABORTED, f"preflight: {reason}", t_s)

    def abort(self, reason: str, t_s: float) -> None:
        """Land now, from whatever state (the next `step` sends the landing)."""
        if self.state is State.PREFLIGHT:
            self.refuse(reason, t_s)
        elif self.state in FLYING:
            self._begin_landing(reason, t_s, success=False)
        elif self.state is State.LAND and not self._stop_requested:
            # A second abort while landing (Ctrl-C twice): motors off.
            self._stop_requested = reason

    def give_up(self, reason: str, t_s: float) -> None:
        """The loop cannot go on (the caller has stopped the motors): end now."""
        if not self.finished:
            self._finish(Outcome.ABORTED, reason, t_s)

    def mark_crashed(self, reason: str) -> None:
        """The simulator's ground truth (or an external judge) says the flight crashed."""
        self.outcome = Outcome.CRASHED
        self.reason = reason

    def step(self, inp: TickInputs) -> Command:
        self.event = ""
        if self.state in (State.PREFLIGHT, State.DONE):
            return self._step_state(inp)
        self._track_frames(inp)
        self._track_measurements(inp)
        self._handlers[self.state].observe(inp)
        if self.state in FLYING:
            self._forward_enabled = False  # until a servoing state allows it this tick
            exit_reason = self._safety_exit(inp)
            if exit_reason:
                self._begin_landing(exit_reason, inp.t_s, success=False)
        return self._step_state(inp)

    # --- bookkeeping --------------------------------------------------------------------
    def _step_state(self, inp: TickInputs) -> Command:
        return self._handlers[self.state].step(self, inp)

    def _go(self, state: State, t_s: float, reason: str) -> None:
        self.transitions.append(Transition(t_s, self.state, state, reason))
        self.event = f"{self.state.value}->{state.value}: {reason}"
        prev, self.state = self.state, state
        self._handlers[state].enter(t_s, prev)

    def _finish(self, outcome: Outcome, reason: str, t_s: float) -> None:
        if self.outcome is not Outcome.CRASHED:
            self.outcome = outcome
            self.reason = reason
        self._go(State.DONE, t_s, reason)

    def _track_frames(self, inp: TickInputs) -> None:
        if inp.frame is FrameEvent.NONE:
            return
        self._recent_frames.append(inp.frame is FrameEvent.CORRUPT)
        if len(self._recent_frames) > self.cfg.safety.corrupt_window_frames:
            self._recent_frames.popleft()
        self._corrupt_run = sum(self._recent_frames)
        if inp.frame is FrameEvent.CORRUPT and inp.frame_problem:
            self._corrupt_why = inp.frame_problem
        if inp.frame is FrameEvent.NEW:
            self._t_last_frame = inp.t_s
            self._frozen_run = 0
        elif inp.frame is FrameEvent.FROZEN:
            self._frozen_run += 1

    def _track_measurements(self, inp: TickInputs) -> None:
        if inp.accepted:
            self._t_last_accepted = inp.t_s
            if inp.estimate is not None:
                self._turn_to_marker_rad = turn_to_marker_rad(inp.estimate)
        tel = inp.telemetry
        if tel is not None and math.isfinite(tel.battery_v):
            self._battery.append((inp.t_s, tel.battery_v))
            window = self.cfg.safety.battery_window_s
            while self._battery and self._battery[0][0] < inp.t_s - window:
                self._battery.popleft()
        if (
            self._start_xy is None
            and tel is not None
            and math.isfinite(tel.x_m)
            and math.isfinite(tel.y_m)
        ):
            self._start_xy = (tel.x_m, tel.y_m)

    def battery_mean_v(self) -> float:
        if not self._battery:
            return math.nan
        return sum(v for _, v in self._battery) / len(self._battery)

    def _marker_lost(self, inp: TickInputs) -> bool:
        return inp.filter_lost or inp.t_s - self._t_last_accepted > self.cfg.lost.lost_after_s

    # --- exits that apply in every flying state ----------------------------------------
    def _safety_exit(self, inp: TickInputs) -> str:
        c = self.cfg
        s = c.safety
        if not inp.health.ok:
            # Landing through a dead link may not arrive: land, then stop the motors; if
            # nothing arrives, the firmware's watchdog stops them after 2 s without setpoints.
            return f"link lost: {inp.health.reason}"
        tel = inp.telemetry
        if self._check_tilt(inp):
            return self._stop_requested
        battery = self.battery_mean_v()
        if self.state is not State.TAKEOFF and battery < s.battery_land_v:
            return f"low battery: {battery:.2f} V < {s.battery_land_v:g} V"
        if inp.t_s - self._t_last_frame > s.frame_timeout_s:
            return f"camera: no frame for {inp.t_s - self._t_last_frame:.2f} s"
        if self._corrupt_run >= s.corrupt_frames_max:
            detail = f", last: {self._corrupt_why}" if self._corrupt_why else ""
            return (
                f"camera: {self._corrupt_run} corrupt frames in the last "
                f"{len(self._recent_frames)}{detail}"
            )
        if self._frozen_run >= s.frozen_frames_max:
            return f"camera: frozen, {self._frozen_run} identical frames in a row"
        if tel is not None and self.state is not State.TAKEOFF:
            if math.isfinite(tel.z_m) and tel.z_m > s.max_height_m:
                return f"left the allowed volume: height {tel.z_m:.2f} m > {s.max_height_m:g} m"
            if self._start_xy is not None and math.isfinite(tel.x_m) and math.isfinite(tel.y_m):
                r = math.hypot(tel.x_m - self._start_xy[0], tel.y_m - self._start_xy[1])
                if r > s.max_radius_m:
                    return (
                        f"left the allowed volume: {r:.2f} m from the take-off point"
                        f" > {s.max_radius_m:g} m"
                    )
        est = inp.estimate
        if (
            est is not None
            and self.state in SERVOING
            and inp.accepted
            and est.forward_m < s.min_forward_m
        ):
            return (
                f"left the allowed volume: {est.forward_m:.2f} m from the marker"
                f" < {s.min_forward_m:g} m"
            )
        if inp.t_s - self._t_start > c.flight.mission_timeout_s:
            return f"mission timeout: {c.flight.mission_timeout_s:g} s"
        return ""

    def _check_tilt(self, inp: TickInputs) -> bool:
        """A tumbled vehicle cannot land: motors off at once, outcome crashed."""
        tel = inp.telemetry
        if tel is None or self._stop_requested:
            return bool(self._stop_requested)
        tilt_rad = max(abs(tel.roll_rad), abs(tel.pitch_rad))
        s = self.cfg.safety
        if math.isfinite(tilt_rad) and tilt_rad > s.max_tilt_rad:
            self._crashed = True
            # the reason is for people: in degrees, like the limit in the config file
            self._stop_requested = f"tilt {math.degrees(tilt_rad):.0f} deg > {s.max_tilt_deg:g} deg"
            return True
        return False

    # --- what the flying states share ---------------------------------------------------
    def _hover(self, vx: float = 0.0, vy: float = 0.0, yaw_rate_rad_s: float = 0.0) -> Command:
        return Command(CommandKind.HOVER, vx, vy, yaw_rate_rad_s, self.cfg.flight.hover_height_m)

    def _sweep(self) -> Command:
        """The search's slow turn, toward the side where the marker was last seen."""
        return self._hover(yaw_rate_rad_s=self._sweep_sign * self.cfg.search.yaw_rate_rad_s)

    def _found(self, inp: TickInputs) -> Command:
        self._go(State.ALIGN, inp.t_s, f"marker {self.cfg.marker.id} found")
        return self._servo(inp)

    def _lose_marker(self, inp: TickInputs) -> Command:
        est = inp.estimate
        # Search again toward the side where the marker was last seen. Not the sign of the
        # last yaw command: that drives yaw_rel to zero, which with a large lateral offset
        # turns the camera away from a marker leaving at the image edge.
        if math.isfinite(self._turn_to_marker_rad) and self._turn_to_marker_rad != 0.0:
            self._sweep_sign = math.copysign(1.0, self._turn_to_marker_rad)
        elif est is not None and est.cmd_yaw_rate_rad_s != 0.0:
            self._sweep_sign = math.copysign(1.0, est.cmd_yaw_rate_rad_s)
        self._go(State.HOLD, inp.t_s, "marker lost: holding position")
        return self._hover()

    def _land_now(self, reason: str, inp: TickInputs, success: bool = False) -> Command:
        self._begin_landing(reason, inp.t_s, success)
        return self._step_state(inp)

    def _servo(self, inp: TickInputs) -> Command:
        """The core's command on a new frame; on a frame-less tick, the last one for a short
        while (the loop runs at the frame rate; a late frame is not a lost marker)."""
        est = inp.estimate
        if inp.frame is FrameEvent.NEW and est is not None:
            vx_b, vy_b = est.cmd_vx_body_mps, est.cmd_vy_body_mps
            if not (self.state is State.APPROACH and self._gate(est)):
                # The core was told whether to move forward from the previous frame's errors;
                # with this frame's errors, take out any motion toward the marker (x of M).
                vx_b, vy_b = _without_forward(vx_b, vy_b, est.yaw_rel_rad)
            cmd = self._hover(vx_b, vy_b, est.cmd_yaw_rate_rad_s)
            self._last_servo, self._t_last_servo = cmd, inp.t_s
            return cmd
        if inp.t_s - self._t_last_servo <= 2.0 * self.cfg.flight.setpoint_period_s:
            return self._last_servo
        return self._hover()

    def _errors(self, est: Estimate) -> tuple[float, float, float]:
        """(|yaw error| rad, |lateral error| m, forward error m) of the vision servo, whose
        forward setpoint is where the blind stretch begins."""
        return (
            abs(est.yaw_rel_rad),
            abs(est.lateral_m),
            est.forward_m - self.cfg.approach.vision_standoff_m,
        )

    def _within_align(self, est: Estimate, factor: float = 1.0) -> bool:
        """Yaw and lateral within the alignment tolerances (which grow with distance)."""
        a = self.cfg.align
        d = max(est.forward_m, 0.0)
        yaw_err_rad, lat_err_m, _ = self._errors(est)
        return yaw_err_rad <= factor * (
            a.yaw_tol_rad + a.yaw_tol_per_m_rad * d
        ) and lat_err_m <= factor * (a.lateral_tol_m + a.lateral_tol_per_m * d)

    def _gate(self, est: Estimate) -> bool:
        """Whether forward motion is allowed: yaw and lateral errors small enough."""
        yaw_err_rad, lat_err_m, _ = self._errors(est)
        p = self.cfg.approach
        gate_m = p.forward_lateral_gate_m + p.forward_lateral_gate_per_m * max(est.forward_m, 0.0)
        return yaw_err_rad <= p.forward_yaw_gate_rad and lat_err_m <= gate_m

    # --- landing ------------------------------------------------------------------------
    def _begin_landing(self, reason: str, t_s: float, success: bool) -> None:
        if self.state in (State.LAND, State.DONE):
            return
        self.reason = reason
        self._forward_enabled = False
        self._go(State.LAND, t_s, reason)
        self._land.success = success
