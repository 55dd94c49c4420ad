"""The simulated Crazyflie in real time: a `World` stepped to the wall clock by one background
thread, which also serves cflib over UDP on loopback.

    sim = Simulator(Scenario.from_file("scenario.toml"), seed=1)
    port = sim.start()            # port 0: a free one
    ... cflib connects to sim.uri ...
    sim.truth(), sim.touchdown, sim.crashed, sim.landing_error(0.15, 0.0)
    sim.stop()

Simulated time is the wall time since `start`; the world steps at its fixed internal rate to
catch up with it, and the log blocks that fell due on the way are sent with their own
timestamps. A simulator that cannot keep up (a busy machine: it shares the CPUs, and the GIL,
with the ground station) slows simulated time instead of catching up in one long burst, as
Gazebo does (a real-time factor below 1): no packet is handled during a burst of steps, so the
firmware would see a gap in the setpoints that the ground station never made (its commander
watchdog levels the vehicle out after 0.5 s and stops the motors after 2 s).
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from types import TracebackType

from cfvision.sim.faults import FaultSchedule
from cfvision.sim.physics.vehicle import Touchdown, TruePose
from cfvision.sim.wire.crtp import CrtpPacket
from cfvision.sim.wire.protocol import CrazyflieProtocol
from cfvision.sim.wire.server import LinkCondition, UdpCrtpServer
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import LandingError, World

# How long the driver thread waits for packets before it steps the physics again.
_POLL_INTERVAL_S = 0.004


# The most the world may lag simulated time: a packet waits at most this long (plus the
# poll interval) to be handled, far inside the commander watchdog's 0.5 s.
MAX_LAG_S = 0.02


class SimClock:
    """Simulated time; in real-time mode, the wall time since `start` less the time the world
    fell behind by more than `max_lag_s` (`slowdown_s`), so it is never more than that ahead
    of the world (`world_t`). Monotonic across threads."""

    def __init__(
        self,
        world_t: Callable[[], float] | None = None,
        max_lag_s: float = MAX_LAG_S,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self._wall = wall  # real time (tests: a script)
        self._t0: float | None = None
        self._world_t = world_t
        self._max_lag_s = max_lag_s
        self._slip_s = 0.0
        self._last_s = 0.0
        self._lock = threading.Lock()

    def start(self) -> None:
        with self._lock:
            self._t0 = self._wall()
            self._slip_s = self._last_s = 0.0

    def _read(self, catch_up: bool) -> float:
        with self._lock:
            if self._t0 is None:
                return 0.0
            t = self._wall() - self._t0 - self._slip_s
            if self._world_t is not None:
                limit = self._world_t() + self._max_lag_s
                if t > limit:
                    if catch_up:  # the world's driver: give up what it cannot catch up
                        self._slip_s += t - limit
                    t = limit
            t = max(t, self._last_s)  # the world may not have reached an earlier reading yet
            self._last_s = t
            return t

    def now_s(self) -> float:
        return self._read(catch_up=False)

    def target_s(self) -> float:
        """The time the world's driver steps to next (simulated time slows down from here if
        the world lags by more than `max_lag_s`)."""
        return self._read(catch_up=True)

    def origin(self) -> tuple[float, float, float, float]:
        """(wall time at `start` (0 before), slowdown, the world's time, max lag): what another
        process needs to read the same clock off the same wall clock (`camera.ring.RingClock`)."""
        world = self._world_t() if self._world_t is not None else float("inf")
        with self._lock:
            return (self._t0 or 0.0), self._slip_s, world, self._max_lag_s

    @property
    def slowdown_s(self) -> float:
        """Wall time by which simulated time has fallen behind (0 on an idle machine)."""
        with self._lock:
            return self._slip_s


class Simulator:
    def __init__(
        self, scenario: Scenario | None = None, seed: int = 0, *, world: World | None = None
    ) -> None:
        self.seed = seed
        self.world = world if world is not None else World(scenario, seed=seed)
        self.clock = SimClock(lambda: self.world.t_s)
        self.protocol = CrazyflieProtocol(self.world)
        self._server: UdpCrtpServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._host = "127.0.0.1"
        self.error: BaseException | None = None

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("the simulator is not started")
        return self._server.port

    @property
    def uri(self) -> str:
        return f"udp://{self._host}:{self.port}"

    @property
    def server(self) -> UdpCrtpServer:
        if self._server is None:
            raise RuntimeError("the simulator is not started")
        return self._server

    def start(self, port: int = 0, host: str = "127.0.0.1") -> int:
        """Binds `host:port` (0: a free port), starts the driver thread; returns the port."""
        if self._thread is not None:
            raise RuntimeError("the simulator is already running")
        if not 0 <= port <= 65535:
            raise ValueError(f"port: must be 0..65535, got {port}")
        self._host = host
        self._server = UdpCrtpServer(
            self._on_packet,
            self.protocol.new_client,
            host=host,
            port=port,
            rng=random.Random(self.seed ^ 0x5EED),
        )
        bound = self._server.open()
        self._stop.clear()
        self.clock.start()
        self._thread = threading.Thread(target=self._run, name="cfvision-sim", daemon=True)
        self._thread.start()
        return bound

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.close()

    def __enter__(self) -> Simulator:
        if self._thread is None:
            self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- ground truth (the world's, thread-safe) ----------------------------------------------

    @property
    def faults(self) -> FaultSchedule:
        return self.world.faults

    def truth(self) -> TruePose:
        return self.world.truth()

    def pose_at(self, t_s: float) -> TruePose:
        return self.world.pose_at(t_s)

    @property
    def touchdown(self) -> Touchdown | None:
        return self.world.touchdown

    @property
    def crashed(self) -> bool:
        return self.world.crashed

    @property
    def crash_reason(self) -> str:
        return self.world.crash_reason

    def landing_error(self, target_x_m: float, target_y_m: float) -> LandingError | None:
        return self.world.landing_error(target_x_m, target_y_m)

    def wait_until(self, t_s: float, timeout_s: float = 60.0) -> None:
        """Blocks until simulated time reaches `t_s` (real time: that long)."""
        deadline = time.monotonic() + timeout_s
        while self.world.t_s < t_s:
            if time.monotonic() > deadline or self._thread is None:
                raise TimeoutError(f"simulated time did not reach {t_s} s")
            time.sleep(0.005)

    def link_condition(self, t_s: float) -> LinkCondition:
        faults = self.world.faults
        loss = faults.active("packet_loss", t_s)
        return LinkCondition(
            dropped=faults.active("link_drop", t_s) is not None,
            silent=faults.active("link_silent", t_s) is not None,
            loss_probability=loss.param("probability") if loss is not None else 0.0,
        )

    def _on_packet(self, packet: CrtpPacket) -> list[CrtpPacket]:
        with self.world.lock:
            now = self.world.t_s
            return self.protocol.handle(packet, now)

    def _run(self) -> None:
        server, world, protocol = self.server, self.world, self.protocol
        timeout = _POLL_INTERVAL_S
        try:
            while not self._stop.is_set():
                server.poll(timeout, self.link_condition(world.t_s))
                target = self.clock.target_s()
                while world.t_s + world.dt_s <= target and not self._stop.is_set():
                    world.step()
                    out = protocol.poll(world.t_s)
                    if out:
                        server.send(out, self.link_condition(world.t_s))
        except BaseException as exc:  # surfaced to the owner through `error`
            self.error = exc
            raise
