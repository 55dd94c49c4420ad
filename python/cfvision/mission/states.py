"""The mission's state machine (thesis Fig. 4.6, extended; docs ARCHITECTURE "Mission").

takeoff -> search (slow yaw sweep, bounded) -> align -> lock (within tolerance for the lock
time) -> approach (servo yaw and lateral while closing to the stand-off; forward only while
yaw and lateral errors are small) -> land -> done. After the marker is found, losing it holds
position (backed away from it first when it was lost close in), then searches again, then lands
after a timeout. Every other exit (low battery, link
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

import math
import statistics
from collections import deque
from collections.abc import Mapping, Sequence
from types import MappingProxyType

from cfvision.frames import body_velocity_from_marker_velocity, yaw_in_marker_from_relative
from cfvision.link.base import Telemetry
from cfvision.mission.config import MissionConfig
from cfvision.mission.handlers import (
    StateHandler,
    _Align,
    _Approach,
    _Final,
    _has_odometry,
    _Hold,
    _Idle,
    _Land,
    _Lock,
    _Research,
    _Search,
    _Takeoff,
    _without_forward,
    turn_to_marker_rad,
)
from cfvision.mission.marker_motion import (
    MarkerMotionEstimator,
    MarkerOnOdometry,
    MarkerVelocity,
    marker_on_odometry,
)
from cfvision.mission.precland import precland_handlers
from cfvision.mission.route import Leg
from cfvision.mission.ticks import (
    CORE_LOOPS,
    FLYING,
    SERVOING,
    Command,
    CommandKind,
    Estimate,
    FrameEvent,
    Outcome,
    State,
    TickInputs,
    Transition,
)
from cfvision.mission.window import ErrorWindow, WindowMedians


class Mission:
    """The state machine. Call `start(t)` once after preflight, then `step` every tick until
    `finished`. `abort(reason, t)` lands from anywhere (Ctrl-C, an exception).

    Each tick: track frames, measurements and battery; let the current state observe the
    inputs; in a flying state, check the exits that apply everywhere (`_safety_exit`); then
    dispatch to the current state's handler (the table in `__init__`)."""

    def __init__(self, config: MissionConfig, legs: Sequence[Leg] = ()) -> None:
        self.cfg = config
        # A route's legs (mission.route), flown in turn; none: the one target of the config.
        self.legs = tuple(legs)
        self.leg = 0
        # Per waypoint reached: leg, marker, time, the estimate there (for the report).
        self.route_log: list[dict[str, float | int | str]] = []
        self._t_waypoint = math.nan  # when the current waypoint was reached (NaN: not yet)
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
        # Precision landing on a floor marker: its converge and descent, and when enabled
        # its own search.
        self._handlers.update(precland_handlers(config.precland.enabled))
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
        # The servo errors of the last moments (the lock and arrival tests judge their median).
        self._window = ErrorWindow(
            keep_s=max(config.align.median_window_s, config.approach.arrive_window_s)
        )
        # The velocity offset (M frame, m/s: forward, lateral) that this tick's integral terms
        # command, NaN when the tick commands none; and the last one commanded in flight. In a
        # steady state it is the opposite of the push it holds against.
        self.wind_comp_M_mps: tuple[float, float] = (math.nan, math.nan)
        self.last_wind_comp_M_mps: tuple[float, float] = (math.nan, math.nan)
        # Where (odometry x, y) the servo began to hold its distance to the marker, while
        # forward motion is not allowed (None: it is, or no odometry).
        self._hold_anchor: tuple[float, float] | None = None
        # While servoing: the velocity last commanded minus the one the odometry measures
        # (odometry frame, m/s), with its time. Held still against a steady push, that is
        # what the push takes; the blind stretch starts its integral from it.
        self._push_samples: deque[tuple[float, float, float]] = deque()
        # A take-off from the landing spot (a recharge cycle) backs away from the marker
        # this far first, at this speed (0: take off and search where it is).
        self.back_off_m = 0.0
        self.back_off_speed_mps = config.recharge.back_off_speed_mps
        # The marker's own motion (odometry frame), fitted from the accepted estimates; since
        # when it has been slow enough to land on (NaN: it is not); its velocity when the
        # landing began, and the fastest it was seen to move.
        self._motion = MarkerMotionEstimator(config.marker_motion.window_s)
        # Where the marker was last seen on the odometry when it was lost (None: no odometry).
        self.lost_at: MarkerOnOdometry | None = None
        self.marker_velocity: MarkerVelocity | None = None
        self._slow_since_s = math.nan
        self.marker_velocity_at_land: MarkerVelocity | None = None
        self.marker_max_speed_mps = math.nan
        self._t_hold_anchor_s = math.nan
        # the drift the last blind stretch's aim moved with (odometry frame, m/s), or None
        self.drift_compensated_O: tuple[float, float] | None = None

    # --- public -------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state is State.DONE

    @property
    def servo_enabled(self) -> bool:
        """Whether the core's loops run on the next frame (the state flies their commands)."""
        return self.state in CORE_LOOPS

    @property
    def forward_enabled(self) -> bool:
        """Whether the core may command forward motion on the next frame."""
        return self._forward_enabled

    @property
    def landing_aim_O(self) -> tuple[float, float]:
        """Where the blind stretch aimed (odometry x, y): the stand-off as vision last placed
        it relative to the marker (NaN: never got there)."""
        final = self._handlers[State.FINAL]
        aim = getattr(final, "aim", (math.nan, math.nan, math.nan))
        return float(aim[0]), float(aim[1])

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
        self.wind_comp_M_mps = (math.nan, math.nan)
        if self.state in (State.PREFLIGHT, State.DONE):
            return self._step_state(inp)
        self._track_frames(inp)
        self._track_measurements(inp)
        self._track_push(inp)
        self._track_marker_motion(inp)
        self._handlers[self.state].observe(inp)
        if self.state in FLYING:
            self._forward_enabled = False  # until a servoing state allows it this tick
            exit_reason = self._safety_exit(inp)
            if exit_reason:
                self._begin_landing(exit_reason, inp.t_s, success=False)
        cmd = self._step_state(inp)
        if all(math.isfinite(v) for v in self.wind_comp_M_mps):
            self.last_wind_comp_M_mps = self.wind_comp_M_mps
        return cmd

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
        if inp.frame is FrameEvent.NEW and inp.estimate is not None:
            self._window.add(inp.t_s, inp.estimate, self.servo_standoff_m)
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

    # --- the route's legs ----------------------------------------------------------------
    @property
    def current_leg(self) -> Leg | None:
        return self.legs[self.leg] if self.legs else None

    @property
    def target_id(self) -> int:
        leg = self.current_leg
        return self.cfg.marker.id if leg is None else leg.marker_id

    @property
    def servo_standoff_m(self) -> float:
        """The vision servo's forward setpoint on this leg."""
        leg = self.current_leg
        return self.cfg.approach.vision_standoff_m if leg is None else leg.servo_standoff_m

    def core_standoff_m(self, t_s: float) -> float:
        """The vision servo's forward setpoint on the next frame: the leg's stand-off, or
        farther (`marker_motion.wait_standoff_m`) while APPROACH holds for a marker that
        moves too fast to land on."""
        standoff = self.servo_standoff_m
        if self.state is State.APPROACH and not self.marker_slow_enough(t_s):
            return max(standoff, self.cfg.marker_motion.wait_standoff_m)
        return standoff

    @property
    def at_waypoint_leg(self) -> bool:
        """A route leg that ends at a waypoint (holds, then flies on) rather than landing."""
        leg = self.current_leg
        return leg is not None and not leg.lands

    def waypoint_arrived(self, inp: TickInputs, est: Estimate) -> Command:
        """APPROACH arrived at a waypoint: keep servoing there for its hold time, then
        re-target to the next leg and search for it (the runner re-targets the core and the
        detector when `leg` changes; the filter starts afresh on the new marker)."""
        leg = self.current_leg
        assert leg is not None
        t = inp.t_s
        if math.isnan(self._t_waypoint):
            self._t_waypoint = t
            self.route_log.append(
                {
                    "leg": leg.index,
                    "marker": leg.marker_id,
                    "t_s": t,
                    "est_forward_m": est.forward_m,
                    "est_lateral_m": est.lateral_m,
                    "est_yaw_deg": math.degrees(est.yaw_rel_rad),
                }
            )
            self.event = (
                f"{leg.name} reached: {est.forward_m:.3f} m in front of marker {leg.marker_id},"
                f" lateral {est.lateral_m:+.3f} m; holding {leg.hold_s:g} s"
            )
        if t - self._t_waypoint < leg.hold_s:
            return self._servo(inp)
        self.leg += 1
        self._t_waypoint = math.nan
        self._t_last_accepted = -math.inf
        self._turn_to_marker_rad = math.nan
        self._window.clear()  # errors against the old marker say nothing of the new one
        self._motion.clear()  # nor does its track on the odometry
        self.marker_velocity = None
        self.lost_at = None
        self._hold_anchor = None
        self._push_samples.clear()
        self._go(State.SEARCH, t, f"{leg.name} held: on to marker {self.target_id}")
        return self._hover()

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
        leg = self.current_leg
        z_m = self.cfg.flight.hover_height_m if leg is None else leg.height_m
        return Command(CommandKind.HOVER, vx, vy, yaw_rate_rad_s, z_m)

    def _sweep(self) -> Command:
        """The search's slow turn, toward the side where the marker was last seen."""
        return self._hover(yaw_rate_rad_s=self._sweep_sign * self.cfg.search.yaw_rate_rad_s)

    def _found(self, inp: TickInputs) -> Command:
        self._go(State.ALIGN, inp.t_s, f"marker {self.target_id} found")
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
        self._window.clear()  # the errors before the loss say nothing of those after it
        self.lost_at = self._motion.latest
        self._motion.clear()  # nor does the marker's track say where it went meanwhile
        self.marker_velocity = None
        self._hold_anchor = None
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
                # with this frame's errors, take out any motion toward the marker (x of M),
                # and hold the distance against a push instead.
                vx_b, vy_b = _without_forward(vx_b, vy_b, est.yaw_rel_rad)
                hx_b, hy_b = self._hold_distance(est, inp.telemetry, inp.t_s)
                vx_b, vy_b = vx_b + hx_b, vy_b + hy_b
            else:
                self._hold_anchor = None
            fx_b, fy_b = self._feed_forward_body(inp.telemetry)
            yaw_rate = est.cmd_yaw_rate_rad_s + self.feed_forward_yaw_rate()
            cmd = self._hover(vx_b + fx_b, vy_b + fy_b, yaw_rate)
            self._last_servo, self._t_last_servo = cmd, inp.t_s
            self.wind_comp_M_mps = (est.offset_forward_mps, est.offset_lateral_mps)
            return cmd
        if inp.t_s - self._t_last_servo <= 2.0 * self.cfg.flight.setpoint_period_s:
            return self._last_servo
        return self._hover()

    def _track_push(self, inp: TickInputs) -> None:
        tel = inp.telemetry
        last = self._last_servo
        if (
            self.state not in SERVOING
            or tel is None
            or not _has_odometry(tel)
            or not (math.isfinite(tel.vx_mps) and math.isfinite(tel.vy_mps))
            or inp.t_s - self._t_last_servo > 2.0 * self.cfg.flight.setpoint_period_s
        ):
            self._push_samples.clear()
            return
        c, s = math.cos(tel.yaw_rad), math.sin(tel.yaw_rad)
        cx = c * last.vx_body_mps - s * last.vy_body_mps
        cy = s * last.vx_body_mps + c * last.vy_body_mps
        self._push_samples.append((inp.t_s, cx - tel.vx_mps, cy - tel.vy_mps))
        while self._push_samples and self._push_samples[0][0] < inp.t_s - self._window.keep_s:
            self._push_samples.popleft()

    def holding_offset_O(self, t_s: float, span_s: float) -> tuple[float, float]:
        """The median over the last `span_s` of the commanded minus the measured velocity
        (odometry frame): the offset that held the vehicle against a steady push; (0, 0)
        without samples."""
        picked = [(x, y) for t, x, y in self._push_samples if t >= t_s - span_s]
        if not picked:
            return 0.0, 0.0
        xs, ys = zip(*picked, strict=True)
        return statistics.median(xs), statistics.median(ys)

    def _hold_distance(
        self, est: Estimate, tel: Telemetry | None, t_s: float
    ) -> tuple[float, float]:
        """The body-frame velocity that flies the odometry's drift along the marker's axis
        (M's x) since the hold began back, limited: without it a steady head or tail wind
        carries the vehicle off while it aligns or waits for the forward gate (at 0.3 m/s
        of wind, about 5 cm/s in the simulator), and it may never make up the loss. Following
        a moving marker, the place held moves with it."""
        a = self.cfg.align
        if tel is None or a.hold_gain_per_s == 0.0 or not _has_odometry(tel):
            self._hold_anchor = None
            return 0.0, 0.0
        if self._hold_anchor is None:
            self._hold_anchor = (tel.x_m, tel.y_m)
            self._t_hold_anchor_s = t_s
        ff = self.feed_forward_O()
        if ff != (0.0, 0.0):
            dt = max(t_s - self._t_hold_anchor_s, 0.0)
            ax, ay = self._hold_anchor
            self._hold_anchor = (ax + ff[0] * dt, ay + ff[1] * dt)
        self._t_hold_anchor_s = t_s
        # M's x axis in the odometry frame: the body's heading is yaw_rel + pi in M and
        # tel.yaw in the odometry frame
        axis = tel.yaw_rad - yaw_in_marker_from_relative(est.yaw_rel_rad)
        drift_m = math.cos(axis) * (tel.x_m - self._hold_anchor[0]) + math.sin(axis) * (
            tel.y_m - self._hold_anchor[1]
        )
        vx_M = max(-a.hold_speed_mps, min(a.hold_speed_mps, -a.hold_gain_per_s * drift_m))
        return body_velocity_from_marker_velocity(vx_M, 0.0, est.yaw_rel_rad)

    # --- a moving marker ----------------------------------------------------------------
    def _track_marker_motion(self, inp: TickInputs) -> None:
        """Fits the marker's track on the odometry from each accepted estimate, and keeps
        since when it has been slow enough to land on. Without odometry the mission cannot
        tell, and the marker counts as still; with it, not before the fit says so (the
        window refills after the marker was lost)."""
        est, tel = inp.estimate, inp.telemetry
        if inp.accepted and inp.frame is FrameEvent.NEW and est is not None and tel is not None:
            placement = marker_on_odometry(inp.t_s, est, tel)
            if placement is not None:
                self._motion.add(placement)
                self.marker_velocity = self._motion.velocity()
                v = self.marker_velocity
                if v is not None and not (v.speed_mps <= self.marker_max_speed_mps):
                    self.marker_max_speed_mps = v.speed_mps
        v = self.marker_velocity
        pending = v is None and tel is not None and _has_odometry(tel)
        if not pending and (v is None or v.speed_mps <= self.cfg.marker_motion.land_speed_mps):
            if math.isnan(self._slow_since_s):
                self._slow_since_s = inp.t_s
        else:
            self._slow_since_s = math.nan

    def marker_slow_enough(self, t_s: float) -> bool:
        """Whether the landing may begin: the marker stopped (wait mode) or slow enough to
        follow (follow mode) for `marker_motion.settle_s`."""
        return t_s - self._slow_since_s >= self.cfg.marker_motion.settle_s

    def feed_forward_O(self) -> tuple[float, float]:
        """The marker's velocity the setpoints add (odometry frame): in follow mode, once it
        moves faster than `still_speed_mps`, limited to `follow_max_speed_mps`."""
        mm = self.cfg.marker_motion
        v = self.marker_velocity
        if not mm.follows or v is None or v.speed_mps <= mm.still_speed_mps:
            return 0.0, 0.0
        scale = min(1.0, mm.follow_max_speed_mps / v.speed_mps)
        return v.vx_mps * scale, v.vy_mps * scale

    def drift_O(self) -> tuple[float, float] | None:
        """The flow deck's drift as the mission estimates it (odometry frame, m/s): the
        apparent velocity of a marker taken as still (at most `still_speed_mps`), which is
        the odometry's own drift under a marker that does not move. None while the marker's
        velocity is unknown, faster, or fed forward (a marker on the move)."""
        mm = self.cfg.marker_motion
        v = self.marker_velocity
        if v is None or v.speed_mps > mm.still_speed_mps or self.feed_forward_O() != (0.0, 0.0):
            return None
        return v.vx_mps, v.vy_mps

    def feed_forward_yaw_rate(self) -> float:
        """The marker's turn rate the setpoints add, whenever its velocity is fed forward."""
        v = self.marker_velocity
        if v is None or self.feed_forward_O() == (0.0, 0.0):
            return 0.0
        return v.yaw_rate_rad_s

    def _feed_forward_body(self, tel: Telemetry | None) -> tuple[float, float]:
        fx, fy = self.feed_forward_O()
        if (fx, fy) == (0.0, 0.0) or tel is None or not math.isfinite(tel.yaw_rad):
            return 0.0, 0.0
        c, s = math.cos(tel.yaw_rad), math.sin(tel.yaw_rad)
        return c * fx + s * fy, -s * fx + c * fy

    def _errors(self, est: Estimate) -> tuple[float, float, float]:
        """(|yaw error| rad, |lateral error| m, forward error m) of the vision servo, whose
        forward setpoint is where the blind stretch begins."""
        return (
            abs(est.yaw_rel_rad),
            abs(est.lateral_m),
            est.forward_m - self.servo_standoff_m,
        )

    def medians(self, t_s: float, span_s: float) -> WindowMedians | None:
        """The medians of the servo errors over the last `span_s` (None: too few yet)."""
        return self._window.medians(t_s, span_s)

    def _align_tolerances(self, est: Estimate) -> tuple[float, float]:
        """(yaw rad, lateral m): the alignment tolerances at the estimate's distance."""
        a = self.cfg.align
        d = max(est.forward_m, 0.0)
        return a.yaw_tol_rad + a.yaw_tol_per_m_rad * d, a.lateral_tol_m + a.lateral_tol_per_m * d

    def _within_align(self, est: Estimate, t_s: float, factor: float = 1.0) -> bool | None:
        """Yaw and lateral within the alignment tolerances (which grow with distance), judged
        on the errors' medians over the align window; None while the window is too short to
        judge."""
        med = self.medians(t_s, self.cfg.align.median_window_s)
        if med is None:
            return None
        yaw_tol, lat_tol = self._align_tolerances(est)
        return abs(med.yaw_rad) <= factor * yaw_tol and abs(med.lateral_m) <= factor * lat_tol

    def _misalignment(self, est: Estimate, t_s: float) -> str:
        """Why the alignment does not hold, in words (for the reason of an abort)."""
        med = self.medians(t_s, self.cfg.align.median_window_s)
        if med is None:
            return "no steady view of the marker"
        yaw_tol, lat_tol = self._align_tolerances(est)
        return (
            f"median yaw error {math.degrees(med.yaw_rad):+.1f} deg (tolerance"
            f" {math.degrees(yaw_tol):.1f}), lateral {100 * med.lateral_m:+.1f} cm"
            f" (tolerance {100 * lat_tol:.1f})"
        )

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
        self.marker_velocity_at_land = self.marker_velocity
        self._go(State.LAND, t_s, reason)
        self._land.success = success
