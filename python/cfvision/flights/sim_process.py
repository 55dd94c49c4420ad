"""The simulator in a process of its own, for a real-time flight: a real Crazyflie and its video
receiver are not in the ground station's process, and neither is the simulated one (sharing
the GIL with it, the ground station's loop got fewer of the frames on a busy machine).

    sim = SimProcess(scenario, seed=1)
    sim.start()                    # the child runs; cflib flies it at sim.uri
    source = sim.video_source()    # a camera.capture.FrameSource over the shared video ring
    sim.truth(), sim.faults.add(fault), sim.crashed, sim.landing_error(x, y)
    report = sim.stop()            # every ending: the child is gone when this returns

The child (`flights.sim_child`) runs `Simulator` and its camera; cflib talks to it over UDP on
loopback as ever, its frames come through `camera.ring`, and this side asks it for the ground
truth over a control connection. The child is in a session of its own (the terminal's Ctrl-C
reaches the flight, which lands, and not the vehicle), and it dies with this process: it ends
when the control connection closes, and the kernel kills it if this process dies
(PR_SET_PDEATHSIG: strictly, when the thread that started it ends, so start it from the
thread that flies). `stop` asks it to end, then terminates, then kills it; an `atexit` hook
does the same for any still running.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
import weakref
from dataclasses import dataclass
from itertools import count
from multiprocessing.connection import Connection
from typing import Any

from cfvision.camera.ring import FrameRing, RingClock, RingSource, notify_pair, ring_bytes
from cfvision.flights.sim_child import ChildSimulator
from cfvision.sim.faults import Fault
from cfvision.sim.physics.vehicle import Touchdown, TruePose
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import LandingError

# Slots of the video ring: a receiver's few frames of buffer (at 30 fps, 133 ms of frames
# before the oldest unread one is lost).
RING_SLOTS = 4
# A child that has not said it is ready in this long (imports on a busy machine) has failed.
START_TIMEOUT_S = 60.0
# How long a request may take (the child answers from its main thread at once).
REQUEST_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 5.0
KILL_TIMEOUT_S = 2.0

_running: weakref.WeakSet[SimProcess] = weakref.WeakSet()


class SimProcessGoneError(RuntimeError):
    """The simulator's process ended (or never answered) before it was asked to stop."""


@atexit.register
def _stop_all() -> None:
    for sim in list(_running):
        sim.kill()


class RemoteFaults:
    """The child's fault schedule, as `FaultSchedule.add` is used in flight (tests, tools)."""

    def __init__(self, sim: SimProcess) -> None:
        self._sim = sim

    def add(self, fault: Fault) -> None:
        self._sim.request("add_fault", fault)


class RemoteServer:
    """What is read of the child's CRTP server."""

    def __init__(self, sim: SimProcess) -> None:
        self._sim = sim

    @property
    def packets_in(self) -> int:
        return int(self._sim.request("packets_in"))


@dataclass
class _LastReport:
    """What the child said as it stopped (the ground truth stays readable afterwards)."""

    report: dict[str, Any]

    @property
    def truth(self) -> TruePose:
        pose: TruePose = self.report["truth"]
        return pose


class SimProcess:
    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        *,
        slots: int = RING_SLOTS,
        ring: FrameRing | None = None,
        aideck_format: str | None = None,
    ) -> None:
        """`aideck_format` ("aideck-raw", "aideck-jpeg" or None): the child also serves its
        camera as an AI-deck stream on loopback (`aideck_url` once started)."""
        self.scenario = scenario
        self.seed = seed
        self.aideck_format = aideck_format
        self.aideck_url: str | None = None
        w, h = scenario.camera.resolution
        # the largest frame the camera makes: a corrupt one, gray turned into three channels
        if ring is None:
            try:
                ring = FrameRing.create(slots, 3 * w * h)
            except OSError as exc:  # a memfd is a file: `ulimit -f` limits it too
                raise ValueError(
                    f"simulator: cannot make the video ring's {ring_bytes(slots, 3 * w * h)}"
                    f" bytes of shared memory: {exc.strerror} (a file size limit applies to it;"
                    " --sim-in-process flies without one)"
                ) from None
        self.ring = ring
        self.clock = RingClock(self.ring)
        self.faults = RemoteFaults(self)
        self.server = RemoteServer(self)
        self._proc: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._wake: socket.socket | None = None
        self._lock = threading.Lock()
        self._ids = count(1)
        self._port: int | None = None
        self._host = "127.0.0.1"
        self._final: _LastReport | None = None
        self._source: RingSource | None = None
        self.pid: int | None = None
        self.exit_code: int | None = None
        self.stop_error = ""

    # --- life -------------------------------------------------------------------------------
    def start(self, port: int = 0, host: str = "127.0.0.1") -> int:
        """Starts the child and waits until it serves; returns its UDP port. Raises
        SimProcessGoneError if it fails to start (its error in the message)."""
        if self._proc is not None:
            raise RuntimeError("the simulator is already running")
        if not 0 <= port <= 65535:
            raise ValueError(f"port: must be 0..65535, got {port}")
        self._host = host
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        wake_w, wake_r = notify_pair()
        self._wake = wake_r
        try:
            fds = (theirs.fileno(), wake_w.fileno(), self.ring.fd)
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "cfvision.flights.sim_child",
                    "--control-fd",
                    str(fds[0]),
                    "--wake-fd",
                    str(fds[1]),
                    "--ring-fd",
                    str(fds[2]),
                ],
                pass_fds=fds,
                start_new_session=True,  # the terminal's Ctrl-C is the flight's, not the sim's
                stdin=subprocess.DEVNULL,
            )
            _running.add(self)
            self.pid = self._proc.pid
        finally:
            theirs.close()
            wake_w.close()
        self._conn = Connection(os.dup(ours.fileno()))
        ours.close()
        try:
            self._conn.send(self._setup(port, host))
            reply = self._await(START_TIMEOUT_S, "start")
            if reply[0] != "ready":
                raise SimProcessGoneError(f"the simulator did not start: {reply[1]}")
            self._port = int(reply[1]["port"])
            self.aideck_url = reply[1].get("aideck_url")
        except BaseException:
            self.stop()
            raise
        return self._port

    def _setup(self, port: int, host: str) -> dict[str, Any]:
        """What the child is told to simulate and serve."""
        return {"scenario": self.scenario, "seed": self.seed, "port": port, "host": host,
                "aideck_format": self.aideck_format}  # fmt: skip

    def _await(self, timeout_s: float, what: str) -> Any:
        """The next message from the child, waiting while it lives."""
        conn, proc = self._conn, self._proc
        assert conn is not None and proc is not None
        deadline = time.monotonic() + timeout_s
        while not conn.poll(0.05):
            if proc.poll() is not None:
                self.exit_code = proc.returncode
                raise SimProcessGoneError(
                    f"{what}: the simulator's process exited ({proc.returncode})"
                )
            if time.monotonic() > deadline:
                raise SimProcessGoneError(
                    f"{what}: the simulator did not answer in {timeout_s:.0f} s"
                )
        try:
            return conn.recv()
        except (EOFError, OSError) as exc:
            raise SimProcessGoneError(f"{what}: the simulator's process is gone") from exc

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None and self._final is None

    def request(self, op: str, *args: float | Fault) -> Any:
        """One request answered by the child (SimProcessGoneError once it is gone)."""
        with self._lock:
            if self._conn is None or not self.alive:
                raise SimProcessGoneError(f"{op}: the simulator's process is not running")
            rid = next(self._ids)
            try:
                self._conn.send((rid, op, args))
            except OSError as exc:
                raise SimProcessGoneError(f"{op}: the simulator's process is gone") from exc
            while True:
                # an answer to a request interrupted earlier (a signal) is left behind
                got, status, value = self._await(REQUEST_TIMEOUT_S, op)
                if got == rid:
                    break
        if status != "ok":
            raise RuntimeError(f"simulator: {op}: {value}")
        return value

    def stop(self) -> dict[str, Any]:
        """Ends the child, in every case; returns its last report ({} if it gave none)."""
        with self._lock:
            return self._stop_locked()

    def _stop_locked(self) -> dict[str, Any]:
        proc, conn = self._proc, self._conn
        if self._source is not None:
            self._source.interrupt()
        if proc is not None and self._final is None and proc.poll() is None and conn is not None:
            try:
                conn.send((0, "stop", ()))
                got = self._await(STOP_TIMEOUT_S, "stop")
                while got[0] != 0:  # the answer to a request a signal interrupted
                    got = self._await(STOP_TIMEOUT_S, "stop")
                self._final = _LastReport(got[2] if got[1] == "ok" else {})
            except (SimProcessGoneError, OSError, ValueError, TypeError, IndexError) as exc:
                self.stop_error = str(exc)
        if proc is not None:
            self._end(proc)
        if conn is not None:
            conn.close()
            self._conn = None
        if self._wake is not None:
            self._wake.close()
            self._wake = None
        _running.discard(self)
        return dict(self._final.report) if self._final is not None else {}

    def _end(self, proc: subprocess.Popen[bytes]) -> None:
        for step in (None, proc.terminate, proc.kill):
            if step is not None:
                with contextlib.suppress(OSError):
                    step()
            try:
                proc.wait(STOP_TIMEOUT_S if step is None else KILL_TIMEOUT_S)
                break
            except subprocess.TimeoutExpired:
                continue
        self.exit_code = proc.returncode

    def kill(self) -> None:
        """At exit: no question asked, the child is killed."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(KILL_TIMEOUT_S)

    def close(self) -> None:
        """`stop`, and the ring unmapped (after the reader is done with it)."""
        self.stop()
        self.ring.close()

    # --- the video link ---------------------------------------------------------------------
    def video_source(self) -> RingSource:
        """The camera's frames as a receiver gives them (one reader per flight)."""
        if self._wake is None:
            raise RuntimeError("the simulator is not started")
        if self._source is None:
            self._source = RingSource(
                self.ring,
                self._wake,
                self.scenario.camera.frame_period_s,
                alive=lambda: self.alive,
                clock=self.clock,
            )
        return self._source

    # --- where it runs ----------------------------------------------------------------------
    @property
    def port(self) -> int:
        if self._port is None:
            raise RuntimeError("the simulator is not started")
        return self._port

    @property
    def uri(self) -> str:
        return f"udp://{self._host}:{self.port}"

    # --- ground truth (the child's while it runs, its last report after) ---------------------
    def truth(self) -> TruePose:
        if self._final is not None:
            return self._final.truth
        pose: TruePose = self.request("truth")
        return pose

    def pose_at(self, t_s: float) -> TruePose:
        pose: TruePose = self.request("pose_at", t_s)
        return pose

    @property
    def touchdown(self) -> Touchdown | None:
        if self._final is not None:
            down: Touchdown | None = self._final.report["touchdown"]
            return down
        got: Touchdown | None = self.request("touchdown")
        return got

    def _crash(self) -> tuple[bool, str]:
        if self._final is not None:
            return bool(self._final.report["crashed"]), str(self._final.report["crash_reason"])
        crashed, reason = self.request("crash")
        return bool(crashed), str(reason)

    @property
    def crashed(self) -> bool:
        return self._crash()[0]

    @property
    def crash_reason(self) -> str:
        return self._crash()[1]

    def landing_error(self, target_x_m: float, target_y_m: float) -> LandingError | None:
        err: LandingError | None = self.request("landing_error", target_x_m, target_y_m)
        return err

    def sim_truth(self) -> dict[str, Any]:
        """`flights.simulated.sim_truth` of the child's world."""
        truth: dict[str, Any] = self.request("sim_truth")
        return truth

    def landing_truth(self, target_xy_m: tuple[float, float]) -> dict[str, Any]:
        """`flights.simulated.landing_truth` of the child's world."""
        truth: dict[str, Any] = self.request("landing_truth", *target_xy_m)
        return truth

    def status(self) -> dict[str, Any]:
        """The child's counts: its camera's frames, the ring's, its slowdown."""
        if self._final is not None:
            return {k: v for k, v in self._final.report.items() if k not in ("truth", "touchdown")}
        status: dict[str, Any] = self.request("status")
        return status

    @property
    def report(self) -> dict[str, Any]:
        """The child's last report (after `stop`; {} before, or if it gave none)."""
        return dict(self._final.report) if self._final is not None else {}


class InProcessSim(SimProcess):
    """The same simulator, ring and requests in this process (`cfvision fly --sim-in-process`):
    for what a child process cannot have, such as a file size limit (`ulimit -f`) too small for
    the ring's shared memory, which is a file too. It shares the GIL with the flight again."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        *,
        slots: int = RING_SLOTS,
        aideck_format: str | None = None,
    ) -> None:
        w, h = scenario.camera.resolution
        ring = FrameRing.create(slots, 3 * w * h, private=True)
        super().__init__(scenario, seed, slots=slots, ring=ring, aideck_format=aideck_format)
        self._child: ChildSimulator | None = None
        self._writer: socket.socket | None = None

    def start(self, port: int = 0, host: str = "127.0.0.1") -> int:
        if self._child is not None:
            raise RuntimeError("the simulator is already running")
        if not 0 <= port <= 65535:
            raise ValueError(f"port: must be 0..65535, got {port}")
        self._host = host
        self._writer, self._wake = notify_pair()
        self._child = ChildSimulator(self._setup(port, host), self.ring, self._writer)
        try:
            self._port = self._child.start(port, host)
        except BaseException:
            self.stop()
            raise
        self.aideck_url = self._child.aideck_url
        self.pid = os.getpid()
        return self._port

    @property
    def alive(self) -> bool:
        return self._child is not None and self._final is None

    def request(self, op: str, *args: float | Fault) -> Any:
        with self._lock:
            if self._child is None or not self.alive:
                raise SimProcessGoneError(f"{op}: the simulator is not running")
            return self._child.handle(op, args)

    def _stop_locked(self) -> dict[str, Any]:
        if self._source is not None:
            self._source.interrupt()
        if self._child is not None and self._final is None:
            self._final = _LastReport(self._child.stop())
            self.exit_code = 0
        for sock in (self._writer, self._wake):
            if sock is not None:
                sock.close()
        self._writer = self._wake = None
        return dict(self._final.report) if self._final is not None else {}

    def kill(self) -> None:
        self.stop()
