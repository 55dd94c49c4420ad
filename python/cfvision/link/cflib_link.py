"""`Link` over cflib: radio://, usb:// and udp:// (the built-in simulator) with the same code.

Telemetry arrives through asynchronous `LogConfig` callbacks on cflib's receive thread and is
kept as one latest snapshot; the control thread only reads it (never a `SyncLogger` per tick,
the thesis's main source of delay). Link loss is noticed two ways: cflib's `connection_lost`
(socket or radio error) and log data older than `stale_s` (a link that is up but silent, which
the UDP driver never reports).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from typing import Any

from cfvision.link.base import Clock, LinkError, LinkHealth, Preflight, Telemetry

log = logging.getLogger(__name__)

SCHEMES = ("radio://", "usb://", "udp://")

# Two log blocks of float32 values (each at most 26 bytes of payload: 6 floats).
# name in the firmware TOC -> Telemetry field
FAST_BLOCK = {
    "pm.vbat": "battery_v",
    "stabilizer.roll": "roll_deg",
    "stabilizer.pitch": "pitch_deg",
    "stabilizer.yaw": "yaw_deg",
    "stateEstimate.z": "z_m",
}
POSE_BLOCK = {
    "stateEstimate.x": "x_m",
    "stateEstimate.y": "y_m",
    "stateEstimate.vx": "vx_mps",
    "stateEstimate.vy": "vy_mps",
    "stateEstimate.vz": "vz_mps",
}
FLOW_DECK_PARAM = "deck.bcFlow2"
RESET_ESTIMATOR_PARAM = "kalman.resetEstimation"
# Poll period while waiting for the first telemetry in preflight (not on the control path).
PREFLIGHT_POLL_S = 0.01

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


class CflibLink:
    """The Link interface over an unmodified cflib `Crazyflie`."""

    def __init__(
        self,
        uri: str,
        clock: Clock | None = None,
        log_period_ms: int = 20,
        stale_s: float = 0.5,
    ) -> None:
        if not isinstance(uri, str) or not uri.startswith(SCHEMES):
            raise ValueError(f"uri: expected one of {SCHEMES}..., got {uri!r}")
        if not 10 <= int(log_period_ms) <= 2550:
            raise ValueError(f"log_period_ms: must be in [10, 2550], got {log_period_ms}")
        if not (math.isfinite(stale_s) and stale_s > 0.0):
            raise ValueError(f"stale_s: must be positive, got {stale_s}")
        self.uri = uri
        self._clock: Clock = clock or MonotonicClock()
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

    # --- connection -------------------------------------------------------------------
    def connect(self, timeout_s: float) -> None:
        _init_drivers()
        from cflib.crazyflie import Crazyflie

        cf = Crazyflie(rw_cache=None)
        self._cf = cf
        cf.fully_connected.add_callback(self._on_fully_connected)
        cf.connection_failed.add_callback(self._on_connection_failed)
        cf.connection_lost.add_callback(self._on_connection_lost)
        cf.open_link(self.uri)
        if not self._connected.wait(timeout_s) or self._failed:
            reason = self._failed or f"no answer within {timeout_s:g} s"
            self.close()
            raise LinkError(f"connect to {self.uri}: {reason}")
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
        for name, block in (("cfvision_fast", FAST_BLOCK), ("cfvision_pose", POSE_BLOCK)):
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
            fields = {
                attr: self._values[name]
                for block in (FAST_BLOCK, POSE_BLOCK)
                for name, attr in block.items()
                if name in self._values
            }
            return Telemetry(t_s=self._t_last_s, **fields)

    def health(self) -> LinkHealth:
        now = self._clock.now_s()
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

    # --- commands ---------------------------------------------------------------------
    def _require(self) -> Any:
        if self._cf is None:
            raise LinkError("link: not connected")
        return self._cf

    def take_off(self, height_m: float, duration_s: float) -> None:
        cf = self._require()
        if self._param_present(RESET_ESTIMATOR_PARAM):
            # A fresh on-board estimate so the take-off point is the origin of x_m, y_m.
            cf.param.set_value(RESET_ESTIMATOR_PARAM, "1")
            cf.param.set_value(RESET_ESTIMATOR_PARAM, "0")
        cf.high_level_commander.takeoff(float(height_m), float(duration_s), yaw=None)

    def send_hover(
        self, vx_body_mps: float, vy_body_mps: float, yaw_rate_deg_s: float, z_m: float
    ) -> None:
        values = (vx_body_mps, vy_body_mps, yaw_rate_deg_s, z_m)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"send_hover: non-finite setpoint {values}")
        self._require().commander.send_hover_setpoint(*(float(v) for v in values))

    def land(self, duration_s: float) -> None:
        cf = self._require()
        # Low-level setpoints outrank the high-level commander: hand control back first.
        cf.commander.send_notify_setpoint_stop()
        cf.high_level_commander.land(0.0, float(duration_s), yaw=None)

    def stop_motors(self) -> None:
        cf = self._require()
        cf.commander.send_stop_setpoint()
        cf.high_level_commander.stop()

    def close(self) -> None:
        cf, self._cf = self._cf, None
        if cf is None:
            return
        for conf in self._log_configs:
            with contextlib.suppress(ValueError):
                conf.data_received_cb.remove_callback(self._on_log_data)
        self._log_configs = []
        try:
            cf.close_link()
        except Exception as exc:  # closing a dead link must not mask why it died
            log.debug("close_link: %s", exc)
