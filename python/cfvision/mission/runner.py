"""The per-tick loop: one tick per new camera frame, and a setpoint at least every
`flight.setpoint_period_s` even when no frame arrives.

A tick takes the newest frame from the feed (never an old one, never one twice), checks it
(corrupt, frozen), finds the marker, asks the core for the filtered pose predicted to the
moment the setpoint will be sent (the measurement is stamped with the frame's capture time, so
the video latency is compensated), lets the state machine choose the command, sends it, and
hands a log row to the background writer. Nothing in a tick waits on I/O except the feed's
bounded wait for the next frame.

Time comes only from the injected clock, frames only from the feed, the vehicle only through
the Link: over cflib in real time the clock is `time.monotonic` and the feed the capture slot.
A lockstep simulator plugs in without touching this file: its feed's `wait` advances
the simulated world to the next frame (or the setpoint deadline) and its clock returns the
simulated time of the tick's start plus the real processing time spent since, so a slower
backend sees the latency it causes. It may drive `preflight`, `tick` and `finish` itself.
"""

from __future__ import annotations

import gc
import logging
import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cfvision.camera.slot import Frame, FrameCounts
from cfvision.link.base import Clock, Link, LinkError, LinkHealth, Telemetry
from cfvision.mission.config import MissionConfig
from cfvision.mission.pipeline import Core, CoreResult, Detector, Sighting
from cfvision.mission.route import Leg
from cfvision.mission.sinks import FrameSink, Overlay, TickSink
from cfvision.mission.states import (
    Command,
    CommandKind,
    Estimate,
    FrameEvent,
    Mission,
    Outcome,
    State,
    TickInputs,
)

# The landing reason of a Ctrl-C (KeyboardInterrupt) with no message of its own.
INTERRUPTED_BY_USER = "interrupted by the user (Ctrl-C)"

log = logging.getLogger(__name__)

# After this many exceptions in a row the loop stops trying and cuts the motors.
MAX_CONSECUTIVE_ERRORS = 3
# A frame whose sampled pixels span fewer grey levels than this is blank (a dead camera).
BLANK_SPAN_LEVELS = 3
BLANK_SAMPLE_STEP = 8
# Mean absolute difference of horizontally adjacent pixels above which a frame is noise (a
# camera image, even a noisy one, is mostly smooth; a broken capture or snow is not).
GARBAGE_MEAN_DIFF_LEVELS = 40.0
GARBAGE_SAMPLE_ROWS = 16
# A frame whose last rows are one flat value never arrived in full (truncated transfer).
TRUNCATED_ROWS = 4
# Weight of the newest sample in the running estimate of the core's cost (for prediction).
COST_EWMA = 0.1
# The least step between the times the core is asked to predict to (it wants them strictly
# increasing; a clock may stand still, e.g. a simulator's while its world catches up).
PREDICT_STEP_S = 1e-6


class FrameFeed(Protocol):
    def wait(self, timeout_s: float) -> Frame | None:
        """The newest untaken frame, waiting at most `timeout_s`."""
        ...

    def counts(self) -> FrameCounts: ...


@dataclass(frozen=True)
class Status:
    """For a live one-line display."""

    t_s: float
    state: str
    distance_m: float
    rate_hz: float
    battery_v: float


@dataclass
class LoopStats:
    frame_ticks: list[float] = field(default_factory=list)  # arrival times of processed frames
    latency_s: list[float] = field(default_factory=list)  # arrival -> setpoint sent
    video_latency_s: list[float] = field(default_factory=list)  # exposure -> arrival
    send_times: list[float] = field(default_factory=list)  # hover setpoints streamed
    processed: int = 0
    detected: int = 0
    duplicates: int = 0
    ticks: int = 0
    idle_s: float = 0.0  # waited landed between missions (`--cycles`): not loop time

    def summary(self) -> dict[str, float]:
        def pct(values: Sequence[float], q: float, scale: float = 1000.0) -> float:
            return float(np.percentile(values, q) * scale) if values else math.nan

        intervals = np.diff(self.frame_ticks) if len(self.frame_ticks) > 1 else np.array([])
        intervals = intervals[intervals > 0.0]
        span = self.frame_ticks[-1] - self.frame_ticks[0] if len(self.frame_ticks) > 1 else 0.0
        span -= self.idle_s
        return {
            "rate_hz_mean": (len(self.frame_ticks) - 1) / span if span > 0 else math.nan,
            "rate_hz_p5": float(1.0 / np.percentile(intervals, 95)) if intervals.size else math.nan,
            "latency_ms_p50": pct(self.latency_s, 50),
            "latency_ms_p99": pct(self.latency_s, 99),
            "video_latency_ms": pct(self.video_latency_s, 50),
        }

    def max_setpoint_gap_s(self) -> float:
        if len(self.send_times) < 2:
            return math.nan
        return float(np.max(np.diff(self.send_times)))


@dataclass
class MissionResult:
    outcome: Outcome
    reason: str
    duration_s: float
    transitions: list[dict[str, Any]]
    loop: dict[str, float]
    frames: dict[str, int]
    max_setpoint_gap_s: float
    log_rows: int
    # the last velocity offset the integral terms commanded in flight (M frame, m/s; NaN:
    # none): the estimate of the steady push the vehicle held against
    wind_comp_M_mps: tuple[float, float] = (math.nan, math.nan)
    # `cfvision fly --cycles`: one entry per landing (cycle, attempt, landing error, charge
    # time, retries); empty for a single mission
    cycles: list[dict[str, Any]] = field(default_factory=list)
    # the marker's own motion as the mission estimated it (marker_motion.py), or None
    marker_motion: dict[str, Any] | None = None
    # a route's waypoints reached (Mission.route_log); empty without a route
    route: list[dict[str, Any]] = field(default_factory=list)


class MissionRunner:
    """Runs one mission: `run()` = `preflight()`, `tick()` until it returns False, `finish()`."""

    def __init__(
        self,
        config: MissionConfig,
        link: Link,
        feed: FrameFeed,
        detector: Detector,
        core: Core,
        clock: Clock,
        *,
        image_size: tuple[int, int] | None = None,
        flight_log: TickSink | None = None,
        recorder: FrameSink | None = None,
        on_status: Callable[[Status], None] | None = None,
        preflight_problems: Sequence[str] = (),
        legs: Sequence[Leg] = (),
        on_leg: Callable[[Leg], None] | None = None,
        on_waypoint: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.cfg = config
        self.link = link
        self.feed = feed
        self.detector = detector
        self.core = core
        self.clock = clock
        self.image_size = image_size
        self.flight_log = flight_log
        self.recorder = recorder
        self.on_status = on_status
        self.preflight_problems = list(preflight_problems)
        self.mission = Mission(config, legs)
        # Called with the new leg when a route's mission flies on to its next waypoint
        # (re-targets the core and the detector); the first leg is the config's target.
        self.on_leg = on_leg
        self._leg = 0
        # Called with each waypoint's entry of Mission.route_log as it is reached (the
        # simulator adds its ground truth there).
        self.on_waypoint = on_waypoint
        self.stats = LoopStats()
        self._t0 = clock.now_s()
        self._t_last_send = -math.inf
        self._last_seq = -1
        self._prev_image: np.ndarray[Any, Any] | None = None
        self._last_estimate: Estimate | None = None
        self._core_cost_s = 0.0
        self._t_predict_s = -math.inf
        self._errors = 0
        self._t_end = math.nan
        self.cycle = 1  # the mission cycle (`cfvision fly --cycles`), in the log
        self._retaking_off = False  # a mission after the first: take off from the landing
        self.on_new_mission: Callable[[Mission], None] | None = None

    def new_cycle(self, count: bool = True) -> None:
        """Starts the mission again from take-off on the same link and camera (the vehicle
        rests landed, motors off): a fresh state machine and core; the loop statistics and
        the log go on. `count`: a new cycle (False: another attempt of this one)."""
        self.cycle += int(count)
        self._retaking_off = True
        self.mission = Mission(self.cfg)
        self.mission.back_off_m = self.cfg.recharge.back_off_m
        reset = getattr(self.core, "reset", None)
        if callable(reset):
            reset()
        self._t_last_send = -math.inf
        self._prev_image = None
        self._last_estimate = None
        self._t_predict_s = -math.inf
        self._errors = 0
        if self.on_new_mission is not None:
            self.on_new_mission(self.mission)
        self.mission.start(self._t())

    def mission_time_s(self) -> float:
        """Seconds since the first mission started (the log's t_s)."""
        return self._t()

    # --- preflight ----------------------------------------------------------------------
    def preflight(self) -> bool:
        """Checks everything before take-off; on failure the mission ends, never flown."""
        try:
            reason = self._preflight()
        except KeyboardInterrupt as exc:  # a FlightInterrupt names its signal
            reason = str(exc) or INTERRUPTED_BY_USER
        if reason:
            self.mission.refuse(reason, self._t())
            self.stats.ticks += 1  # the refusal is the one row of a flight that never flew
            self._log_tick(None, FrameEvent.NONE, None, None, None, None, LinkHealth(False))
            return False
        self.mission.start(self._t())
        return True

    def _preflight(self) -> str:
        if self.preflight_problems:
            return "; ".join(self.preflight_problems)
        s = self.cfg.safety
        try:
            self.link.connect(self.cfg.link.connect_timeout_s)
            pf = self.link.preflight(self.cfg.link.preflight_timeout_s)
        except LinkError as exc:
            return str(exc)
        if not pf.link_alive:
            return "link: no telemetry"
        if not pf.flow_deck:
            return "no flow deck (deck.bcFlow2 is 0): cannot hold height and position"
        if not pf.battery_v >= s.battery_min_takeoff_v:
            return f"battery {pf.battery_v:.2f} V < {s.battery_min_takeoff_v:g} V"
        # The camera must deliver a usable frame before anything flies.
        deadline = self.clock.now_s() + self.cfg.link.preflight_timeout_s
        problem = "no frame"
        while self.clock.now_s() < deadline:
            frame = self.feed.wait(min(0.1, max(0.0, deadline - self.clock.now_s())))
            if frame is None:
                continue
            event, why = self._check_frame(frame)
            if event is FrameEvent.NEW:
                return ""
            problem = why or event.value
        return f"camera: {problem} within {self.cfg.link.preflight_timeout_s:g} s"

    # --- the loop -----------------------------------------------------------------------
    def run(self) -> MissionResult:
        """Preflight, ticks until the mission is over, finish. Everything allocated so far is
        frozen out of the garbage collector meanwhile: a full collection over a large heap (a
        test process, a long session) can stall every thread for over 100 ms, longer than the
        setpoint deadline (and lockstep flights would be charged the pause)."""
        gc.collect()
        gc.freeze()
        try:
            if self.preflight():
                while self.tick():
                    pass
        finally:
            gc.unfreeze()
        return self.finish()

    def tick(self) -> bool:
        """One tick; False once the mission is over."""
        if self.mission.finished:
            return False
        try:
            timeout = self._t_last_send + self.cfg.flight.setpoint_period_s - self.clock.now_s()
            frame = self.feed.wait(max(0.0, timeout))
            self._tick(frame)
            self._errors = 0
        except KeyboardInterrupt as exc:  # a FlightInterrupt names its signal
            self.mission.abort(str(exc) or INTERRUPTED_BY_USER, self._t())
        except Exception as exc:
            self._errors += 1
            log.error("tick failed:\n%s", traceback.format_exc())
            reason = f"exception: {type(exc).__name__}: {exc}"
            if self._errors >= MAX_CONSECUTIVE_ERRORS:
                self._give_up(reason)
            else:
                self.mission.abort(reason, self._t())
        return not self.mission.finished

    def _give_up(self, reason: str) -> None:
        try:
            self.link.stop_motors()
        except Exception as exc:  # the link is what is failing; the watchdog will cut them
            log.error("stop_motors: %s", exc)
        self.mission.give_up(f"{reason} (repeatedly): motors stopped", self._t())

    def _t(self) -> float:
        return self.clock.now_s() - self._t0

    def _check_frame(self, frame: Frame) -> tuple[FrameEvent, str]:
        img = frame.image
        if frame.corrupt:
            return FrameEvent.CORRUPT, frame.corrupt
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 2:
            shape = getattr(img, "shape", None)
            return FrameEvent.CORRUPT, f"not a gray uint8 image ({shape})"
        h, w = img.shape
        if self.image_size is not None and (w, h) != tuple(self.image_size):
            ew, eh = self.image_size
            return FrameEvent.CORRUPT, f"size {w}x{h}, expected {ew}x{eh}"
        sample = img[::BLANK_SAMPLE_STEP, ::BLANK_SAMPLE_STEP]
        if sample.size == 0 or int(sample.max()) - int(sample.min()) < BLANK_SPAN_LEVELS:
            return FrameEvent.CORRUPT, "blank frame"
        rows = img[:: max(1, h // GARBAGE_SAMPLE_ROWS)].astype(np.int16)
        if float(np.abs(np.diff(rows, axis=1)).mean()) > GARBAGE_MEAN_DIFF_LEVELS:
            return FrameEvent.CORRUPT, "noise, no picture"
        tail = img[-TRUNCATED_ROWS:]
        if h > 2 * TRUNCATED_ROWS and int(tail.max()) == int(tail.min()):
            return FrameEvent.CORRUPT, "truncated frame"
        prev, self._prev_image = self._prev_image, img
        if prev is not None and prev.shape == img.shape and np.array_equal(prev, img):
            return FrameEvent.FROZEN, "identical to the previous frame"
        return FrameEvent.NEW, ""

    def _tick(self, frame: Frame | None) -> None:
        m = self.mission
        t_start = self.clock.now_s()
        self.stats.ticks += 1
        event, problem = FrameEvent.NONE, ""
        sighting: Sighting | None = None
        result: CoreResult | None = None
        if frame is not None:
            if frame.seq <= self._last_seq:
                self.stats.duplicates += 1
            self._last_seq = max(self._last_seq, frame.seq)
            event, problem = self._check_frame(frame)
        if event is FrameEvent.NEW and m.state not in (State.LAND, State.DONE):
            assert frame is not None
            sighting = self.detector.locate(frame.image)
            t_core = self.clock.now_s()
            # predicted to when the setpoint goes out
            self._t_predict_s = max(t_core + self._core_cost_s, self._t_predict_s + PREDICT_STEP_S)
            result = self.core.process(
                None if sighting is None else sighting.corners_px,
                frame.t_capture_s,
                self._t_predict_s,
                m.forward_enabled,
                () if sighting is None else sighting.others,
                servo=m.servo_enabled,
                standoff_m=m.core_standoff_m(self._t()),
            )
            cost = self.clock.now_s() - t_core
            self._core_cost_s += COST_EWMA * (cost - self._core_cost_s)
            self.stats.processed += 1
            self.stats.detected += sighting is not None
            if result.estimate is not None:
                self._last_estimate = result.estimate
        telemetry = self.link.telemetry()
        health = self.link.health()
        inputs = TickInputs(
            t_s=self._t(),
            frame=event,
            detected=self._detected(sighting, result),
            accepted=bool(result and result.accepted),
            estimate=result.estimate if result is not None else self._last_estimate,
            filter_lost=bool(result.lost) if result is not None else False,
            frame_problem=problem,
            telemetry=telemetry,
            health=health,
        )
        reached = len(m.route_log)
        command = m.step(inputs)
        if self.on_waypoint is not None and len(m.route_log) > reached:
            self.on_waypoint(m.route_log[-1])
        if m.leg != self._leg:
            self._leg = m.leg
            self._last_estimate = None  # relative to the marker of the leg before
            leg = m.current_leg
            if self.on_leg is not None and leg is not None:
                self.on_leg(leg)
        self._execute(command)
        t_sent = self.clock.now_s()
        if command.kind is not CommandKind.NOTHING:
            self._t_last_send = t_sent
        if command.kind is CommandKind.HOVER:
            self.stats.send_times.append(t_sent)
        else:
            # The high-level commander flies on board: only the tick deadline matters.
            self._t_last_send = max(self._t_last_send, t_start)
        if frame is not None and result is not None:
            self.stats.frame_ticks.append(frame.t_arrival_s)
            self.stats.latency_s.append(t_sent - frame.t_arrival_s)
            self.stats.video_latency_s.append(frame.latency_s)
        self._log_tick(
            frame, event, sighting, result, command, telemetry, health, t_sent, t_sent - t_start
        )
        if self.recorder is not None and frame is not None and event is FrameEvent.NEW:
            est = inputs.estimate
            self.recorder.submit(
                frame.image,
                Overlay(
                    m.state.value,
                    inputs.t_s,
                    None if sighting is None else sighting.corners_px,
                    est.forward_m if est else math.nan,
                    math.degrees(est.yaw_rel_rad) if est else math.nan,
                    est.lateral_m if est else math.nan,
                    telemetry.battery_v if telemetry else math.nan,
                ),
            )
        if self.on_status is not None:
            est = inputs.estimate
            self.on_status(
                Status(
                    inputs.t_s,
                    m.state.value,
                    est.forward_m if est is not None else math.nan,
                    self._recent_rate_hz(),
                    m.battery_mean_v(),
                )
            )

    def _detected(self, sighting: Sighting | None, result: CoreResult | None) -> bool:
        """A marker seen. On a route, only markers that gave a pose count: the legs rely on
        every mapped marker in view, and a sighting the core cannot use is not a find."""
        if not self.mission.legs:
            return sighting is not None
        return result is not None and result.measured is not None

    def _recent_rate_hz(self, n: int = 30) -> float:
        ticks = self.stats.frame_ticks[-n:]
        if len(ticks) < 2 or ticks[-1] <= ticks[0]:
            return math.nan
        return (len(ticks) - 1) / (ticks[-1] - ticks[0])

    def _execute(self, cmd: Command) -> None:
        k = cmd.kind
        if k is CommandKind.HOVER:
            self.link.send_hover(cmd.vx_body_mps, cmd.vy_body_mps, cmd.yaw_rate_rad_s, cmd.z_m)
        elif k is CommandKind.TAKEOFF:
            if not self._retaking_off:
                self.link.take_off(cmd.z_m, cmd.duration_s)
            else:  # from where it landed: keep the estimate (see CflibLink.take_off)
                self.link.take_off(cmd.z_m, cmd.duration_s, reset_estimate=False)
        elif k is CommandKind.LAND:
            self.link.land(cmd.duration_s)
        elif k is CommandKind.STOP:
            self.link.stop_motors()

    def _log_tick(
        self,
        frame: Frame | None,
        event: FrameEvent,
        sighting: Sighting | None,
        result: CoreResult | None,
        command: Command | None,
        telemetry: Telemetry | None,
        health: LinkHealth,
        t_sent: float = math.nan,
        processing_s: float = math.nan,
    ) -> None:
        if self.flight_log is None:
            return
        t0 = self._t0
        row: dict[str, Any] = {
            "tick": self.stats.ticks,
            "t_s": self._t(),
            "state": self.mission.state.value,
            "event": self.mission.event,
            "telemetry_age_s": health.telemetry_age_s,
            "cycle": self.cycle,
        }
        if frame is not None:
            row.update(
                frame_seq=frame.seq,
                t_capture_s=frame.t_capture_s - t0,
                t_arrival_s=frame.t_arrival_s - t0,
                video_latency_ms=1000.0 * frame.latency_s,
                loop_latency_ms=1000.0 * (t_sent - frame.t_arrival_s),
            )
        if event is not FrameEvent.NONE:
            row["detected"] = sighting is not None
            if sighting is not None:
                row["quality"] = sighting.quality
                if sighting.candidates > 1 and sighting.centre_px is not None:
                    # Several markers of the target id: which one was flown to.
                    row["candidates"] = sighting.candidates
                    row["chosen_x_px"], row["chosen_y_px"] = sighting.centre_px
        if result is not None:
            row["processing_ms"] = 1000.0 * processing_s
        if result is not None:
            if result.measured is not None:
                mm = result.measured
                row.update(
                    meas_yaw_rad=mm.yaw_rel_rad,
                    meas_lateral_m=mm.lateral_m,
                    meas_forward_m=mm.forward_m,
                    meas_up_m=mm.up_m,
                )
            est = result.estimate
            if est is not None:
                row.update(
                    est_yaw_rad=est.yaw_rel_rad,
                    est_lateral_m=est.lateral_m,
                    est_forward_m=est.forward_m,
                    est_up_m=est.up_m,
                    est_yaw_rate_rad_s=est.yaw_rate_rad_s,
                    est_lateral_mps=est.lateral_mps,
                    est_forward_mps=est.forward_mps,
                    est_up_mps=result.up_mps,
                )
            row.update(
                nis=result.nis,
                accepted=result.accepted,
                lost=result.lost,
                ambiguous=result.ambiguous,
                reprojection_px=result.reprojection_px,
                markers_used=result.markers_used,
            )
            for loop in ("yaw", "lateral", "forward"):
                if loop in result.pid:
                    p, i, d = result.pid[loop]
                    row.update({f"pid_{loop}_p": p, f"pid_{loop}_i": i, f"pid_{loop}_d": d})
            row["forward_enabled"] = self.mission.forward_enabled
        if command is not None and command.kind is not CommandKind.NOTHING:
            row["t_send_s"] = t_sent - t0
            if command.kind is CommandKind.HOVER:
                # The log's angles are in degrees, as the firmware's own logs are.
                row.update(
                    cmd_vx_body_mps=command.vx_body_mps,
                    cmd_vy_body_mps=command.vy_body_mps,
                    cmd_yaw_rate_deg_s=math.degrees(command.yaw_rate_rad_s),
                    cmd_z_m=command.z_m,
                )
            elif command.kind is CommandKind.TAKEOFF:
                row["cmd_z_m"] = command.z_m
        wind_vx, wind_vy = self.mission.wind_comp_M_mps
        row.update(wind_comp_vx_M_mps=wind_vx, wind_comp_vy_M_mps=wind_vy)
        mv = self.mission.marker_velocity
        if mv is not None:
            row.update(
                marker_vx_O_mps=mv.vx_mps,
                marker_vy_O_mps=mv.vy_mps,
                marker_yaw_rate_deg_s=math.degrees(mv.yaw_rate_rad_s),
            )
        drift = self.mission.drift_O()
        if drift is not None:
            row.update(drift_vx_O_mps=drift[0], drift_vy_O_mps=drift[1])
        leg = self.mission.current_leg
        if leg is not None:
            row.update(leg=leg.index, leg_marker=leg.marker_id)
        if telemetry is not None:
            row.update(
                battery_v=telemetry.battery_v,
                roll_deg=math.degrees(telemetry.roll_rad),
                pitch_deg=math.degrees(telemetry.pitch_rad),
                yaw_deg=math.degrees(telemetry.yaw_rad),
                odo_x_m=telemetry.x_m,
                odo_y_m=telemetry.y_m,
                odo_z_m=telemetry.z_m,
                pm_state=telemetry.pm_state,
            )
        self.flight_log.write(row)

    def log_row(self, row: dict[str, Any]) -> None:
        """A row of the loop's own (the recharge wait), numbered as the ticks are."""
        if self.flight_log is None:
            return
        self.stats.ticks += 1
        self.flight_log.write(
            {"tick": self.stats.ticks, "t_s": self._t(), "cycle": self.cycle, **row}
        )

    # --- the end ------------------------------------------------------------------------
    def finish(self) -> MissionResult:
        m = self.mission
        if not m.finished:
            self._give_up("loop ended early")
        try:
            self.link.close()
        except Exception as exc:  # already down; nothing more to do with it
            log.debug("close: %s", exc)
        counts = self.feed.counts()
        assert m.outcome is not None
        return MissionResult(
            outcome=m.outcome,
            reason=m.reason,
            duration_s=self._t(),
            transitions=transition_dicts(m),
            loop=self.stats.summary(),
            frames={
                "received": counts.received,
                "processed": self.stats.processed,
                "detected": self.stats.detected,
                "dropped": counts.dropped,
                "repeated": self.stats.duplicates,
            },
            max_setpoint_gap_s=self.stats.max_setpoint_gap_s(),
            log_rows=self.stats.ticks,
            wind_comp_M_mps=m.last_wind_comp_M_mps,
            marker_motion=marker_motion_dict(m),
            route=[dict(r) for r in m.route_log],
        )


def transition_dicts(mission: Mission) -> list[dict[str, Any]]:
    """The mission's transitions as the summary lists them."""
    return [
        {"t_s": tr.t_s, "from": tr.from_state.value, "to": tr.to_state.value, "reason": tr.reason}
        for tr in mission.transitions
    ]


def marker_motion_dict(m: Mission) -> dict[str, Any] | None:
    """The marker's estimated motion (odometry frame) when the landing began (else the
    latest), the fastest it was seen to move, and the mode flown; None if never estimated."""
    v = m.marker_velocity_at_land if m.marker_velocity_at_land is not None else m.marker_velocity
    if v is None and not math.isfinite(m.marker_max_speed_mps):
        return None
    out: dict[str, Any] = {"mode": m.cfg.marker_motion.mode, "frame": "odometry"}
    if v is not None:
        out.update(
            t_s=v.t_s,
            vx_mps=v.vx_mps,
            vy_mps=v.vy_mps,
            speed_mps=v.speed_mps,
            yaw_rate_deg_s=math.degrees(v.yaw_rate_rad_s),
        )
    out["max_speed_mps"] = m.marker_max_speed_mps
    # a still marker's apparent motion is the odometry's drift: what the blind stretch's aim
    # moved with (None: not compensated)
    drift = m.drift_compensated_O
    out["drift_compensated"] = None if drift is None else {
        "vx_mps": drift[0], "vy_mps": drift[1], "m_per_min": 60.0 * math.hypot(*drift)
    }  # fmt: skip
    return out
