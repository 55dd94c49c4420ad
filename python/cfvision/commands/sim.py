"""`cfvision sim`: the simulated Crazyflie on loopback, for any cflib program, until Ctrl-C;
with `--aideck-port`, its camera too, served as an AI-deck's WiFi image stream."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from types import FrameType
from typing import TYPE_CHECKING

from cfvision.commands.errors import InputError
from cfvision.commands.inputs import int_arg, number_arg, scenario_arg, seed_arg

if TYPE_CHECKING:
    from cfvision.sim.camera.aideck_stream import AideckStreamServer
    from cfvision.sim.camera.camera import SimCamera
    from cfvision.sim.drivers.simulator import Simulator
    from cfvision.sim.world.scenario import Scenario

HELP = "run the simulated Crazyflie (CRTP over UDP) until Ctrl-C"
DEFAULT_PORT = 19850  # the first port cflib's udp driver scans


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help="UDP port (the default is the one cflib scans; 0 picks a free one)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument(
        "--scenario", metavar="FILE", help="scenario TOML (docs/scenario.md); default: thesis"
    )
    parser.add_argument(
        "--fidelity",
        action="store_true",
        help="instead of serving: fly each response of docs/sim-fidelity.md through cflib,"
        " print the table (exit 1 if a row that should hold does not)",
    )
    parser.add_argument("--json", action="store_true", help="with --fidelity: print JSON")
    parser.add_argument(
        "--aideck-port",
        type=int,
        default=None,
        metavar="PORT",
        help="also serve the simulated camera as an AI-deck WiFi stream (CPX over TCP) on"
        " this port of --host, for `cfvision fly --uri ... --camera aideck://HOST:PORT`"
        " (the deck's own port is 5000; 0 picks a free one)",
    )
    parser.add_argument(
        "--aideck-format",
        choices=("raw", "jpeg"),
        default="raw",
        help="with --aideck-port: raw Bayer frames or JPEG, as the deck's streamer sends",
    )
    parser.add_argument(
        "--status-every",
        type=float,
        default=5.0,
        metavar="S",
        help="print the vehicle's state every S seconds (0: never)",
    )


def _status_line(sim: Simulator) -> str:
    pose = sim.truth()
    world = sim.world
    state = world.firmware.supervisor.state.name.lower().replace("_", " ")
    crash = f", crashed: {sim.crash_reason}" if sim.crashed else ""
    foreign = sim.server.packets_foreign
    ignored = f"  ignored {foreign} packets from other senders" if foreign else ""
    return (
        f"t={pose.t_s:7.1f} s  x={pose.x_m:+.2f} y={pose.y_m:+.2f} z={pose.z_m:.2f} m  "
        f"yaw={math.degrees(pose.yaw_rad):+6.1f} deg  vbat={world.vbat_v:.2f} V  {state}{crash}"
        f"{ignored}"
    )


class AideckDeck:
    """The simulated camera, rendering on the simulator's clock, served as an AI-deck."""

    def __init__(self, camera: SimCamera, server: AideckStreamServer) -> None:
        self.camera = camera
        self.server = server

    @classmethod
    def start(
        cls,
        sim: Simulator,
        scenario: Scenario,
        seed: int,
        host: str,
        port: int,
        image_format: str,
    ) -> AideckDeck:
        from cfvision.flights.simulated import sim_camera_for
        from cfvision.sim.camera.aideck_stream import AideckStreamServer

        server = AideckStreamServer(host, port, image_format)
        server.start()
        camera = sim_camera_for(sim.world, scenario, seed)
        camera.start(server.publish_frame, clock=sim.clock.now_s)
        return cls(camera, server)

    def stop(self) -> None:
        self.camera.stop()
        self.server.stop()


def _fidelity(scenario: Scenario, seed: int, as_json: bool) -> int:
    from cfvision.evaluation.fidelity import measure_all, render_markdown

    figures = measure_all(scenario, seed)
    failed = [f for f in figures if f.held and not f.ok]
    if as_json:
        rows = [f.to_dict() for f in figures]
        print(json.dumps({"seed": seed, "scenario": scenario.name, "rows": rows, "ok": not failed}))
    else:
        print(render_markdown(figures))
    return 1 if failed else 0


def run(args: argparse.Namespace) -> int:
    from cfvision.sim.drivers.simulator import Simulator
    from cfvision.sim.wire.server import is_loopback

    int_arg(args.port, "--port", 0, 65535)
    number_arg(args.status_every, "--status-every", 0.0, 86400.0)
    seed_arg(args.seed)
    scenario = scenario_arg(args.scenario)
    if args.fidelity:
        return _fidelity(scenario, args.seed, args.json)
    if args.json:
        raise InputError("--json: only with --fidelity")
    aideck_port = getattr(args, "aideck_port", None)
    if aideck_port is not None:
        int_arg(aideck_port, "--aideck-port", 0, 65535)
    sim = Simulator(scenario, seed=args.seed)
    try:
        port = sim.start(port=args.port, host=args.host)
    except OSError as exc:
        raise InputError(
            f"--host/--port: cannot bind {args.host}:{args.port}: {exc.strerror or exc}"
        ) from None
    deck: AideckDeck | None = None
    if aideck_port is not None:
        try:
            image_format = getattr(args, "aideck_format", "raw")
            deck = AideckDeck.start(sim, scenario, args.seed, args.host, aideck_port, image_format)
        except OSError as exc:
            sim.stop()
            raise InputError(
                f"--aideck-port: cannot bind {args.host}:{aideck_port}: {exc.strerror or exc}"
            ) from None
    if not is_loopback(args.host):
        print(
            f"cfvision sim: warning: --host {args.host} is not loopback: the link has no "
            "authentication, and whoever on the network sends first owns the vehicle",
            file=sys.stderr,
        )
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    print(
        f"cfvision sim: simulated Crazyflie at udp://{args.host}:{port} "
        f"(scenario {scenario.name!r}, seed {args.seed}); Ctrl-C to stop",
        flush=True,
    )
    if deck is not None:
        print(
            f"cfvision sim: AI-deck camera stream ({deck.server.image_format}) at"
            f" {deck.server.url}",
            flush=True,
        )
    try:
        while not stop.wait(args.status_every if args.status_every > 0 else 1.0):
            if sim.error is not None:
                print(f"cfvision sim: simulator failed: {sim.error!r}", file=sys.stderr)
                return 1
            if args.status_every > 0:
                print(_status_line(sim), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if deck is not None:
            deck.stop()
        sim.stop()
        signal.signal(signal.SIGTERM, previous)
    print("cfvision sim: stopped", flush=True)
    return 0
