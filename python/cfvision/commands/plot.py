"""`cfvision plot LOGDIR`: one flight log as a PNG report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "turn a flight log folder into a PNG report (trajectory, yaw, errors, PID, NIS, loop)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log_dir", metavar="LOGDIR", help="a folder written by `cfvision fly`")
    parser.add_argument(
        "--out", metavar="FILE", default=None, help="PNG to write (default LOGDIR/report.png)"
    )


def run(args: argparse.Namespace) -> int:
    # Imported here: matplotlib is slow to import and only this command needs it.
    from cfvision.flightlog.plot import FlightLogError, plot_flight

    try:
        out = plot_flight(Path(args.log_dir), args.out)
    except FlightLogError as exc:
        print(f"cfvision plot: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0
