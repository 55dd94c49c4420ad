"""The simulator's own process for a real-time flight (`flights.sim_process` starts it):

    python -m cfvision.flights.sim_child --control-fd C --wake-fd W --ring-fd R

It runs the `Simulator` (CRTP over UDP on loopback, as `cfvision sim` does) and its camera,
whose frames go into the shared video ring (`camera.ring`) as they are delivered, the video
link's latency after their exposure; or, told an `aideck_format`, out as an AI-deck WiFi
stream on loopback (`sim.camera.aideck_stream`), as a deck would send them. The control
connection (descriptor C, a `multiprocessing.connection.Connection`) brings the scenario
first and then requests for the ground truth, faults to add and `stop`, each answered in
turn. The process ends when told to stop or when that connection closes (the flight's
process is gone), and never on the terminal's Ctrl-C (it is in a session of its own, and
ignores SIGINT and SIGHUP besides): the flight lands on it while the vehicle flies on here.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import signal
import socket
import sys
import threading
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.camera.ring import FrameRing, notify
from cfvision.flights.simulated import landing_truth, sim_camera_for, sim_truth
from cfvision.sim.camera.aideck_stream import AideckStreamServer
from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.faults import Fault
from cfvision.sim.firmware.supervisor import Supervisor, SupervisorInputs
from cfvision.sim.world.scenario import Scenario

U8 = npt.NDArray[np.uint8]
# How often the simulated clock is published to the ring (its readers clamp to the world time
# published, so this bounds how far behind the world they may read it).
CLOCK_PUBLISH_S = 0.002
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """Linux: SIGKILL when the flight's process dies, whatever this one is doing (the closed
    control connection covers the rest)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def _record_supervisor(supervisor: Supervisor) -> list[tuple[float, str]]:
    """The supervisor's state changes (simulated time, state name), for the report."""
    seen: list[tuple[float, str]] = []
    update = supervisor.update

    def recorded(inputs: SupervisorInputs) -> None:
        before = supervisor.state
        update(inputs)
        if supervisor.state != before:
            seen.append((inputs.t_s, supervisor.state.name))

    supervisor.update = recorded  # type: ignore[method-assign]
    return seen


class ChildSimulator:
    def __init__(self, setup: dict[str, Any], ring: FrameRing, wake: socket.socket) -> None:
        scenario: Scenario = setup["scenario"]
        seed = int(setup["seed"])
        self.sim = Simulator(scenario, seed=seed)
        self.camera = sim_camera_for(self.sim.world, scenario, seed)
        self.supervisor = _record_supervisor(self.sim.world.firmware.supervisor)
        self.ring = ring
        self.wake = wake
        # `cfvision fly --sim-camera aideck-*`: the camera also served as an AI-deck stream
        fmt = setup.get("aideck_format")
        self.aideck = (
            None
            if fmt is None
            else AideckStreamServer(image_format=str(fmt).removeprefix("aideck-"))
        )
        self.write_errors = 0
        self._stop = threading.Event()
        self._publisher = threading.Thread(target=self._publish, name="sim-clock", daemon=True)

    def start(self, port: int, host: str) -> int:
        bound = self.sim.start(port=port, host=host)
        self.ring.publish_clock(*self.sim.clock.origin())
        self._publisher.start()
        if self.aideck is not None:
            self.aideck.start()
        self.camera.start(self._on_frame, clock=self.sim.clock.now_s)
        return bound

    @property
    def aideck_url(self) -> str | None:
        return None if self.aideck is None else self.aideck.url

    def _publish(self) -> None:
        while not self._stop.wait(CLOCK_PUBLISH_S):
            self.ring.publish_clock(*self.sim.clock.origin())

    def _on_frame(self, image: U8, t_capture_s: float) -> None:
        # the camera's delivery thread, the link's latency after the exposure
        if self.aideck is not None:
            self.aideck.publish_frame(image, t_capture_s)
            return
        try:
            self.ring.publish_clock(*self.sim.clock.origin())  # the clock as of this frame
            self.ring.write(image, t_capture_s, self.sim.clock.now_s())
        except ValueError:
            self.write_errors += 1
            return
        notify(self.wake)

    def handle(self, op: str, args: tuple[Any, ...]) -> Any:
        sim = self.sim
        if op == "truth":
            return sim.truth()
        if op == "pose_at":
            return sim.pose_at(float(args[0]))
        if op == "touchdown":
            return sim.touchdown
        if op == "crash":
            return sim.crashed, sim.crash_reason
        if op == "landing_error":
            return sim.landing_error(float(args[0]), float(args[1]))
        if op == "add_fault":
            fault = args[0]
            if not isinstance(fault, Fault):
                raise TypeError(f"add_fault: expected a Fault, got {type(fault).__name__}")
            sim.faults.add(fault)
            return None
        if op == "packets_in":
            return sim.server.packets_in
        if op == "sim_truth":
            return sim_truth(sim.world)
        if op == "landing_truth":
            return landing_truth(sim.world, (float(args[0]), float(args[1])))
        if op == "status":
            return self.status()
        if op == "aideck_drop":  # the deck's WiFi goes: every client's connection closed
            if self.aideck is None:
                raise ValueError("aideck_drop: the simulator serves no AI-deck stream")
            self.aideck.drop_clients()
            return None
        raise ValueError(f"op: unknown request {op!r}")

    def status(self) -> dict[str, Any]:
        return {
            "pid": os.getpid(),
            "camera": dict(self.camera.counts),
            "ring_written": self.ring.written,
            "ring_write_errors": self.write_errors,
            "slowdown_s": self.sim.clock.slowdown_s,
            "error": None if self.sim.error is None else repr(self.sim.error),
            "aideck": None if self.aideck is None else self.aideck.status(),
        }

    def stop(self) -> dict[str, Any]:
        self._stop.set()
        self.camera.stop()
        if self.aideck is not None:
            self.aideck.stop()
        self.sim.stop()
        return {
            **self.status(),
            "truth": self.sim.truth(),
            "touchdown": self.sim.touchdown,
            "crashed": self.sim.crashed,
            "crash_reason": self.sim.crash_reason,
            "supervisor": list(self.supervisor),
        }


def serve(conn: Connection, ring: FrameRing, wake: socket.socket) -> int:
    """The child's whole life: set up, say `ready` (or why not), answer until `stop`."""
    try:
        setup = conn.recv()
        child = ChildSimulator(setup, ring, wake)
        port = child.start(int(setup.get("port", 0)), str(setup.get("host", "127.0.0.1")))
    except Exception as exc:
        with contextlib.suppress(OSError):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return 1
    conn.send(("ready", {"port": port, "pid": os.getpid(), "aideck_url": child.aideck_url}))
    while True:
        try:
            rid, op, args = conn.recv()
        except (EOFError, OSError):  # the flight's process is gone: so is the vehicle
            child.stop()
            return 0
        if op == "stop":
            conn.send((rid, "ok", child.stop()))
            return 0
        try:
            reply: tuple[Any, ...] = (rid, "ok", child.handle(op, args))
        except Exception as exc:
            reply = (rid, "error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except OSError:
            child.stop()
            return 0


def main(argv: list[str] | None = None) -> int:
    # The flight lands on a Ctrl-C or a hang-up; the simulated vehicle must fly on meanwhile.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    _die_with_parent()
    parser = argparse.ArgumentParser(prog="cfvision.flights.sim_child")
    parser.add_argument("--control-fd", type=int, required=True)
    parser.add_argument("--wake-fd", type=int, required=True)
    parser.add_argument("--ring-fd", type=int, required=True)
    args = parser.parse_args(argv)
    conn = Connection(args.control_fd)
    wake = socket.socket(fileno=args.wake_fd)
    ring = FrameRing.attach(args.ring_fd)
    try:
        return serve(conn, ring, wake)
    except Exception:
        traceback.print_exc(file=sys.stderr)
        return 1
    finally:
        conn.close()
        wake.close()
        ring.close()


if __name__ == "__main__":
    sys.exit(main())
