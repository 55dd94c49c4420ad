"""`cfvision fly`: take off, find the marker, align, lock on, approach and land in front of it.

With no `--uri` the built-in simulator is started in a process of its own on a free UDP port
and flown through cflib exactly as a real Crazyflie would be, its camera's frames coming over
shared memory as a receiver's would (`--scenario`, `--seed` choose its world);
with `--uri radio://0/80/2M --camera N` (or `--camera aideck://HOST`, the AI-deck's WiFi
stream) the same code flies the real vehicle; `--sim-camera aideck-raw` sends the simulator's
frames through that AI-deck path. Ctrl-C, SIGTERM or SIGHUP lands (a second one cuts the
motors); every ending is in the summary.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from cfvision.commands.errors import EXIT_INTERRUPTED, InputError, debug_requested, one_line
from cfvision.commands.inputs import (
    camera_arg,
    check_pipeline,
    config_arg,
    config_calibration,
    files_named,
    log_format_arg,
    route_arg,
    scenario_arg,
    seed_arg,
    uri_arg,
)
from cfvision.commands.viewing import add_view_arguments, view_args
from cfvision.flights.realtime import SIM_CAMERAS, FlightOptions, fly
from cfvision.flights.signals import FlightInterrupt
from cfvision.mission.config import MissionConfig
from cfvision.mission.runner import Status

if TYPE_CHECKING:
    from cfvision.sim.world.scenario import Scenario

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
        help="camera index, video file, stream URL or the AI-deck's WiFi stream"
        " aideck://HOST[:PORT] (port 5000 by default; README: the AI-deck camera)"
        " (default with --uri: 0; without --uri: the simulator's camera)",
    )
    parser.add_argument(
        "--sim-camera",
        choices=SIM_CAMERAS,
        default="direct",
        help="without --uri, how the simulator's frames reach the mission: direct (in-process),"
        " or served as an AI-deck WiFi stream on loopback and read back as a deck's would be,"
        " raw Bayer (aideck-raw) or JPEG (aideck-jpeg)",
    )
    parser.add_argument(
        "--scenario", type=Path, help="simulator scenario TOML (docs/scenario.md; no --uri)"
    )
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--config", type=Path, help="mission configuration TOML")
    parser.add_argument(
        "--mission",
        type=Path,
        help="a route over a marker map (TOML: map_file, [[waypoints]], land_at): fly to each"
        " waypoint in turn, then land (README: flying a route between markers)",
    )
    parser.add_argument(
        "--backend",
        choices=("rust", "python"),
        default="rust",
        help="per-frame core: the Rust core or its pure-Python twin",
    )
    parser.add_argument(
        "--log-dir",
        type=Path,
        help="flight log folder, new or empty (one that holds anything is refused, so no"
        " flight is overwritten; default: a new timestamped one under flights/)",
    )
    parser.add_argument("--record", action="store_true", help="write an annotated video")
    parser.add_argument(
        "--log-format",
        default="csv",
        metavar="csv,mcap",
        help="the flight log's formats: csv (flight.csv, always written), mcap (adds"
        " flight.mcap with Foxglove schemas: camera, poses, ticks; needs cfvision[mcap])",
    )
    parser.add_argument(
        "--cycles",
        type=int,
        default=1,
        help="fly the mission this many times, charging on the pad in between (the Qi deck;"
        " the mission config's [recharge] section, the scenario's [charger] table)",
    )
    parser.add_argument(
        "--sim-in-process",
        action="store_true",
        help="run the simulator in this process instead of its own (no shared memory: for a"
        " file size limit, ulimit -f, too small for the video ring)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    parser.add_argument(
        "--plot", action="store_true", help="write the flight report PNG (cfvision plot) at the end"
    )
    add_view_arguments(parser, live="--view", save="--view-save")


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

    @property
    def mid_line(self) -> bool:
        """Whether the terminal's cursor is after a status line (a notice starts a new one)."""
        return self._tty and self._width > 0

    def end(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._tty and self._width:
            self._out.write("\n")
            self._out.flush()
            self._width = 0


def _num(value: Any, fmt: str, unit: str = "") -> str:
    """A number for the summary, or "--" where there is none (a flight that never flew has
    no loop rate)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return f"{value:{fmt}}{unit}"
    return "--"


def _cm(value_m: Any, fmt: str) -> str:
    if isinstance(value_m, (int, float)) and not isinstance(value_m, bool):
        return _num(100.0 * value_m, fmt, " cm")
    return "--"


# What the summary says of where the vehicle came down, by how the flight ended.
_CAME_DOWN = {
    "landed": "landed",
    "landed_early": "landed early",
    "motors_stopped": "motors stopped; came down",
    "crashed": "crashed; came down",
}


def _human_summary(summary: dict[str, Any], out: TextIO) -> None:
    loop = summary.get("loop") or {}
    frames = summary.get("frames") or {}
    ending = summary.get("ending", "")
    out.write(f"{summary['outcome']}: {summary['reason']}\n")
    if ending == "not_flown":
        out.write("  did not take off\n")
    else:
        out.write(
            f"  {_num(summary.get('duration_s'), '.1f')} s;"
            f" loop {_num(loop.get('rate_hz_mean'), '.1f', ' Hz')} mean"
            f" ({_num(loop.get('rate_hz_p5'), '.1f', ' Hz')} p5),"
            f" latency {_num(loop.get('latency_ms_p50'), '.1f', ' ms')} p50"
            f" / {_num(loop.get('latency_ms_p99'), '.1f', ' ms')} p99,"
            f" video latency {_num(loop.get('video_latency_ms'), '.0f', ' ms')}\n"
        )
        out.write(
            f"  frames: {frames.get('received', 0)} received,"
            f" {frames.get('processed', 0)} processed,"
            f" {frames.get('detected', 0)} with the marker, {frames.get('dropped', 0)} dropped\n"
        )
    landing = summary.get("landing")
    if landing and ending in _CAME_DOWN:
        reached = "" if ending == "landed" else "not reached: "
        out.write(
            f"  {_CAME_DOWN[ending]} {_cm(landing.get('error_m'), '.1f')} from the"
            f" target spot ({reached}x {_cm(landing.get('x_m'), '+.1f')},"
            f" y {_cm(landing.get('y_m'), '+.1f')},"
            f" yaw {_num(landing.get('yaw_error_deg'), '+.1f', ' deg')})\n"
        )
    elif ending in _CAME_DOWN and ending != "landed":
        out.write(f"  {_CAME_DOWN[ending].split(';')[0]}\n")
    for c in summary.get("cycles") or []:
        out.write(f"  {_cycle_line(c)}\n")
    route = summary.get("route")
    if route:
        _route_lines(route, out)
    stream = summary.get("camera_stream")
    if stream:
        out.write(f"  {_stream_line(stream)}\n")
    log_info = summary.get("log") or {}
    incomplete = "" if log_info.get("complete", True) else " (incomplete)"
    out.write(f"  log: {summary['log_dir']}{incomplete}\n")


def _stream_line(stream: dict[str, Any]) -> str:
    """The camera stream's frames, rate, gaps, skipped packets and how it ended."""
    packets = stream.get("packets") or {}
    line = (
        f"camera stream {stream.get('source')}: {stream.get('frames', 0)} frames"
        f" at {_num(stream.get('fps_measured'), '.1f', ' fps')}, {stream.get('gaps', 0)} gaps"
        f" (longest {_num(stream.get('longest_gap_s'), '.2f', ' s')}),"
        f" {packets.get('skipped', 0)} bad packets skipped"
    )
    if stream.get("ended"):
        line += f"; ended: {stream['ended']}"
    return line


def _cycle_line(c: dict[str, Any]) -> str:
    """One landing of `--cycles`: where it came down, and the charge after it."""
    line = f"cycle {c['cycle']} attempt {c['attempt']}: {c['outcome']}"
    if c.get("landing_error_m") is not None:
        pad = "on the pad" if c.get("on_pad") else "off the pad"
        line += f", {_cm(c['landing_error_m'], '.1f')} from the pad centre ({pad})"
    truth = c.get("sim") or {}
    if truth.get("pad_distance_m") is not None:
        line += f" [sim: {_cm(truth['pad_distance_m'], '.1f')}]"
    if c.get("charge_s") is not None:
        line += (
            f"; charged {_num(c['charge_s'], '.0f', ' s')}"
            f" {_num(c.get('battery_start_v'), '.2f', ' V')}"
            f" -> {_num(c.get('battery_end_v'), '.2f', ' V')}"
            f" (pm.state {', '.join(c.get('pm_states') or []) or '?'})"
        )
    return line


def _route_lines(route: dict[str, Any], out: TextIO) -> None:
    """The route's waypoints reached (and, in the simulator, how far from their true spot)."""
    out.write(
        f"  route: {route.get('waypoints_reached', 0)} of {route.get('waypoints_planned', 0)}"
        " waypoints reached\n"
    )
    for w in route.get("waypoints", []):
        truth = w.get("truth") or {}
        where = ""
        if truth:
            where = (
                f", {_cm(truth.get('error_m'), '.1f')} from its spot"
                f" (height {_cm(truth.get('z_m'), '+.1f')},"
                f" yaw {_num(truth.get('yaw_error_deg'), '+.1f', ' deg')})"
            )
        out.write(
            f"    waypoint {int(w.get('leg', 0)) + 1}: marker {w.get('marker')} at"
            f" {_num(w.get('t_s'), '.1f', ' s')}{where}\n"
        )


def _log_problem(summary: dict[str, Any]) -> str:
    """One line on what the flight log is missing, "" if it is whole."""
    info = summary.get("log") or {}
    if info.get("complete", True):
        return ""
    parts = []
    if info.get("error"):
        parts.append(
            f"{info['error']} ({info.get('rows', 0)} whole rows kept,"
            f" {info.get('rows_lost', 0)} lost)"
        )
    if not info.get("summary_written", True):
        parts.append(f"summary.json not written: {info.get('summary_error') or 'unknown error'}")
    return f"the flight log in {summary['log_dir']} is incomplete: " + "; ".join(parts)


def _write_report(log_dir: str) -> None:
    """The flight report next to the log (stderr names it: stdout may be the JSON)."""
    from cfvision.flightlog.plot import FlightLogError, plot_flight

    try:
        print(f"report: {plot_flight(log_dir)}", file=sys.stderr)
    except (FlightLogError, OSError) as exc:  # the flight is over either way
        print(f"cfvision fly: --plot: {exc}", file=sys.stderr)


def _notice(status: StatusLine | None) -> Callable[[str], None]:
    """One stderr line per signal notice. Written straight to the descriptor: the caller is a
    signal handler, which must not re-enter the buffered stream the main thread may be in."""

    def notice(msg: str) -> None:
        lead = "\n" if status is not None and status.mid_line else ""
        line = f"{lead}cfvision fly: {one_line(msg)}\n"
        try:
            os.write(sys.stderr.fileno(), line.encode("utf-8", "replace"))
        except (OSError, ValueError, AttributeError):  # no descriptor (a captured stream)
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.write(line)

    return notice


def load_inputs(args: argparse.Namespace) -> tuple[MissionConfig, Scenario | None]:
    """Every argument checked and every file read before anything starts: the mission
    configuration (and the calibration it names) and, for the simulator, the scenario; with
    `--mission`, the route (checked against its map and the configuration)."""
    if args.uri is not None:
        uri_arg(args.uri)
        if args.scenario is not None:
            raise InputError("--scenario: only for the simulator (leave out --uri)")
        if getattr(args, "sim_in_process", False):
            raise InputError("--sim-in-process: only for the simulator (leave out --uri)")
        if args.camera is not None:
            camera_arg(args.camera)
        if getattr(args, "sim_camera", "direct") != "direct":
            raise InputError("--sim-camera: only for the simulator (leave out --uri)")
    elif args.camera is not None:
        raise InputError(
            "--camera: needs --uri (the simulator has its own camera; --sim-camera aideck-raw"
            " serves it as an AI-deck stream)"
        )
    seed_arg(args.seed)
    if args.cycles < 1:
        raise InputError(f"--cycles: must be at least 1, got {args.cycles}")
    log_format_arg(args.log_format)
    view_args(args.view, args.view_save, "--view", "--view-save")
    config = config_arg(args.config)
    calibration = config_calibration(config, args.config)
    scenario = scenario_arg(args.scenario) if args.uri is None else None
    where = files_named(scenario=args.scenario, config=args.config)
    check_pipeline(config, scenario, args.backend, calibration, where)
    route = getattr(args, "mission", None)
    if route is not None:
        route_arg(route, config, scenario)
    return config, scenario


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # cflib logs a failed connect with its traceback, and warns about its TOC cache on every
    # connect; the link's own errors say what matters in one line (--debug shows cflib's).
    debug = getattr(args, "debug", False) or debug_requested(sys.argv[1:])
    logging.getLogger("cflib").setLevel(logging.ERROR if debug else logging.CRITICAL)
    config, scenario = load_inputs(args)
    mission = getattr(args, "mission", None)
    route = route_arg(mission, config, scenario) if mission is not None else None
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
        handle_signals=True,
        on_notice=_notice(status),
        config=config,
        scenario_obj=scenario,
        view_serve=args.view,
        view_save=args.view_save,
        log_formats=log_format_arg(args.log_format),
        cycles=args.cycles,
        sim_in_process=args.sim_in_process,
        route=route,
        sim_camera=getattr(args, "sim_camera", "direct"),
    )
    try:
        try:
            summary = fly(options)
        finally:
            if status is not None:
                status.end()
    except FlightInterrupt:  # a signal before take-off: its notice said so, nothing flew
        return EXIT_INTERRUPTED
    except ValueError as exc:  # configuration, scenario or arguments: nothing flew
        print(f"cfvision fly: {exc}", file=sys.stderr)
        return EXIT_USAGE
    js = summary["json"]
    if args.json:
        print(json.dumps(js, allow_nan=False, default=str), flush=True)
    else:
        _human_summary(js, sys.stdout)
        sys.stdout.flush()
    if js.get("ending") == "not_flown":
        print(f"cfvision fly: not flown: {one_line(js['reason'])}", file=sys.stderr)
    problem = _log_problem(js)
    if problem:
        print(f"cfvision fly: {one_line(problem)}", file=sys.stderr)
    if getattr(args, "plot", False) and js.get("log", {}).get("summary_written", True):
        _write_report(js["log_dir"])
    outcome = js["outcome"]
    return {"landed": EXIT_LANDED, "aborted": EXIT_ABORTED}.get(outcome, EXIT_CRASHED)
