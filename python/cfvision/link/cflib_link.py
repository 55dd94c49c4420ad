"""`Link` over cflib: radio://, usb:// and udp:// (the built-in simulator) with the same code.

Telemetry arrives through asynchronous `LogConfig` callbacks on cflib's receive thread and is
kept as one latest snapshot; the control thread only reads it (never a `SyncLogger` per tick,
the thesis's main source of delay). Link loss is noticed two ways: cflib's `connection_lost`
(socket or radio error) and log data older than `stale_s` (a link that is up but silent, which
the UDP driver never reports).

Nothing the control thread calls blocks on I/O. cflib's `Crazyflie.send_packet` holds a send
lock and, on a Crazyradio, may wait up to 2 s for room in its queue; with cflib 0.1.34 a send
error on its latency-ping thread ran the link-error path on that thread, which died joining
itself and kept the lock forever (`_stop_pings_safely` mends that). So every command goes
through one sender thread: `send_hover` only stores the newest setpoint in a one-slot mailbox
(an older unsent one is dropped: only the newest matters) and returns; take-off, landing and the
motor stop are queued in order and the caller waits for them at most `command_wait_s`. The stop
pre-empts everything still queued. A call stuck inside cflib for longer than `send_timeout_s`
marks the link unhealthy, and the mission's exits (land, or stop the motors) take over.

The sender keeps time on the link's clock (the mission's: real time in a real flight, the
simulator's in a simulated one, so its keep-alive and stuck limits are in the vehicle's time
like the firmware's watchdog). It sleeps on a condition variable in real seconds, which is
right for any clock that runs no faster than real time; a clock with a `wait(cond, timeout_s)`
method (a test's manual clock) does the sleeping itself.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from cfvision.link.base import (
    Clock,
    LinkError,
    LinkHealth,
    Preflight,
    Telemetry,
    hover_setpoint,
)

log = logging.getLogger(__name__)

SCHEMES = ("radio://", "usb://", "udp://")

# Two log blocks of float32 values (each at most 26 bytes of payload: 6 floats).
# name in the firmware TOC -> Telemetry field
FAST_BLOCK = {
    "pm.vbat": "battery_v",
    "stabilizer.roll": "roll_rad",
    "stabilizer.pitch": "pitch_rad",
    "stabilizer.yaw": "yaw_rad",
    "stateEstimate.z": "z_m",
}
POSE_BLOCK = {
    "stateEstimate.x": "x_m",
    "stateEstimate.y": "y_m",
    "stateEstimate.vx": "vx_mps",
    "stateEstimate.vy": "vy_mps",
    "stateEstimate.vz": "vz_mps",
}
# The power monitor, for a mission that waits on a charger (three values, as floats).
POWER_BLOCK = {
    "pm.state": "pm_state",
    "pm.batteryLevel": "battery_level_percent",
    "pm.chargeCurrent": "charge_current_a",
}
# The firmware logs the attitude in degrees (stabilizer.c); Telemetry holds radians.
DEGREE_VARIABLES = frozenset({"stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw"})

FLOW_DECK_PARAM = "deck.bcFlow2"
RESET_ESTIMATOR_PARAM = "kalman.resetEstimation"
# Poll period while waiting for the first telemetry in preflight (not on the control path).
PREFLIGHT_POLL_S = 0.01
# How long take_off/land/stop_motors wait for the sender to hand their packets to cflib.
COMMAND_WAIT_S = 0.1
# A cflib call blocked this long means the link is stuck (the firmware's commander watchdog
# levels the vehicle after 0.5 s without setpoints: the mission must land before that).
SEND_TIMEOUT_S = 0.3
# How long close() lets the sender finish what is queued (a final stop) before closing.
CLOSE_WAIT_S = 0.5
# ...and for cflib's close_link (a last setpoint, the link's threads joined).
CLOSE_LINK_WAIT_S = 2.0
# While hovering, the sender repeats a hold setpoint (zero velocity and yaw rate, the last
# height) when the control thread has sent nothing for this long, so a slow tick (a long
# detection, a garbage-collector pause) never leaves the commander without setpoints ...
KEEPALIVE_S = 0.1
# ... but only this long after the last fresh setpoint: a control thread that has stopped
# for good lets the firmware's watchdog level the vehicle out and then stop it.
KEEPALIVE_LIMIT_S = 0.45


def telemetry_from_log(t_s: float, values: Mapping[str, float]) -> Telemetry:
    """Telemetry from the latest values of the log variables (absent ones stay NaN)."""
    fields = {
        attr: math.radians(float(values[name])) if name in DEGREE_VARIABLES else float(values[name])
        for block in (FAST_BLOCK, POSE_BLOCK, POWER_BLOCK)
        for name, attr in block.items()
        if name in values
    }
    return Telemetry(t_s=t_s, **fields)


@dataclass
class _Job:
    """One queued high-level command for the sender thread."""

    name: str
    run: Callable[[Any], None]
    done: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None


_drivers_lock = threading.Lock()
_drivers_ready = False


def _init_drivers() -> None:
    # cflib appends its driver classes on every call: initialise once per process.
    global _drivers_ready
    with _drivers_lock:
        if not _drivers_ready:
            import cflib.crtp

            cflib.crtp.init_drivers()
            _drivers_ready = True


class MonotonicClock:
    """Real time (time.monotonic), the clock of a real-time flight."""

    def now_s(self) -> float:
        return time.monotonic()


@runtime_checkable
class WaitingClock(Protocol):
    """A clock that also sleeps: `wait` is called with `cond` held and returns when `cond` is
    notified or `timeout_s` (None: no limit) of this clock's time has passed."""

    def now_s(self) -> float: ...

    def wait(self, cond: threading.Condition, timeout_s: float | None) -> None: ...


def _real_wait(cond: threading.Condition, timeout_s: float | None) -> None:
    cond.wait(timeout_s)


class CflibLink:
    """The Link interface over an unmodified cflib `Crazyflie`."""

    def __init__(
        self,
        uri: str,
        clock: Clock | None = None,
        log_period_ms: int = 20,
        stale_s: float = 0.5,
        send_timeout_s: float = SEND_TIMEOUT_S,
        command_wait_s: float = COMMAND_WAIT_S,
    ) -> None:
        if not isinstance(uri, str) or not uri.startswith(SCHEMES):
            raise ValueError(f"uri: expected one of {SCHEMES}..., got {uri!r}")
        if not 10 <= int(log_period_ms) <= 2550:
            raise ValueError(f"log_period_ms: must be in [10, 2550], got {log_period_ms}")
        if not (math.isfinite(stale_s) and stale_s > 0.0):
            raise ValueError(f"stale_s: must be positive, got {stale_s}")
        if not (math.isfinite(send_timeout_s) and send_timeout_s > 0.0):
            raise ValueError(f"send_timeout_s: must be positive, got {send_timeout_s}")
        if not (math.isfinite(command_wait_s) and command_wait_s >= 0.0):
            raise ValueError(f"command_wait_s: must be >= 0, got {command_wait_s}")
        self.uri = uri
        self._clock: Clock = clock or MonotonicClock()
        self._wait = self._clock.wait if isinstance(self._clock, WaitingClock) else _real_wait
        self._log_period_ms = int(log_period_ms)
        self._stale_s = float(stale_s)
        self._lock = threading.Lock()
        self._values: dict[str, float] = {}
        self._t_last_s: float | None = None
        self._lost_reason = ""
        self._connected = threading.Event()
        self._failed = ""
        self._cf: Any = None
        self._log_configs: list[Any] = []
        self.telemetry_packets = 0
        self._send_timeout_s = float(send_timeout_s)
        self._command_wait_s = float(command_wait_s)
        # The sender's state, all under _cv: the newest hover setpoint not yet sent, the
        # queued commands, and when the call now inside cflib began (on the link's clock).
        self._cv = threading.Condition()
        self._hover: tuple[float, float, float, float] | None = None
        self._hover_seq = 0  # setpoints stored
        self._jobs: deque[_Job] = deque()
        self._busy_since: float | None = None
        self._busy_what = ""
        self._closing = False
        self._sender: threading.Thread | None = None
        self.setpoints_sent = 0
        self.setpoints_dropped = 0  # replaced by a newer one before the sender got to them
        self.keepalives_sent = 0  # hold setpoints repeated for a late control thread
        self.max_setpoint_gap_s = 0.0  # longest wait between hover packets handed to cflib

    # --- connection -------------------------------------------------------------------
    def connect(self, timeout_s: float) -> None:
        _init_drivers()
        from cflib.crazyflie import Crazyflie

        cf = Crazyflie(rw_cache=None)
        _stop_pings_safely(cf)
        self._cf = cf
        cf.fully_connected.add_callback(self._on_fully_connected)
        cf.connection_failed.add_callback(self._on_connection_failed)
        cf.connection_lost.add_callback(self._on_connection_lost)
        cf.open_link(self.uri)
        if not self._connected.wait(timeout_s) or self._failed:
            reason = self._failed or f"no answer within {timeout_s:g} s"
            self.close()
            raise LinkError(f"connect to {self.uri}: {reason}")
        self._start_sender()
        self._start_logging()

    def _on_fully_connected(self, uri: str) -> None:
        self._connected.set()

    def _on_connection_failed(self, uri: str, message: str) -> None:
        self._failed = str(message).strip().splitlines()[0] if message else "connection failed"
        self._connected.set()

    def _on_connection_lost(self, uri: str, message: str) -> None:
        with self._lock:
            first_line = str(message).strip().splitlines()[0] if message else ""
            self._lost_reason = f"connection lost ({first_line or 'cflib'})"

    def _start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig

        toc = self._cf.log.toc
        if toc.get_element_by_complete_name("pm.vbat") is None:
            raise LinkError(f"connect to {self.uri}: the log TOC has no pm.vbat")
        blocks = (
            ("cfvision_fast", FAST_BLOCK),
            ("cfvision_pose", POSE_BLOCK),
            ("cfvision_power", POWER_BLOCK),
        )
        for name, block in blocks:
            conf = LogConfig(name=name, period_in_ms=self._log_period_ms)
            present = [v for v in block if toc.get_element_by_complete_name(v) is not None]
            if not present:
                continue
            for var in present:
                conf.add_variable(var, "float")
            conf.data_received_cb.add_callback(self._on_log_data)
            self._cf.log.add_config(conf)
            conf.start()
            self._log_configs.append(conf)

    def _on_log_data(self, timestamp_ms: int, data: dict[str, float], conf: Any) -> None:
        # cflib's receive thread: store and return, nothing else.
        now = self._clock.now_s()
        with self._lock:
            for name, value in data.items():
                self._values[name] = float(value)
            self._t_last_s = now
            self.telemetry_packets += 1

    # --- reads ------------------------------------------------------------------------
    def telemetry(self) -> Telemetry | None:
        with self._lock:
            if self._t_last_s is None:
                return None
            return telemetry_from_log(self._t_last_s, self._values)

    def health(self) -> LinkHealth:
        now = self._clock.now_s()
        self._check_stuck()
        with self._lock:
            age = math.inf if self._t_last_s is None else now - self._t_last_s
            if self._lost_reason:
                return LinkHealth(False, self._lost_reason, age)
        if age > self._stale_s:
            return LinkHealth(False, f"link silent: no telemetry for {age:.2f} s", age)
        return LinkHealth(True, "", age)

    def _param_present(self, name: str) -> bool:
        return self._cf.param.toc.get_element_by_complete_name(name) is not None

    def preflight(self, timeout_s: float) -> Preflight:
        deadline = time.monotonic() + timeout_s
        while True:
            tel = self.telemetry()
            if tel is not None and math.isfinite(tel.battery_v):
                break
            if time.monotonic() > deadline:
                raise LinkError(f"preflight: no telemetry from {self.uri} within {timeout_s:g} s")
            time.sleep(PREFLIGHT_POLL_S)
        flow = False
        if self._param_present(FLOW_DECK_PARAM):
            try:
                flow = int(float(self._cf.param.get_value(FLOW_DECK_PARAM, timeout=timeout_s))) == 1
            except (KeyError, ValueError, TypeError):
                flow = False
        return Preflight(battery_v=tel.battery_v, flow_deck=flow, link_alive=self.health().ok)

    # --- commands (all sent by the sender thread) --------------------------------------
    def _require(self) -> Any:
        if self._cf is None:
            raise LinkError("link: not connected")
        return self._cf

    def _mark_lost(self, reason: str) -> None:
        with self._lock:
            if not self._lost_reason:  # the first cause is the one to report
                self._lost_reason = reason

    def _check_stuck(self) -> None:
        with self._cv:
            since, what = self._busy_since, self._busy_what
        if since is not None:
            blocked_s = self._clock.now_s() - since
            if blocked_s > self._send_timeout_s:
                self._mark_lost(f"link stuck: {what} blocked in cflib for {blocked_s:.2f} s")

    def _start_sender(self) -> None:
        with self._cv:
            self._closing = False
        # A daemon: a sender stuck in cflib for good must not keep the process alive.
        self._sender = threading.Thread(
            target=self._send_loop, args=(self._cf,), name="cfvision-sender", daemon=True
        )
        self._sender.start()

    def _send_loop(self, cf: Any) -> None:
        sent_seq = 0
        job: _Job | None
        setpoint: tuple[float, float, float, float] | None
        # The last hover height sent, when fresh setpoints last came and when any hover packet
        # last went out (None outside hover streaming: after a command or before the first).
        hold_z: float | None = None
        t_fresh = t_sent = 0.0
        while True:
            keepalive = False
            with self._cv:
                while not (self._jobs or self._closing or self._hover_seq != sent_seq):
                    now = self._clock.now_s()
                    if hold_z is None or now - t_fresh >= KEEPALIVE_LIMIT_S:
                        self._wait(self._cv, None)
                        continue
                    due = t_sent + KEEPALIVE_S - now
                    if due <= 0.0:
                        keepalive = True
                        break
                    self._wait(self._cv, due)
                if self._jobs:
                    job, setpoint, keepalive = self._jobs.popleft(), None, False
                    hold_z = None  # the high-level commander flies from here
                elif self._closing:
                    return
                elif keepalive and hold_z is not None:
                    job, setpoint = None, (0.0, 0.0, 0.0, hold_z)
                else:
                    job, setpoint, keepalive = None, self._hover, False
                    sent_seq = self._hover_seq
                    self._hover = None
                if job is None and setpoint is None:
                    continue
                if setpoint is not None:
                    now = self._clock.now_s()
                    if hold_z is not None:
                        self.max_setpoint_gap_s = max(self.max_setpoint_gap_s, now - t_sent)
                    t_sent = now
                    if not keepalive:
                        t_fresh = now
                    hold_z = setpoint[3]
                self._busy_since = self._clock.now_s()
                self._busy_what = job.name if job is not None else "hover setpoint"
            try:
                if job is not None:
                    job.run(cf)
                else:
                    assert setpoint is not None
                    cf.commander.send_hover_setpoint(*setpoint)
            except Exception as exc:  # cflib's errors vary by driver: any of them is a lost link
                log.error("%s: %s", self._busy_what, exc)
                self._mark_lost(f"send failed: {self._busy_what}: {type(exc).__name__}: {exc}")
                if job is not None:
                    job.error = exc
            self._check_stuck()  # a call that came back late still counts as stuck
            with self._cv:
                self._busy_since = None
                if keepalive:
                    self.keepalives_sent += 1
                elif job is None:
                    self.setpoints_sent += 1
            if job is not None:
                job.done.set()

    def _submit(self, job: _Job, preempt: bool = False) -> None:
        """Queues a command after everything queued before it (or, with `preempt`, instead of
        it) and waits a short bounded time for the sender to pass it to cflib."""
        self._require()
        with self._cv:
            if self._sender is None or self._closing:
                raise LinkError(f"{job.name}: link closed")
            # A command supersedes the unsent hover setpoint (a hover sent after a landing
            # request would take control back from the high-level commander).
            if self._hover is not None:
                self._hover = None
                self.setpoints_dropped += 1
            if preempt:
                for old in self._jobs:
                    old.error = LinkError(f"{old.name}: pre-empted by {job.name}")
                    old.done.set()
                self._jobs.clear()
            self._jobs.append(job)
            self._cv.notify()
        if job.done.wait(self._command_wait_s) and job.error is not None:
            raise LinkError(f"{job.name}: {job.error}") from job.error

    def take_off(self, height_m: float, duration_s: float, reset_estimate: bool = True) -> None:
        h, d = float(height_m), float(duration_s)
        # Taking off again after a landing (a recharge cycle), a reset would race the take-off:
        # the high-level commander plans from its last idle position, still the old estimate's
        # until the next stabilizer tick, and would fly the vehicle back to it.
        reset = reset_estimate

        def run(cf: Any) -> None:
            toc = cf.param.toc
            if reset and toc.get_element_by_complete_name(RESET_ESTIMATOR_PARAM) is not None:
                # A fresh on-board estimate so the take-off point is the origin of x_m, y_m.
                cf.param.set_value(RESET_ESTIMATOR_PARAM, "1")
                cf.param.set_value(RESET_ESTIMATOR_PARAM, "0")
            cf.high_level_commander.takeoff(h, d, yaw=None)

        self._submit(_Job("take_off", run))

    def send_hover(
        self, vx_body_mps: float, vy_body_mps: float, yaw_rate_rad_s: float, z_m: float
    ) -> None:
        values = hover_setpoint(vx_body_mps, vy_body_mps, yaw_rate_rad_s, z_m)
        self._require()
        with self._cv:
            if self._hover is not None:
                self.setpoints_dropped += 1
            self._hover = values
            self._hover_seq += 1
            self._cv.notify()

    def land(self, duration_s: float) -> None:
        d = float(duration_s)

        def run(cf: Any) -> None:
            # Low-level setpoints outrank the high-level commander: hand control back first.
            cf.commander.send_notify_setpoint_stop()
            cf.high_level_commander.land(0.0, d, yaw=None)

        self._submit(_Job("land", run))

    def stop_motors(self) -> None:
        def run(cf: Any) -> None:
            cf.commander.send_stop_setpoint()
            cf.high_level_commander.stop()

        self._submit(_Job("stop_motors", run), preempt=True)

    def release(self) -> None:
        """Hands control back to the high-level commander once landed with the motors off
        (a recharge wait): its idle setpoint keeps the commander's watchdog fed, which
        would otherwise have the supervisor lock the vehicle (the stop setpoint outranks it)."""

        def run(cf: Any) -> None:
            cf.commander.send_notify_setpoint_stop()

        self._submit(_Job("release", run))

    def close(self) -> None:
        cf, self._cf = self._cf, None
        if cf is None:
            return
        with self._cv:
            # Unsent hover setpoints are dropped; a queued landing or stop still goes out.
            self._closing = True
            self._hover = None
            self._cv.notify()
        sender, self._sender = self._sender, None
        if sender is not None:
            sender.join(CLOSE_WAIT_S)
        for conf in self._log_configs:
            with contextlib.suppress(ValueError):
                conf.data_received_cb.remove_callback(self._on_log_data)
        self._log_configs = []
        # cflib's send lock is not released when a send raises (a link set to None by another
        # thread between its check and its send), and close_link sends a last setpoint under
        # it: closed on a thread of its own, so that a lock cflib lost cannot hang the flight's
        # ending (the vehicle's commander watchdog stops it without that setpoint).
        closer = threading.Thread(target=_close_link, args=(cf,), name="cflib-close", daemon=True)
        closer.start()
        closer.join(CLOSE_LINK_WAIT_S)
        if closer.is_alive():
            log.warning(
                "cflib's close_link did not return within %.1f s (its send lock is held); "
                "left to the commander watchdog",
                CLOSE_LINK_WAIT_S,
            )


def _stop_pings_safely(cf: Any) -> None:
    """cflib (0.1.34, `crazyflie/link_statistics.py`) pings the vehicle from a thread every
    0.1 s. When a ping's send fails (a closed or refused socket), the driver's link-error
    callback runs on that thread, and the `disconnected` callback it calls stops the pings by
    joining the same thread: RuntimeError ("cannot join current thread"). That kills the thread
    with a traceback, skips `connection_lost` (the link loss goes unreported) and leaves
    cflib's send lock held. Here the stop only asks the thread to end when it is the caller."""
    latency = getattr(getattr(cf, "link_statistics", None), "latency", None)
    stop = getattr(latency, "stop", None)
    if latency is None or stop is None or not hasattr(latency, "_stop_event"):
        return  # another cflib: nothing known to mend

    def stop_from_any_thread() -> None:
        if getattr(latency, "_ping_thread_instance", None) is threading.current_thread():
            latency._stop_event.set()
            return
        stop()

    latency.stop = stop_from_any_thread


def _close_link(cf: Any) -> None:
    try:
        cf.close_link()
    except Exception as exc:  # closing a dead link must not mask why it died
        log.debug("close_link: %s", exc)
