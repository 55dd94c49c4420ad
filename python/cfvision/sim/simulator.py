"""The simulated Crazyflie in real time: a `World` stepped to the wall clock by one background
thread, which also serves cflib over UDP on loopback.

    sim = Simulator(seed=1)
    port = sim.start()            # port 0: a free one
    ... cflib connects to sim.uri ...
    sim.stop()
"""

from __future__ import annotations

import random
import threading
import time
from types import TracebackType

from cfvision.sim.crtp import CrtpPacket
from cfvision.sim.protocol import CrazyflieProtocol
from cfvision.sim.server import LinkCondition, UdpCrtpServer
from cfvision.sim.world import World

# How long the driver thread waits for packets before it steps the physics again.
_POLL_INTERVAL_S = 0.002


class SimClock:
    """Simulated time; in real-time mode, the wall time since `start`."""

    def __init__(self) -> None:
        self._t0: float | None = None

    def start(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return 0.0 if self._t0 is None else time.monotonic() - self._t0


class Simulator:
    def __init__(self, seed: int = 0, world: World | None = None) -> None:
        self.seed = seed
        self.world = world if world is not None else World(seed=seed)
        self.clock = SimClock()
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
        server = self.server
        try:
            while not self._stop.is_set():
                link = self.link_condition(self.world.t_s)
                server.poll(_POLL_INTERVAL_S, link)
                self.world.advance_to(self.clock.now_s())
                with self.world.lock:
                    out = self.protocol.poll(self.world.t_s)
                server.send(out, self.link_condition(self.world.t_s))
        except BaseException as exc:  # surfaced to the owner through `error`
            self.error = exc
            raise
