"""Lockstep: the simulated Crazyflie and its camera stepped by the mission loop itself.

No sockets and no wall clock: the same `MissionRunner` that flies cflib over UDP runs
(wired by `flights.lockstep`) against a `LockstepLink` (cflib's own packet encoders, handed
straight to the simulated firmware), a `LockstepFeed` (the simulated camera's frames by their
delivery time) and a `LockstepClock`. Simulated time stands still while the world is stepped
and frames are rendered, and runs at the wall clock's rate while the mission does its
per-tick work, so the processing time each tick really took is charged to simulated time: a
slower backend sees the latency it causes. (With `fixed_processing_s` every tick is charged
that constant instead, and a flight is repeatable bit for bit.)

One tick, as the runner sees it:

1. `feed.wait(timeout)`: the commands the previous tick sent are applied to the firmware at
   the simulated times they were sent, the world is stepped to the next frame's delivery (or
   the setpoint deadline, whichever is first; a rate limit delays the next frame), frames are
   rendered at their capture times on the way, telemetry is sampled at the log period.
2. the runner detects, filters, decides and sends; every `clock.now_s()` in between is the
   tick's simulated start plus the processing time so far.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from cfvision.camera.slot import Frame, FrameCounts
from cfvision.link.base import LinkError, LinkHealth, Preflight, Telemetry, hover_setpoint
from cfvision.link.cflib_link import (
    FLOW_DECK_PARAM,
    RESET_ESTIMATOR_PARAM,
    telemetry_from_log,
)
from cfvision.sim.wire.crtp import CrtpPacket
from cfvision.sim.wire.params import ParamStore
from cfvision.sim.wire.protocol import PROTOCOL_VERSION

# cflib's log block period the real link asks for (LinkConfig.log_period_ms default).
DEFAULT_LOG_PERIOD_S = 0.02
# What a lockstep link calls itself where a real one gives its URI.
LOCKSTEP_URI = "lockstep://sim"


class LockstepClock:
    """Simulated time for the mission. `hold(t)` sets it (the world is at `t`); from then on
    it advances with real processing time (measured with `counter`, perf_counter), or by
    `fixed_processing_s` at once, until the next `hold`."""

    def __init__(
        self,
        charge_processing: bool = True,
        fixed_processing_s: float = 0.0,
        counter: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not (math.isfinite(fixed_processing_s) and fixed_processing_s >= 0.0):
            raise ValueError(f"fixed_processing_s: must be >= 0, got {fixed_processing_s}")
        self.charge_processing = charge_processing
        self.fixed_processing_s = fixed_processing_s
        self._counter = counter  # what processing time is measured with (tests: a script)
        self._base_s = 0.0
        self._wall_base = counter()
        self.charged_s = 0.0  # all processing time charged so far

    def now_s(self) -> float:
        if self.charge_processing:
            return self._base_s + (self._counter() - self._wall_base)
        return self._base_s + self.fixed_processing_s

    def hold(self, t_s: float) -> None:
        """The world has been stepped to `t_s`; processing starts counting from here."""
        self.charged_s += self.now_s() - self._base_s
        self._base_s = t_s
        self._wall_base = self._counter()

    @property
    def base_s(self) -> float:
        return self._base_s


class SimWorld(Protocol):
    """What lockstep needs of the simulated vehicle and firmware (sim.world.world.World)."""

    t_s: float

    def advance_to(self, t_s: float) -> None: ...

    def handle_command(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]: ...

    def telemetry(self) -> Mapping[str, float]: ...


class SimFrameSource(Protocol):
    """The simulated camera as lockstep drives it: `capture_times_s(t0, t1)` are the exposure
    times in (t0, t1]; `capture(t)` renders the frame exposed at `t` (the world stands at
    `t`) and returns (image, delivery time, corrupt reason), or None for a dropped frame."""

    def capture_times_s(self, t0_s: float, t1_s: float) -> list[float]: ...

    def capture(self, t_s: float) -> tuple[Any, float, str] | None: ...


# --- the link -------------------------------------------------------------------------------
class _Platform:
    def get_protocol_version(self) -> int:
        return PROTOCOL_VERSION


class _PacketSink:
    """Stands in for cflib's `Crazyflie` under its Commander/HighLevelCommander: they encode
    packets exactly as over the radio, and we keep them."""

    def __init__(self, out: Callable[[CrtpPacket], None]) -> None:
        self.platform = _Platform()
        self._out = out

    def send_packet(self, pk: Any) -> None:
        self._out(CrtpPacket(port=int(pk.port), channel=int(pk.channel), data=bytes(pk.data)))

    def is_connected(self) -> bool:
        return True


class LockstepLink:
    """The `Link` interface against the simulated firmware, without a transport. Commands are
    stamped with the clock and applied by the feed when it steps the world; telemetry is the
    world's log variables sampled at the log period."""

    def __init__(
        self,
        world: SimWorld,
        clock: LockstepClock,
        params: ParamStore,
        stale_s: float = 0.5,
        uri: str = LOCKSTEP_URI,
    ) -> None:
        from cflib.crazyflie.commander import Commander
        from cflib.crazyflie.high_level_commander import HighLevelCommander

        self.uri = uri
        self._world = world
        self._clock = clock
        self._params = params
        self._stale_s = stale_s
        self._pending: deque[tuple[float, CrtpPacket]] = deque()
        sink = _PacketSink(self._queue)
        self._commander = Commander(sink)
        self._hlc = HighLevelCommander(sink)
        self._connected = False
        self._telemetry: Telemetry | None = None
        self.silent = False  # set by the feed while a link_silent fault is active
        self.dropped = False  # set by the feed while a link_drop fault is active

    def _queue(self, packet: CrtpPacket) -> None:
        self._pending.append((self._clock.now_s(), packet))

    def take_pending(self) -> list[tuple[float, CrtpPacket]]:
        out = list(self._pending)
        self._pending.clear()
        return out

    def sample_telemetry(self, t_s: float) -> None:
        """The feed's log-period sample of the world at simulated time `t_s`."""
        if not self._connected or self.silent or self.dropped:
            return
        self._telemetry = telemetry_from_log(t_s, self._world.telemetry())

    # --- Link ---------------------------------------------------------------------------
    def connect(self, timeout_s: float) -> None:
        if self.dropped:
            raise LinkError(f"connect to {self.uri}: no answer within {timeout_s:g} s")
        self._connected = True
        self.sample_telemetry(self._clock.base_s)

    def preflight(self, timeout_s: float) -> Preflight:
        tel = self._telemetry
        if tel is None:
            raise LinkError(f"preflight: no telemetry from {self.uri}")
        flow = int(self._params.get(FLOW_DECK_PARAM)) == 1
        return Preflight(battery_v=tel.battery_v, flow_deck=flow, link_alive=self.health().ok)

    def telemetry(self) -> Telemetry | None:
        return self._telemetry

    def health(self) -> LinkHealth:
        now = self._clock.now_s()
        age = math.inf if self._telemetry is None else now - self._telemetry.t_s
        if self.dropped:
            return LinkHealth(False, "connection lost (simulated link drop)", age)
        if age > self._stale_s:
            return LinkHealth(False, f"link silent: no telemetry for {age:.2f} s", age)
        return LinkHealth(True, "", age)

    def _require(self) -> None:
        if not self._connected:
            raise LinkError("link: not connected")

    def take_off(self, height_m: float, duration_s: float, reset_estimate: bool = True) -> None:
        self._require()
        # As CflibLink does: a fresh on-board estimate, then the high-level take-off.
        if reset_estimate:
            self._params.set(RESET_ESTIMATOR_PARAM, 1.0)
            self._params.set(RESET_ESTIMATOR_PARAM, 0.0)
        self._hlc.takeoff(float(height_m), float(duration_s), yaw=None)

    def send_hover(
        self, vx_body_mps: float, vy_body_mps: float, yaw_rate_rad_s: float, z_m: float
    ) -> None:
        values = hover_setpoint(vx_body_mps, vy_body_mps, yaw_rate_rad_s, z_m)
        self._require()
        self._commander.send_hover_setpoint(*values)

    def land(self, duration_s: float) -> None:
        self._require()
        self._commander.send_notify_setpoint_stop()
        self._hlc.land(0.0, float(duration_s), yaw=None)

    def stop_motors(self) -> None:
        self._require()
        self._commander.send_stop_setpoint()
        self._hlc.stop()

    def release(self) -> None:
        """As CflibLink.release: control back to the high-level commander, motors off."""
        self._require()
        self._commander.send_notify_setpoint_stop()

    def close(self) -> None:
        self._connected = False


# --- the camera feed ------------------------------------------------------------------------
@dataclass
class _Delivered:
    frame: Frame
    t_delivery_s: float


class LockstepFeed:
    """The runner's `FrameFeed`: `wait` steps the world to the next frame the loop may take
    (or to the setpoint deadline) and returns it, on the lockstep clock."""

    def __init__(
        self,
        world: SimWorld,
        camera: SimFrameSource,
        link: LockstepLink,
        clock: LockstepClock,
        *,
        log_period_s: float = DEFAULT_LOG_PERIOD_S,
        rate_limit_hz: float | None = None,
        link_faults: Callable[[float], tuple[bool, bool]] | None = None,
        stamp_latency_s: float | None = None,
    ) -> None:
        """`stamp_latency_s`: None stamps each frame with its exposure time; a number stamps
        it as a receiver can, with its delivery time less that latency (the real-time
        flight's frames come stamped the same way, `flights.realtime`)."""
        if stamp_latency_s is not None and not (
            math.isfinite(stamp_latency_s) and stamp_latency_s >= 0.0
        ):
            raise ValueError(f"stamp_latency_s: must be >= 0, got {stamp_latency_s}")
        if rate_limit_hz is not None and not (math.isfinite(rate_limit_hz) and rate_limit_hz > 0):
            raise ValueError(f"rate_limit_hz: must be positive, got {rate_limit_hz}")
        self._world = world
        self._camera = camera
        self._link = link
        self._clock = clock
        self._log_period = log_period_s
        self._min_interval = 0.0 if rate_limit_hz is None else 1.0 / rate_limit_hz
        self._link_faults = link_faults
        self._stamp_latency_s = stamp_latency_s
        self._in_flight: deque[_Delivered] = deque()  # rendered, not yet delivered
        self._slot: _Delivered | None = None  # delivered, not yet taken (the newest)
        self._seq = 0
        self._received = 0
        self._taken = 0
        self._dropped = 0
        self._t_last_taken = -math.inf
        self._t_next_log = 0.0
        self._t_captured = world.t_s
        self._rendering = True

    def set_rendering(self, on: bool) -> None:
        """Off: no frames are exposed or rendered (a mission waiting landed needs none, and
        charging takes minutes of simulated time); on again: frames from then on only."""
        if on and not self._rendering:
            self._in_flight.clear()
            self._slot = None
        self._rendering = on

    # --- stepping -----------------------------------------------------------------------
    def _step_world_to(self, t_end: float) -> None:
        """Physics, rendering at capture times, telemetry samples and deliveries up to t_end."""
        w = self._world
        captures = self._camera.capture_times_s(self._t_captured, t_end) if self._rendering else []
        self._t_captured = max(self._t_captured, t_end)
        events: list[tuple[float, int]] = [(t, 0) for t in captures]
        t_log = max(self._t_next_log, w.t_s)
        while t_log <= t_end:
            events.append((t_log, 1))
            t_log += self._log_period
        self._t_next_log = t_log
        events.sort()
        for t_ev, kind in events:
            self._advance(t_ev)
            if kind == 0:
                shot = self._camera.capture(t_ev)
                if shot is not None:
                    image, t_delivery, corrupt = shot
                    self._seq += 1
                    t_stamp = t_ev
                    if self._stamp_latency_s is not None:
                        t_stamp = t_delivery - self._stamp_latency_s
                    frame = Frame(image, t_stamp, t_delivery, self._seq, corrupt)
                    self._in_flight.append(_Delivered(frame, t_delivery))
            else:
                self._update_link_faults(t_ev)
                self._link.sample_telemetry(t_ev)
        self._advance(t_end)
        self._deliver(t_end)

    def _advance(self, t_s: float) -> None:
        # The world steps its physics at its own fixed internal rate; it never goes back.
        if t_s > self._world.t_s:
            self._world.advance_to(t_s)

    def _update_link_faults(self, t_s: float) -> None:
        if self._link_faults is not None:
            self._link.dropped, self._link.silent = self._link_faults(t_s)

    def _deliver(self, t_s: float) -> None:
        while self._in_flight and self._in_flight[0].t_delivery_s <= t_s:
            item = self._in_flight.popleft()
            if self._slot is not None:
                self._dropped += 1
            self._slot = item
            self._received += 1

    def _apply_commands(self) -> None:
        for t_cmd, packet in self._link.take_pending():
            t = max(t_cmd, self._world.t_s)
            self._step_world_to(t)
            self._world.handle_command(packet, t)

    # --- FrameFeed ----------------------------------------------------------------------
    def wait(self, timeout_s: float) -> Frame | None:
        t_now = self._clock.now_s()
        self._apply_commands()
        t_now = max(t_now, self._world.t_s)
        self._step_world_to(t_now)
        deadline = t_now + max(0.0, timeout_s)
        earliest = max(t_now, self._t_last_taken + self._min_interval)
        frame: Frame | None = None
        while True:
            if self._slot is not None:
                t_take = earliest
            elif self._in_flight:
                t_take = max(earliest, self._in_flight[0].t_delivery_s)
            else:
                # Nothing rendered yet: step to the next exposure, which renders it.
                upcoming = (
                    self._camera.capture_times_s(self._t_captured, deadline)
                    if self._rendering
                    else []
                )
                if upcoming:
                    self._step_world_to(upcoming[0])
                    continue
                t_take = math.inf
            if t_take > deadline:
                t_end = deadline
                self._step_world_to(t_end)
                break
            t_end = t_take
            self._step_world_to(t_end)
            if self._slot is None:  # the delivery was dropped on the way; look again
                continue
            frame = self._slot.frame
            self._slot = None
            self._taken += 1
            self._t_last_taken = t_end
            break
        self._clock.hold(t_end)
        return frame

    def counts(self) -> FrameCounts:
        return FrameCounts(self._received, self._taken, self._dropped)
