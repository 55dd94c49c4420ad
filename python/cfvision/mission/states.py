"""The mission's state machine (thesis Fig. 4.6, extended; docs ARCHITECTURE "Mission").

takeoff -> search (slow yaw sweep, bounded) -> align -> lock (within tolerance for the lock
time) -> approach (servo yaw and lateral while closing to the stand-off; forward only while
yaw and lateral errors are small) -> land -> done. After the marker is found, losing it holds
position, then searches again, then lands after a timeout. Every other exit (low battery, link
lost, stale or corrupt frames, leaving the allowed volume, the user's Ctrl-C, an exception)
lands, or stops the motors where landing is impossible, and records why.

The machine is pure: `step` maps one tick's inputs (time, the filtered estimate and the core's
velocity command, frame and link status, telemetry) to one `Command`. It never touches the
link, the camera or a clock, so tests drive it with synthetic inputs and both the real-time
runner and a lockstep simulator reuse it unchanged.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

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
    yaw_rate_deg_s: float = 0.0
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


class Mission:
    """The state machine. Call `start(t)` once after preflight, then `step` every tick until
    `finished`. `abort(reason, t)` lands from anywhere (Ctrl-C, an exception)."""

    def __init__(self, config: MissionConfig) -> None:
        self.cfg = config
        self.state = State.PREFLIGHT
        self.outcome: Outcome | None = None
        self.reason = ""
        self.transitions: list[Transition] = []
        self.event = ""  # the transition reason of the last step (for the log)
        self._t_state = 0.0
        self._t_start = 0.0
        self._t_align = 0.0
        self._t_found = math.nan  # when the marker was first confirmed
        self._t_lost = math.nan  # when it was last lost
        self._t_last_accepted = -math.inf
        self._t_last_frame = 0.0
        self._t_in_tol = math.nan  # lock / arrival timers
        self._confirm = 0
        self._corrupt_run = 0  # corrupt frames among the recent ones
        self._recent_frames: deque[bool] = deque()
        self._corrupt_why = ""
        self._frozen_run = 0
        self._battery: deque[tuple[float, float]] = deque()
        self._sweep_sign = 1.0
        # The yaw turn (rad, positive: counter-clockwise) that would have put the marker in
        # the image centre at the last accepted measurement: a re-search sweeps that way.
        self._turn_to_marker_rad = math.nan
        self._last_servo = Command(CommandKind.HOVER)
        self._t_last_servo = -math.inf
        self._forward_enabled = False
        self._landing_success = False
        self._t_land_cmd = math.nan
        self._land_sent = False
        self._takeoff_sent = False
        self._stop_requested = ""
        self._crashed = False
        self._start_xy: tuple[float, float] | None = None
        self._final_target = (math.nan, math.nan)
        self._final_yaw_rad = math.nan

    # --- public -------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state is State.DONE

    @property
    def forward_enabled(self) -> bool:
        """Whether the core may command forward motion on the next frame."""
        return self._forward_enabled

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
            return NOTHING
        self._track_frames(inp)
        self._track_measurements(inp)
        if self.state is State.LAND:
            return self._landing_step(inp)
        exit_reason = self._safety_exit(inp)
        if exit_reason:
            self._begin_landing(exit_reason, inp.t_s, success=False)
            return self._landing_step(inp)
        return self._flying_step(inp)

    # --- bookkeeping --------------------------------------------------------------------
    def _go(self, state: State, t_s: float, reason: str) -> None:
        self.transitions.append(Transition(t_s, self.state, state, reason))
        self.event = f"{self.state.value}->{state.value}: {reason}"
        # The align timeout runs from the first ALIGN: a lock that breaks does not restart it.
        if state is State.ALIGN and self.state is not State.LOCK:
            self._t_align = t_s
        self.state = state
        self._t_state = t_s
        self._t_in_tol = math.nan
        self._confirm = 0 if state in (State.SEARCH, State.RESEARCH, State.HOLD) else self._confirm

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
        if inp.frame is FrameEvent.NEW:
            self._confirm = self._confirm + 1 if inp.detected else 0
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

    # --- the flying states --------------------------------------------------------------
    def _hover(self, vx: float = 0.0, vy: float = 0.0, yaw_rate_deg_s: float = 0.0) -> Command:
        return Command(CommandKind.HOVER, vx, vy, yaw_rate_deg_s, self.cfg.flight.hover_height_m)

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
            cmd = self._hover(vx_b, vy_b, math.degrees(est.cmd_yaw_rate_rad_s))
            self._last_servo, self._t_last_servo = cmd, inp.t_s
            return cmd
        if inp.t_s - self._t_last_servo <= 2.0 * self.cfg.flight.setpoint_period_s:
            return self._last_servo
        return self._hover()

    def _errors(self, est: Estimate) -> tuple[float, float, float]:
        """(|yaw error| deg, |lateral error| m, forward error m) of the vision servo, whose
        forward setpoint is where the blind stretch begins."""
        return (
            abs(math.degrees(est.yaw_rel_rad)),
            abs(est.lateral_m),
            est.forward_m - self.cfg.approach.vision_standoff_m,
        )

    def _within_align(self, est: Estimate, factor: float = 1.0) -> bool:
        """Yaw and lateral within the alignment tolerances (which grow with distance)."""
        a = self.cfg.align
        d = max(est.forward_m, 0.0)
        yaw_err_deg, lat_err_m, _ = self._errors(est)
        return yaw_err_deg <= factor * (
            a.yaw_tol_deg + a.yaw_tol_per_m_deg * d
        ) and lat_err_m <= factor * (a.lateral_tol_m + a.lateral_tol_per_m * d)

    def _flying_step(self, inp: TickInputs) -> Command:
        c = self.cfg
        t = inp.t_s
        st = self.state
        self._forward_enabled = False
        if st is State.TAKEOFF:
            if not self._takeoff_sent:
                self._takeoff_sent = True
                return Command(
                    CommandKind.TAKEOFF,
                    z_m=c.flight.hover_height_m,
                    duration_s=c.flight.takeoff_duration_s,
                )
            elapsed = t - self._t_state
            if elapsed < c.flight.takeoff_duration_s:
                return NOTHING
            if elapsed < c.flight.takeoff_duration_s + c.flight.takeoff_settle_s:
                return self._hover()
            self._go(State.SEARCH, t, "hovering at take-off height")
            st = State.SEARCH

        if st in (State.SEARCH, State.RESEARCH):
            if self._confirm >= c.search.confirm_frames and inp.estimate is not None:
                self._t_found = t if math.isnan(self._t_found) else self._t_found
                self._go(State.ALIGN, t, f"marker {c.marker.id} found")
                return self._servo(inp)
            if st is State.SEARCH and t - self._t_state > c.search.timeout_s:
                self._begin_landing(
                    f"marker {c.marker.id} not found within {c.search.timeout_s:g} s", t, False
                )
                return self._landing_step(inp)
            if st is State.RESEARCH and t - self._t_lost > c.lost.timeout_s:
                self._begin_landing(
                    f"marker lost for {t - self._t_lost:.1f} s (> {c.lost.timeout_s:g} s)",
                    t,
                    False,
                )
                return self._landing_step(inp)
            return self._hover(yaw_rate_deg_s=self._sweep_sign * c.search.yaw_rate_deg_s)

        if st is State.FINAL:
            return self._final_step(inp)

        if st is State.HOLD:
            if self._confirm >= c.search.confirm_frames and inp.accepted:
                self._go(State.ALIGN, t, "marker back in view")
                return self._servo(inp)
            if t - self._t_lost > c.lost.hold_s:
                self._go(State.RESEARCH, t, f"marker lost for {c.lost.hold_s:g} s: searching")
                return self._hover(yaw_rate_deg_s=self._sweep_sign * c.search.yaw_rate_deg_s)
            return self._hover()

        # ALIGN, LOCK, APPROACH: servo on the estimate
        est = inp.estimate
        if est is None or self._marker_lost(inp):
            self._t_lost = t
            # Search again toward the side where the marker was last seen. Not the sign of
            # the last yaw command: that drives yaw_rel to zero, which with a large lateral
            # offset turns the camera away from a marker leaving at the image edge.
            if math.isfinite(self._turn_to_marker_rad) and self._turn_to_marker_rad != 0.0:
                self._sweep_sign = math.copysign(1.0, self._turn_to_marker_rad)
            elif est is not None and est.cmd_yaw_rate_rad_s != 0.0:
                self._sweep_sign = math.copysign(1.0, est.cmd_yaw_rate_rad_s)
            self._go(State.HOLD, t, "marker lost: holding position")
            return self._hover()
        yaw_err_deg, lat_err_m, fwd_err_m = self._errors(est)
        a = c.align
        within = self._within_align(est)
        if st in (State.ALIGN, State.LOCK) and t - self._t_align > a.timeout_s:
            self._begin_landing(f"not locked on within {a.timeout_s:g} s", t, False)
            return self._landing_step(inp)
        if st is State.ALIGN:
            if within:
                self._go(State.LOCK, t, "within tolerance: locking on")
            return self._servo(inp)
        if st is State.LOCK:
            if not self._within_align(est, a.lock_break_factor):
                self._go(State.ALIGN, t, "out of tolerance")
                return self._servo(inp)
            if t - self._t_state >= a.lock_time_s:
                self._go(State.APPROACH, t, f"locked for {a.lock_time_s:g} s: approaching")
                self._forward_enabled = self._gate(est)
            return self._servo(inp)
        # APPROACH
        p = c.approach
        self._forward_enabled = self._gate(est)
        if t - self._t_state > p.timeout_s:
            self._begin_landing(f"stand-off not reached within {p.timeout_s:g} s", t, False)
            return self._landing_step(inp)
        speed = math.hypot(est.forward_mps, est.lateral_mps)
        arrived = (
            abs(fwd_err_m) <= p.arrive_forward_tol_m
            and lat_err_m <= p.arrive_lateral_tol_m
            and yaw_err_deg <= p.arrive_yaw_tol_deg
            and speed <= p.arrive_speed_mps
        )
        if arrived:
            if math.isnan(self._t_in_tol):
                self._t_in_tol = t
            if t - self._t_in_tol >= p.arrive_time_s:
                where = f"{est.forward_m:.3f} m, lateral {est.lateral_m:+.3f} m"
                if p.blind_final_m > 0.0 and self._start_final(est, inp):
                    self._go(State.FINAL, t, f"at {where}: blind stretch to the stand-off")
                    return self._final_step(inp)
                self._begin_landing(f"at the stand-off ({where})", t, success=True)
                return self._landing_step(inp)
        else:
            self._t_in_tol = math.nan
        return self._servo(inp)

    def _gate(self, est: Estimate) -> bool:
        yaw_err_deg, lat_err_m, _ = self._errors(est)
        p = self.cfg.approach
        gate_m = p.forward_lateral_gate_m + p.forward_lateral_gate_per_m * max(est.forward_m, 0.0)
        return yaw_err_deg <= p.forward_yaw_gate_deg and lat_err_m <= gate_m

    # --- the blind stretch --------------------------------------------------------------
    def _start_final(self, est: Estimate, inp: TickInputs) -> bool:
        """Turns the remaining way to the stand-off (marker frame) into a target on the flow
        deck's odometry; False without usable odometry (then land where we are)."""
        tel = inp.telemetry
        if tel is None or not all(math.isfinite(v) for v in (tel.x_m, tel.y_m, tel.yaw_deg)):
            return False
        # remaining displacement in M, into the body frame, into the odometry frame
        dx_M = self.cfg.approach.standoff_m - est.forward_m
        dy_M = -est.lateral_m
        dx_B, dy_B = body_velocity_from_marker_velocity(dx_M, dy_M, est.yaw_rel_rad)
        yaw_O = math.radians(tel.yaw_deg)
        c, s = math.cos(yaw_O), math.sin(yaw_O)
        self._final_target = (tel.x_m + c * dx_B - s * dy_B, tel.y_m + s * dx_B + c * dy_B)
        # the odometry yaw at which the relative yaw is zero
        self._final_yaw_rad = yaw_O - est.yaw_rel_rad
        return True

    def _final_step(self, inp: TickInputs) -> Command:
        p = self.cfg.approach
        t = inp.t_s
        tel = inp.telemetry
        if tel is None or not all(math.isfinite(v) for v in (tel.x_m, tel.y_m, tel.yaw_deg)):
            self._begin_landing("blind stretch: no odometry", t, success=False)
            return self._landing_step(inp)
        ex = self._final_target[0] - tel.x_m
        ey = self._final_target[1] - tel.y_m
        dist = math.hypot(ex, ey)
        yaw_O = math.radians(tel.yaw_deg)
        if dist <= p.final_tol_m:
            if math.isnan(self._t_in_tol):
                self._t_in_tol = t
            if t - self._t_in_tol >= p.arrive_time_s:
                self._begin_landing(f"at the stand-off (odometry error {dist:.3f} m)", t, True)
                return self._landing_step(inp)
        else:
            self._t_in_tol = math.nan
        if t - self._t_state > p.final_timeout_s:
            self._begin_landing(
                f"blind stretch: {dist:.3f} m short after {p.final_timeout_s:g} s", t, False
            )
            return self._landing_step(inp)
        # odometry-frame error into the body frame, proportional speed, limited
        c, s = math.cos(yaw_O), math.sin(yaw_O)
        ex_B, ey_B = c * ex + s * ey, -s * ex + c * ey
        speed = min(p.final_speed_mps, p.final_gain_per_s * dist)
        scale = speed / dist if dist > 0.0 else 0.0
        yaw_rate = self.cfg.search.yaw_rate_deg_s * max(
            -1.0, min(1.0, math.degrees(wrap_angle(self._final_yaw_rad - yaw_O)) / 10.0)
        )
        return self._hover(ex_B * scale, ey_B * scale, yaw_rate)

    # --- landing ------------------------------------------------------------------------
    def _begin_landing(self, reason: str, t_s: float, success: bool) -> None:
        if self.state in (State.LAND, State.DONE):
            return
        self._landing_success = success
        self.reason = reason
        self._forward_enabled = False
        self._go(State.LAND, t_s, reason)
        self._land_sent = False

    def _check_tilt(self, inp: TickInputs) -> bool:
        """A tumbled vehicle cannot land: motors off at once, outcome crashed."""
        tel = inp.telemetry
        if tel is None or self._stop_requested:
            return bool(self._stop_requested)
        tilt = max(abs(tel.roll_deg), abs(tel.pitch_deg))
        limit = self.cfg.safety.max_tilt_deg
        if math.isfinite(tilt) and tilt > limit:
            self._crashed = True
            self._stop_requested = f"tilt {tilt:.0f} deg > {limit:g} deg"
            return True
        return False

    def _landing_step(self, inp: TickInputs) -> Command:
        f = self.cfg.flight
        t = inp.t_s
        self._check_tilt(inp)
        if self._stop_requested:
            stop = self._stop_requested
            reason = stop if self.reason in ("", stop) else f"{self.reason}; then {stop}"
            outcome = Outcome.CRASHED if self._crashed else Outcome.ABORTED
            self._finish(outcome, f"{reason}: motors stopped", t)
            return Command(CommandKind.STOP)
        if not self._land_sent:
            self._land_sent = True
            self._t_land_cmd = t
            return Command(CommandKind.LAND, duration_s=f.land_duration_s)
        elapsed = t - self._t_land_cmd
        tel = inp.telemetry
        down = tel is not None and math.isfinite(tel.z_m) and tel.z_m <= f.landed_height_m
        if (elapsed >= f.land_duration_s and (down or not inp.health.ok)) or (
            elapsed >= f.land_duration_s + f.land_timeout_s
        ):
            outcome = Outcome.LANDED if self._landing_success else Outcome.ABORTED
            self._finish(outcome, self.reason, t)
            return Command(CommandKind.STOP)
        return NOTHING
