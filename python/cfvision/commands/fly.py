"""`cfvision fly`: take off, find the marker, align, lock on, approach and land in front of it.

With no `--uri` the built-in simulator is started in-process on a free UDP port and flown
through cflib exactly as a real Crazyflie would be (`--scenario`, `--seed` choose its world);
with `--uri radio://0/80/2M --camera N` the same code flies the real vehicle. Ctrl-C lands.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
from pathlib import Path
from typing import Any, TextIO

from cfvision.mission.flight import FlightOptions, fly
from cfvision.mission.runner import Status

HELP = "fly the mission: take off, find the marker, approach and land (simulator by default)"

EXIT_LANDED = 0
EXIT_ABORTED = 1
EXIT_USAGE = 2
EXIT_CRASHED = 3
STATUS_PERIOD_S = 0.2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--uri",
        help="cflib URI of a real Crazyflie (radio://0/80/2M, usb://0, udp://HOST:PORT);"
        " default: start the built-in simulator and fly it over udp://",
    )
    parser.add_argument(
        "--camera",
        help="camera index, video file or stream URL (default with --uri: 0;"
        " without --uri: the simulator's camera)",
    )
    parser.add_argument("--scenario", type=Path, help="simulator scenario TOML (no --uri)")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--config", type=Path, help="mission configuration TOML")
    parser.add_argument(
        "--backend",
        choices=("rust", "python"),
        default="rust",
        help="per-frame core: the Rust core or its pure-Python twin",
    )
    parser.add_argument(
        "--log-dir", type=Path, help="flight log folder (default: a new one under flights/)"
    )
    parser.add_argument("--record", action="store_true", help="write an annotated video")
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument(
        "--plot", action="store_true", help="write the flight report PNG (cfvision plot) at the end"
    )


class StatusLine:
    """A live one-line status on a terminal, every STATUS_PERIOD_S. The control loop only
    drops its latest Status here; a daemon thread writes it, so a paused terminal or a full
    pipe never blocks a tick."""

    def __init__(self, out: TextIO) -> None:
        self._out = out
        self._tty = out.isatty()
        self._width = 0
        self._latest: Status | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cfvision-status", daemon=True)
        self._thread.start()

    def __call__(self, s: Status) -> None:
        self._latest = s

    def _run(self) -> None:
        shown: Status | None = None
        while not self._stop.wait(STATUS_PERIOD_S):
            s = self._latest
            if s is not None and s is not shown:
                self._write(s)
                shown = s

    def _write(self, s: Status) -> None:
        dist = f"{s.distance_m:5.2f} m" if math.isfinite(s.distance_m) else "  --  "
        rate = f"{s.rate_hz:5.1f} Hz" if math.isfinite(s.rate_hz) else "  --  "
        batt = f"{s.battery_v:4.2f} V" if math.isfinite(s.battery_v) else " -- "
        line = f"t {s.t_s:6.1f} s  {s.state:<9} marker {dist}  loop {rate}  battery {batt}"
        if self._tty:
            self._out.write("\r" + line.ljust(self._width))
            self._width = len(line)
        else:
            self._out.write(line + "\n")
        self._out.flush()

    def end(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._tty and self._width:
            self._out.write("\n")
            self._out.flush()


def _human_summary(summary: dict[str, Any], out: TextIO) -> None:
    loop, frames = summary["loop"], summary["frames"]
    out.write(f"{summary['outcome']}: {summary['reason']}\n")
    out.write(
        f"  {summary['duration_s']:.1f} s; loop {loop['rate_hz_mean']:.1f} Hz mean"
        f" ({loop['rate_hz_p5']:.1f} Hz p5), latency {loop['latency_ms_p50']:.1f} ms p50"
        f" / {loop['latency_ms_p99']:.1f} ms p99, video latency {loop['video_latency_ms']:.0f} ms\n"
    )
    out.write(
        f"  frames: {frames['received']} received, {frames['processed']} processed,"
        f" {frames['detected']} with the marker, {frames['dropped']} dropped\n"
    )
    landing = summary.get("landing")
    if landing:
        out.write(
            f"  landed {100 * landing['error_m']:.1f} cm from the target spot"
            f" (x {100 * landing['x_m']:+.1f} cm, y {100 * landing['y_m']:+.1f} cm,"
            f" yaw {landing['yaw_error_deg']:+.1f} deg)\n"
        )
    out.write(f"  log: {summary['log_dir']}\n")


def _write_report(log_dir: str) -> None:
    """The flight report next to the log (stderr names it: stdout may be the JSON)."""
    from cfvision.flightlog.plot import FlightLogError, plot_flight

    try:
        print(f"report: {plot_flight(log_dir)}", file=sys.stderr)
    except (FlightLogError, OSError) as exc:  # the flight is over either way
        print(f"cfvision fly: --plot: {exc}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # cflib warns about its TOC cache on every connect; only its errors matter here.
    logging.getLogger("cflib").setLevel(logging.ERROR)
    status = None if args.json else StatusLine(sys.stderr)
    options = FlightOptions(
        uri=args.uri,
        camera=args.camera,
        scenario=args.scenario,
        seed=args.seed,
        config_path=args.config,
        backend=args.backend,
        log_dir=args.log_dir,
        record=args.record,
        on_status=status,
    )
    try:
        summary = fly(options)
    except ValueError as exc:  # configuration, scenario or arguments: nothing flew
        if status is not None:
            status.end()
        print(f"cfvision fly: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if status is not None:
        status.end()
    if args.json:
        print(json.dumps(summary["json"], allow_nan=False, default=str))
    else:
        _human_summary(summary["json"], sys.stdout)
    if getattr(args, "plot", False):
        _write_report(summary["json"]["log_dir"])
    outcome = summary["json"]["outcome"]
    return {"landed": EXIT_LANDED, "aborted": EXIT_ABORTED}.get(outcome, EXIT_CRASHED)
