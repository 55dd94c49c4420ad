"""Lockstep: the simulated Crazyflie and its camera stepped by the mission loop itself.

No sockets and no wall clock: the same `MissionRunner` that flies cflib over UDP runs here
against a `LockstepLink` (cflib's own packet encoders, handed straight to the simulated
firmware), a `LockstepFeed` (the simulated camera's frames by their delivery time) and a
`LockstepClock`. Simulated time stands still while the world is stepped and frames are
rendered, and runs at the wall clock's rate while the mission does its per-tick work, so the
processing time each tick really took is charged to simulated time: a slower backend sees the
latency it causes. (With `fixed_processing_s` every tick is charged that constant instead, and
a flight is repeatable bit for bit.)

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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from cfvision.camera.slot import Frame, FrameCounts
from cfvision.core import BACKENDS
from cfvision.link.base import LinkError, LinkHealth, Preflight, Telemetry, hover_setpoint
from cfvision.link.cflib_link import (
    FLOW_DECK_PARAM,
    RESET_ESTIMATOR_PARAM,
    telemetry_from_log,
)
from cfvision.sim.crtp import CrtpPacket
from cfvision.sim.protocol import PROTOCOL_VERSION

# cflib's log block period the real link asks for (LinkConfig.log_period_ms default).
DEFAULT_LOG_PERIOD_S = 0.02
# The CRTP protocol version the simulated firmware announces (modern generic setpoints).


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
    """What lockstep needs of the simulated vehicle and firmware (sim.world.World)."""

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
        params: Any,
        stale_s: float = 0.5,
        uri: str = "lockstep://sim",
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

    def take_off(self, height_m: float, duration_s: float) -> None:
        self._require()
        # As CflibLink does: a fresh on-board estimate, then the high-level take-off.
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
    ) -> None:
        if rate_limit_hz is not None and not (math.isfinite(rate_limit_hz) and rate_limit_hz > 0):
            raise ValueError(f"rate_limit_hz: must be positive, got {rate_limit_hz}")
        self._world = world
        self._camera = camera
        self._link = link
        self._clock = clock
        self._log_period = log_period_s
        self._min_interval = 0.0 if rate_limit_hz is None else 1.0 / rate_limit_hz
        self._link_faults = link_faults
        self._in_flight: deque[_Delivered] = deque()  # rendered, not yet delivered
        self._slot: _Delivered | None = None  # delivered, not yet taken (the newest)
        self._seq = 0
        self._received = 0
        self._taken = 0
        self._dropped = 0
        self._t_last_taken = -math.inf
        self._t_next_log = 0.0
        self._t_captured = world.t_s

    # --- stepping -----------------------------------------------------------------------
    def _step_world_to(self, t_end: float) -> None:
        """Physics, rendering at capture times, telemetry samples and deliveries up to t_end."""
        w = self._world
        captures = self._camera.capture_times_s(self._t_captured, t_end)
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
                    frame = Frame(image, t_ev, t_delivery, self._seq, corrupt)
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
                upcoming = self._camera.capture_times_s(self._t_captured, deadline)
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


# --- one flight ---------------------------------------------------------------------------
# After the mission ends, the world runs on (motors stopping, the vehicle settling) for at most
# this long, in steps of SETTLE_STEP_S, until the vehicle rests on the ground.
SETTLE_MAX_S = 5.0
SETTLE_STEP_S = 0.05
REST_SPEED_MPS = 1e-3


@dataclass
class LockstepFlight:
    """One mission flown in lockstep, with the simulator's ground truth."""

    result: Any  # mission.runner.MissionResult
    world: Any  # sim.world.World, settled after the mission
    target_xy_m: tuple[float, float]  # the landing spot in W
    landing: Any  # sim.world.LandingError, None if the vehicle never touched down
    touchdown_t_s: float  # simulated time of the last touchdown (NaN: none)
    wall_s: float  # wall time of the whole flight
    charged_s: float  # processing time charged to simulated time
    log_dir: Path | None
    config: Any = None  # the mission.config.MissionConfig flown (marker from the scenario)

    @property
    def crashed(self) -> bool:
        return bool(self.world.crashed) or self.result.outcome.value == "crashed"


def fly_lockstep(
    scenario: Any,
    config: Any,
    *,
    seed: int = 0,
    backend: str = "rust",
    rate_limit_hz: float | None = None,
    charge_processing: bool = True,
    fixed_processing_s: float = 0.0,
    log_dir: str | Path | None = None,
) -> LockstepFlight:
    """Flies `config` (mission.config.MissionConfig) in the world of `scenario`
    (sim.scenario.Scenario) with the mission code of `cfvision fly`, in lockstep.

    The world, camera, detector and core are built exactly as the real-time simulator flight
    builds them (`mission.flight`, `mission.build`); only the link, the feed and the clock are
    the lockstep ones. Deterministic for a seed with `charge_processing=False`."""
    from cfvision.flightlog.writer import FlightLogWriter, write_summary
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.mission.flight import config_for_sim, sim_camera_for, target_for
    from cfvision.mission.runner import MissionRunner
    from cfvision.mission.states import Outcome
    from cfvision.sim.world import World

    if backend not in BACKENDS:
        raise ValueError(f"backend: expected 'rust' or 'python', got {backend!r}")
    wall0 = time.perf_counter()
    world = World(scenario, seed=seed)
    camera = sim_camera_for(world, scenario, seed)
    calibration = camera.renderer.calibration
    config = config_for_sim(config, scenario)
    target = target_for(scenario, config.approach.standoff_m)
    clock = LockstepClock(charge_processing, fixed_processing_s)
    link = LockstepLink(world, clock, world.params, stale_s=config.safety.link_stale_s)
    faults = world.faults

    def link_faults(t_s: float) -> tuple[bool, bool]:
        return (
            faults.active("link_drop", t_s) is not None,
            faults.active("link_silent", t_s) is not None,
        )

    feed = LockstepFeed(
        world,
        camera,
        link,
        clock,
        log_period_s=config.link.log_period_ms / 1000.0,
        rate_limit_hz=rate_limit_hz,
        link_faults=link_faults,
    )
    detector = VisionDetector(config, calibration, backend)
    core = FrameCoreAdapter(config, calibration, backend)
    flight_log = FlightLogWriter(Path(log_dir)) if log_dir is not None else None
    clock.hold(world.t_s)  # building the pipeline is not charged to the flight
    runner = MissionRunner(
        config,
        link,
        feed,
        detector,
        core,
        clock,
        image_size=calibration.image_size,
        flight_log=flight_log,
    )
    try:
        result = runner.run()
    finally:
        if flight_log is not None:
            flight_log.close()
    _settle(world)
    if world.crashed and result.outcome.value != "crashed":
        reason = f"{world.crash_reason or 'crashed'} (mission: {result.reason})"
        runner.mission.mark_crashed(reason)
        result.outcome, result.reason = Outcome.CRASHED, reason
    landing = world.landing_error(*target)
    touchdown = world.touchdown
    flight = LockstepFlight(
        result=result,
        world=world,
        target_xy_m=target,
        landing=landing,
        touchdown_t_s=math.nan if touchdown is None else float(touchdown.t_s),
        wall_s=time.perf_counter() - wall0,
        charged_s=clock.charged_s,
        log_dir=None if log_dir is None else Path(log_dir),
        config=config,
    )
    if log_dir is not None:
        write_summary(Path(log_dir), flight_summary(flight, backend, seed, scenario))
    return flight


def _settle(world: Any) -> None:
    """Lets the world run on until the vehicle rests on the ground (or SETTLE_MAX_S)."""
    t_end = world.t_s + SETTLE_MAX_S
    while world.t_s < t_end:
        truth = world.truth()
        if truth.on_ground and math.hypot(truth.vx_mps, truth.vy_mps) < REST_SPEED_MPS:
            return
        world.advance_to(world.t_s + SETTLE_STEP_S)


def flight_summary(
    flight: LockstepFlight, backend: str, seed: int, scenario: Any
) -> dict[str, Any]:
    """The summary.json of a lockstep flight, with the fields `cfvision fly --json` has."""
    r = flight.result
    landing = None
    if flight.landing is not None:
        err = flight.landing
        landing = {
            "x_m": float(err.dx_m),
            "y_m": float(err.dy_m),
            "error_m": float(err.distance_m),
            "yaw_error_deg": math.degrees(float(err.yaw_rel_rad)),
        }
    return {
        "outcome": r.outcome.value,
        "reason": r.reason,
        "uri": "lockstep://sim",
        "backend": backend,
        "sim": {"scenario": scenario.name, "seed": seed, "lockstep": True},
        "duration_s": r.duration_s,
        "loop": {k: (v if math.isfinite(v) else None) for k, v in r.loop.items()},
        "frames": r.frames,
        "landing": landing,
        "transitions": r.transitions,
        "log_dir": None if flight.log_dir is None else str(flight.log_dir),
        "config": _config_dict(flight.config),
    }


def _config_dict(config: Any) -> dict[str, Any]:
    """The mission configuration as plain tables (what `cfvision plot` reads back)."""
    import dataclasses

    if config is None:
        return {}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[f.name] = dataclasses.asdict(value)
        elif f.name == "explicit":
            out[f.name] = sorted(value)
        else:
            out[f.name] = dict(value)
    return out


# --- trials ---------------------------------------------------------------------------------
def trial_scenario(spec: Any, scenario: Any, random_start: bool = True) -> Any:
    """`scenario` with the trial's start (when `random_start`), lighting, sensor noise and
    flow-deck drift. Exposure and contrast scale the scenario camera's own values; the trial's
    noise and flow-deck bias replace the scenario's."""
    from cfvision.sim.scenario import StartPose

    cam = scenario.camera
    cam = replace(
        cam,
        exposure=cam.exposure * spec.exposure,
        contrast=cam.contrast * spec.contrast,
        noise_sigma=spec.noise_sigma,
    )
    vehicle = replace(scenario.vehicle, flow_bias_mps=spec.flow_bias_mps)
    out = replace(scenario, camera=cam, vehicle=vehicle)
    if random_start:
        x, y, yaw = spec.start_pose_W()
        out = replace(out, start=StartPose(x, y, scenario.start.z_m, math.degrees(yaw)))
    return out


def fly_trial(spec: Any, options: Any) -> Any:
    """One evaluation trial (`evaluation.trials.TrialSpec`, `evaluation.runner.EvalOptions`)
    flown in lockstep, as an `evaluation.stats.TrialResult` read from the ground truth."""
    from cfvision.evaluation.stats import TrialResult
    from cfvision.mission.config import load_config
    from cfvision.sim.scenario import Scenario

    base = Scenario.from_file(options.scenario) if options.scenario else Scenario()
    scenario = trial_scenario(spec, base, random_start=options.start == "random")
    config = load_config(options.config)
    log_dir = None
    if options.log_root is not None:
        log_dir = Path(options.log_root) / f"trial_{spec.index:04d}"
    flight = fly_lockstep(
        scenario,
        config,
        seed=spec.seed,
        backend=options.backend,
        rate_limit_hz=options.rate_limit_hz,
        charge_processing=options.charge_processing,
        fixed_processing_s=options.fixed_processing_s,
        log_dir=log_dir,
    )
    r = flight.result
    outcome, reason = r.outcome.value, r.reason
    if flight.crashed:
        outcome = "crashed"
    elif outcome == "landed" and flight.landing is None:
        outcome, reason = "aborted", f"never touched down ({reason})"
    fields: dict[str, float] = {}
    if flight.landing is not None and outcome != "crashed":
        err = flight.landing
        fields = {
            "x_m": float(err.dx_m),
            "y_m": float(err.dy_m),
            "error_m": float(err.distance_m),
            "yaw_deg": math.degrees(float(err.yaw_rel_rad)),
            "time_to_land_s": flight.touchdown_t_s,
        }
    return TrialResult(
        index=spec.index,
        seed=spec.seed,
        outcome=outcome,
        reason=reason,
        sim_time_s=float(flight.world.t_s),
        wall_time_s=flight.wall_s,
        rate_hz_mean=float(r.loop.get("rate_hz_mean", math.nan)),
        latency_ms_p50=float(r.loop.get("latency_ms_p50", math.nan)),
        spec=spec.as_dict(),
        **fields,
    )
