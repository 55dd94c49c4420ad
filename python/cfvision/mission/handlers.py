"""The state machine's handlers, one per state: each one's entry action starts the timers the
state owns, `observe` sees every tick while it is current, `step` maps a tick to its command.
`states.Mission` holds the table and what every state shares."""

from __future__ import annotations

import math
import statistics
from typing import TYPE_CHECKING

from cfvision.frames import (
    body_velocity_from_marker_velocity,
    wrap_angle,
    yaw_in_marker_from_relative,
)
from cfvision.link.base import Telemetry
from cfvision.mission.ticks import (
    NOTHING,
    Command,
    CommandKind,
    Estimate,
    FrameEvent,
    Outcome,
    State,
    TickInputs,
)

if TYPE_CHECKING:
    from cfvision.mission.states import Mission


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


# A marker lost while it turns faster than this is not flown onto blind: the stand-off it
# was last seen at is turning away (the arrival's yaw tolerance waits such a turn out).
_STILL_TURN_RAD_S = math.radians(1.0)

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


def _rotate(angle_rad: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x - s * y, s * x + c * y


def _clamp_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > limit:
        return (x * limit / n, y * limit / n) if n > 0.0 else (0.0, 0.0)
    return x, y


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
    """The high-level commander's take-off, then a short hover; then search. Taking off again
    from the landing spot (`Mission.back_off_m` > 0: a recharge cycle), first back away from
    the marker on the odometry that far, where the camera sees the whole marker again."""

    sent: bool
    back_from: tuple[float, float] | None  # odometry x, y where the back-off began

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.sent = False
        self.back_from = None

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
        tel = inp.telemetry
        if m.back_off_m > 0.0 and tel is not None and _has_odometry(tel):
            if self.back_from is None:
                self.back_from = (tel.x_m, tel.y_m)
            backed = math.hypot(tel.x_m - self.back_from[0], tel.y_m - self.back_from[1])
            speed = m.back_off_speed_mps
            limit_s = f.takeoff_duration_s + f.takeoff_settle_s + 3.0 * m.back_off_m / speed
            if backed < m.back_off_m and elapsed < limit_s:
                return m._hover(vx=-speed)  # the body faces the marker: back away from it
            m._go(State.SEARCH, inp.t_s, f"backed off {backed:.2f} m from the landing spot")
            return m._step_state(inp)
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
                f"marker {m.target_id} not found within {c.search.timeout_s:g} s", inp
            )
        return m._sweep()


class _Hold(_Searching):
    """The marker lost: hold position; lost nearer than `lost.back_off_m`, first back away
    from it on the odometry to that distance, where it fits the frame again and a search turn
    is clear of the stand. The hold's time, and the lost timeout (RESEARCH's), count from
    the end of the back-off."""

    limit_s: float  # the back-off's time bound (NaN: not decided yet; 0: no back-off)
    command: Command  # the back-off's last command
    t_held_s: float  # when the hold began (the back-off ended; NaN: not yet)

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.limit_s = math.nan
        self.command = NOTHING
        self.t_held_s = math.nan

    def step(self, m: Mission, inp: TickInputs) -> Command:
        lost = m.cfg.lost
        if self.confirmed(m) and inp.accepted:
            during = " as it backed off" if math.isnan(self.t_held_s) and self.limit_s > 0 else ""
            m._go(State.ALIGN, inp.t_s, f"marker back in view{during}")
            return m._servo(inp)
        backing = self.back_off(m, inp)
        if backing is not None:
            return backing
        if inp.t_s - self.t_held_s > lost.hold_s:
            m._go(State.RESEARCH, inp.t_s, f"marker lost for {lost.hold_s:g} s: searching")
            return m._sweep()
        return m._hover()

    def back_off(self, m: Mission, inp: TickInputs) -> Command | None:
        """Away from where the marker was last seen, along its axis on the odometry, until
        `lost.back_off_m` in front of it, bounded in time (twice the time it takes, and a
        second); None once there, or when there is no need (lost farther out) or no
        odometry to fly it on."""
        if not math.isnan(self.t_held_s):
            return None
        lost = m.cfg.lost
        speed = lost.back_off_speed_mps
        tel = inp.telemetry
        seen = m.lost_at
        elapsed_s = inp.t_s - self.t_entered_s
        forward_m = math.nan  # NaN: no odometry this tick
        if seen is not None and tel is not None and _has_odometry(tel):
            forward_m = seen.forward_of(tel.x_m, tel.y_m)
            # the marker's axis (odometry frame) turned into the body frame
            self.command = m._hover(*_rotate(seen.axis_rad - tel.yaw_rad, speed, 0.0))
        if math.isnan(self.limit_s):
            if math.isnan(forward_m) and seen is not None and elapsed_s < lost.hold_s:
                return m._hover()  # no odometry yet: wait for it (a hold's time at most)
            short_m = lost.back_off_m - forward_m  # NaN: no odometry, no back-off
            self.limit_s = 2.0 * short_m / speed + 1.0 if short_m > 0.0 else 0.0
        if elapsed_s < self.limit_s and not forward_m >= lost.back_off_m:
            return self.command  # a telemetry gap (NaN) keeps on: the time bounds it
        if self.limit_s > 0.0:
            where = "" if math.isnan(forward_m) else f", to {forward_m:.2f} m from the marker"
            bound = " (its time bound)" if elapsed_s >= self.limit_s else ""
            m.event = f"backed off for {elapsed_s:.1f} s{bound}{where}"
        self.t_held_s = inp.t_s
        return None


class _Research(_Searching):
    """Search again after a hold; land when the marker has been lost too long in all."""

    def __init__(self, hold: _Hold) -> None:
        self.hold = hold
        super().__init__()

    def step(self, m: Mission, inp: TickInputs) -> Command:
        timeout_s = m.cfg.lost.timeout_s
        if self.confirmed(m) and inp.estimate is not None:
            return m._found(inp)
        lost_s = inp.t_s - self.hold.t_held_s
        if lost_s > timeout_s:
            backed_s = self.hold.t_held_s - self.hold.t_entered_s
            after = f" after {backed_s:.1f} s backing off" if backed_s > 0.0 else ""
            why = f"marker lost for {lost_s:.1f} s{after} (> {timeout_s:g} s)"
            return m._land_now(why, inp)
        return m._sweep()


class _Servoing(StateHandler):
    """ALIGN, LOCK and APPROACH servo on the estimate; without one, hold."""

    def step(self, m: Mission, inp: TickInputs) -> Command:
        est = inp.estimate
        if est is None or m._marker_lost(inp):
            return self.lost(m, inp)
        return self.servo(m, inp, est)

    def lost(self, m: Mission, inp: TickInputs) -> Command:
        """Without an estimate: hold position (backed away from a marker lost close in),
        then search again."""
        return m._lose_marker(inp)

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
            est = inp.estimate
            why = "" if est is None else f": {m._misalignment(est, inp.t_s)}"
            return m._land_now(f"not locked on within {timeout_s:g} s{why}", inp)
        return None

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        landing = self.timed_out(m, inp)
        if landing is not None:
            return landing
        if m._within_align(est, inp.t_s):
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
        if m._within_align(est, inp.t_s, a.lock_break_factor) is False:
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
    waited_s: float  # time spent waiting for a moving marker (not counted to the timeout)
    t_prev_s: float  # the previous step (NaN: none yet)
    seen: tuple[Estimate, Telemetry] | None  # the last accepted frame's estimate, odometry

    def __init__(self, final: _Final) -> None:
        self.final = final
        super().__init__()

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.t_arrived_s = math.nan
        self.waited_s = 0.0
        self.t_prev_s = t_s
        self.seen = None

    def lost(self, m: Mission, inp: TickInputs) -> Command:
        handover = self.lost_near_standoff(m, inp)
        return handover if handover is not None else super().lost(m, inp)

    def lost_near_standoff(self, m: Mission, inp: TickInputs) -> Command | None:
        """A marker lost within `lost_handover_m` of the stand-off, aligned, still: the rest
        on odometry from where it was last seen (the corners leave the frame first); None
        otherwise (hold and search)."""
        p = m.cfg.approach
        if self.seen is None or p.lost_handover_m <= 0.0 or m.at_waypoint_leg:
            return None
        est, tel = self.seen
        short_m = est.forward_m - m.servo_standoff_m
        v = m.marker_velocity
        turning = v is not None and abs(v.yaw_rate_rad_s) > _STILL_TURN_RAD_S
        if (
            short_m > p.lost_handover_m
            or not m._gate(est)
            or not m.marker_slow_enough(inp.t_s)
            or turning
        ):
            return None
        where = f"{est.forward_m:.3f} m, lateral {est.lateral_m:+.3f} m"
        m._go(State.FINAL, inp.t_s, f"out of view at {where}: on odometry onto the stand-off")
        return self.hand_over(m, inp, est, tel)

    def hand_over(self, m: Mission, inp: TickInputs, est: Estimate, tel: Telemetry) -> Command:
        """FINAL toward the stand-off as `est` (with the odometry `tel` of its moment) placed
        it, the drift and a moving marker led for the descent either way."""
        p = m.cfg.approach
        self.final.aim = _final_aim(p.standoff_m, est, tel)
        self.final.follow(m, inp.t_s)
        self.final.integral_O = _clamp_norm(
            *m.holding_offset_O(inp.t_s, p.arrive_window_s), p.final_integral_max_mps
        )
        return self.final.step(m, inp)

    def servo(self, m: Mission, inp: TickInputs, est: Estimate) -> Command:
        p = m.cfg.approach
        t = inp.t_s
        tel = inp.telemetry
        if inp.frame is FrameEvent.NEW and inp.accepted and tel is not None and _has_odometry(tel):
            self.seen = (est, tel)
        m._forward_enabled = m._gate(est)
        slow = m.marker_slow_enough(t)
        if not slow and t > self.t_prev_s:  # NaN compares False
            self.waited_s += t - self.t_prev_s
        self.t_prev_s = t
        if t - self.t_entered_s - self.waited_s > p.timeout_s:
            why = _short_of_arrival(m, t)
            return m._land_now(f"stand-off not reached within {p.timeout_s:g} s{why}", inp)
        if not _arrived(m, t) or not slow:
            # a marker on the move (faster than follow mode lands on): hold the stand-off
            self.t_arrived_s = math.nan
            return m._servo(inp)
        if math.isnan(self.t_arrived_s):
            self.t_arrived_s = t
        if t - self.t_arrived_s < p.arrive_time_s:
            return m._servo(inp)
        if m.at_waypoint_leg:
            return m.waypoint_arrived(inp, est)
        where = f"{est.forward_m:.3f} m, lateral {est.lateral_m:+.3f} m"
        if tel is not None and _has_odometry(tel):
            # the stand-off as vision places it, flown to on odometry: the blind stretch's
            # length, or (none: vision reached the stand-off) its last millimetres
            what = "blind stretch to" if p.blind_final_m > 0.0 else "on odometry onto"
            m._go(State.FINAL, t, f"at {where}: {what} the stand-off")
            return self.hand_over(m, inp, est, tel)
        # no odometry to fly it on: land where we are
        return m._land_now(f"at the stand-off ({where})", inp, success=True)


def _arrived(m: Mission, t_s: float) -> bool:
    """The arrival tolerances hold for the medians over the arrival window."""
    p = m.cfg.approach
    med = m.medians(t_s, p.arrive_window_s)
    return (
        med is not None
        and abs(med.forward_m) <= p.arrive_forward_tol_m
        and abs(med.lateral_m) <= p.arrive_lateral_tol_m
        and abs(med.yaw_rad) <= p.arrive_yaw_tol_rad
        and med.speed_mps <= p.arrive_speed_mps
    )


def _short_of_arrival(m: Mission, t_s: float) -> str:
    """What keeps the arrival tests from holding, in words (": ..." or "")."""
    p = m.cfg.approach
    med = m.medians(t_s, p.arrive_window_s)
    if med is None:
        return ": no steady view of the marker"
    return (
        f": median errors forward {100 * med.forward_m:+.1f} cm (tolerance"
        f" {100 * p.arrive_forward_tol_m:.1f}), lateral {100 * med.lateral_m:+.1f} cm"
        f" (tolerance {100 * p.arrive_lateral_tol_m:.1f}), yaw"
        f" {math.degrees(med.yaw_rad):+.1f} deg (tolerance {p.arrive_yaw_tol_deg:g}),"
        f" speed {100 * med.speed_mps:.1f} cm/s (at most {100 * p.arrive_speed_mps:.1f})"
    )


class _Final(StateHandler):
    """The blind stretch to the stand-off on the flow deck's odometry, toward the aim APPROACH
    set when it handed over; bounded from entry.

    A PI loop on the odometry error: the proportional part alone stops where its command
    balances a steady push (in the simulator a 0.15 m/s draft leaves about 2 cm short), the
    integral removes that offset. The integral lives in the odometry frame, where the push is
    steady whatever the heading. It integrates only while the vehicle has (nearly) stopped:
    on the way to the aim the error is the distance still to fly, not an offset, and summing
    it would overshoot; and never while the command is saturated toward the error. It is
    bounded by `final_integral_max_mps`. It starts from what held the vehicle still while it
    arrived: the median of the commanded minus the measured velocity on odometry (about zero
    in still air, the offset that cancels a steady push). Not from the vision loops'
    integrals: those also hold what their own approach left in them, which is not a push;
    and a long stretch spent building the integral anew lets the odometry drift."""

    aim: tuple[float, float, float]  # odometry x_m, y_m and yaw_rad to reach
    t_arrived_s: float  # since when within the final tolerance (NaN: not)
    integral_O: tuple[float, float]  # the integral's velocity command, odometry frame (m/s)
    t_prev_s: float  # the previous step (NaN: none yet)
    recent: list[tuple[float, float]]  # (t_s, odometry error m) over the arrival window
    # Following a moving marker: its velocity (odometry frame, m/s) and turn rate (rad/s);
    # at the handover, the marker's centre (x_m, y_m), the heading of its x axis and the time
    # (NaN: not following). The aim moves with them.
    follow_v: tuple[float, float, float]
    follow_from: tuple[float, float, float, float]

    def enter(self, t_s: float, prev: State) -> None:
        super().enter(t_s, prev)
        self.aim = (math.nan, math.nan, math.nan)
        self.t_arrived_s = math.nan
        self.integral_O = (0.0, 0.0)
        self.t_prev_s = math.nan
        self.recent = []
        self.follow_v = (0.0, 0.0, 0.0)
        self.follow_from = (math.nan, math.nan, math.nan, math.nan)

    @property
    def following(self) -> bool:
        return not math.isnan(self.follow_from[3])

    def follow(self, m: Mission, t_s: float) -> None:
        """In follow mode, with the marker on the move: let the aim (just set, the stand-off
        in front of the marker now) move with it, `lead_s` ahead: the landing holds the place
        where it begins while the marker moves on until the touchdown. A still marker's
        apparent motion is the odometry's drift (`Mission.drift_O`), and the aim on the
        odometry moves with that the same way: the landing, which holds its odometry
        position, is carried back by the drift while it descends."""
        vx, vy = m.feed_forward_O()
        yaw_rate = m.feed_forward_yaw_rate()
        drift = m.drift_O()
        if (vx, vy) == (0.0, 0.0) and drift is not None and m.cfg.approach.drift_compensation:
            (vx, vy), yaw_rate = drift, 0.0
            m.drift_compensated_O = drift
        if (vx, vy) == (0.0, 0.0):
            return
        x, y, yaw = self.aim
        axis = yaw - math.pi  # the marker's x axis: the body faces along its -x
        standoff = m.cfg.approach.standoff_m
        self.follow_v = (vx, vy, yaw_rate)
        self.follow_from = (x - standoff * math.cos(axis), y - standoff * math.sin(axis), axis, t_s)
        self.aim = self.moving_aim(m, t_s)

    def moving_aim(self, m: Mission, t_s: float) -> tuple[float, float, float]:
        """Where the stand-off will be `lead_s` after `t_s`, from the marker's motion at the
        handover."""
        cx, cy, axis0, t0 = self.follow_from
        vx, vy, w = self.follow_v
        dt = t_s - t0 + m.cfg.marker_motion.lead_s
        axis = axis0 + w * dt
        standoff = m.cfg.approach.standoff_m
        return (
            cx + vx * dt + standoff * math.cos(axis),
            cy + vy * dt + standoff * math.sin(axis),
            axis + math.pi,
        )

    def aim_velocity_O(self, m: Mission) -> tuple[float, float]:
        """How fast the moving aim moves (odometry frame): the marker's velocity and the
        stand-off's turn about its centre."""
        if not self.following:
            return 0.0, 0.0
        vx, vy, w = self.follow_v
        axis = self.aim[2] - math.pi
        r = m.cfg.approach.standoff_m
        return vx - w * r * math.sin(axis), vy + w * r * math.cos(axis)

    def offset_M_mps(self) -> tuple[float, float]:
        """The integral's command in M: at the aim's odometry yaw the relative yaw is zero,
        and there the body's x axis is M's -x."""
        return _rotate(math.pi - self.aim[2], *self.integral_O)

    def command_O(
        self, m: Mission, ex: float, ey: float, t_s: float, speed_mps: float
    ) -> tuple[float, float]:
        """The velocity command (odometry frame) for the odometry error (ex, ey) at t_s, the
        vehicle moving at `speed_mps` (NaN: unknown, taken as stopped), integrating the
        error since the previous step."""
        p = m.cfg.approach
        px, py = p.final_gain_per_s * ex, p.final_gain_per_s * ey
        ix, iy = self.integral_O
        dt = t_s - self.t_prev_s
        self.t_prev_s = t_s
        if p.final_integral_per_s2 > 0.0 and dt > 0.0:  # NaN (the first step) compares False
            vx, vy = px + ix, py + iy
            saturated = math.hypot(vx, vy) > p.final_speed_mps
            moving = speed_mps > p.final_integral_speed_mps
            if not moving and not (saturated and vx * ex + vy * ey > 0.0):
                ix += p.final_integral_per_s2 * ex * dt
                iy += p.final_integral_per_s2 * ey * dt
                ix, iy = _clamp_norm(ix, iy, p.final_integral_max_mps)
                self.integral_O = (ix, iy)
        return _clamp_norm(px + ix, py + iy, p.final_speed_mps)

    def step(self, m: Mission, inp: TickInputs) -> Command:
        p = m.cfg.approach
        t = inp.t_s
        tel = inp.telemetry
        if tel is None or not _has_odometry(tel):
            return m._land_now("blind stretch: no odometry", inp)
        if self.following:
            self.aim = self.moving_aim(m, t)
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
        window_s = max(p.arrive_window_s, 0.5)
        self.recent = [(ts, d) for ts, d in self.recent if t - ts <= window_s]
        self.recent.append((t, dist))
        if t - self.t_entered_s > p.final_timeout_s:
            # judged on the window's median: one noisy odometry sample neither spoils a landing
            # that is there nor rescues one that is not
            short = statistics.median(d for _, d in self.recent)
            if short <= p.final_accept_m:
                return m._land_now(
                    f"near the stand-off after {p.final_timeout_s:g} s (odometry error"
                    f" {short:.3f} m, accepted within {p.final_accept_m:g})",
                    inp,
                    success=True,
                )
            return m._land_now(
                f"blind stretch: {short:.3f} m short after {p.final_timeout_s:g} s", inp
            )
        # the PI command in the odometry frame, limited, plus the moving aim's own velocity
        # (0 for a still marker); into the body frame
        fx, fy = self.aim_velocity_O(m)
        speed = math.hypot(tel.vx_mps - fx, tel.vy_mps - fy)  # relative to the aim
        vx_O, vy_O = self.command_O(m, ex, ey, t, speed)
        if self.following:
            vx_O, vy_O = vx_O + fx, vy_O + fy
        m.wind_comp_M_mps = self.offset_M_mps()
        vx_B, vy_B = _rotate(-yaw_O, vx_O, vy_O)
        yaw_rate = m.cfg.search.yaw_rate_rad_s * max(
            -1.0, min(1.0, wrap_angle(yaw_rad - yaw_O) / _FINAL_FULL_RATE_YAW_RAD)
        )
        if self.following:
            yaw_rate += self.follow_v[2]
        return m._hover(vx_B, vy_B, yaw_rate)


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
