"""`cfvision view LOGDIR`: a recorded flight (flight.csv, summary.json, and flight.avi when
it was recorded with --record) in the Rerun view that `cfvision fly --view` shows live.

    cfvision view flights/20260101-120000               # served: `rerun URI` opens it
    cfvision view flights/20260101-120000 --save f.rrd  # to a file: `rerun f.rrd` opens it
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from cfvision.commands.errors import InputError
from cfvision.commands.viewing import serve_until_interrupted, view_args

HELP = "replay a flight log in the Rerun view (served live, or --save FILE.rrd)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log_dir", type=Path, metavar="LOGDIR", help="a flight's log folder")
    parser.add_argument(
        "--save",
        type=Path,
        metavar="FILE.rrd",
        help="write the view to this file and exit (default: serve it until Ctrl-C)",
    )


def run(args: argparse.Namespace) -> int:
    view_args(args.save is None, args.save, "the live view", "--save")
    from cfvision.flightlog.plot import FlightLogError
    from cfvision.view.recording import open_recording
    from cfvision.view.replay import replay

    if not args.log_dir.is_dir():
        raise InputError(f"LOGDIR {args.log_dir}: not a folder")
    recording = open_recording(args.log_dir.name, serve=args.save is None, save=args.save)
    try:
        scene = replay(args.log_dir, recording)
    except FlightLogError as exc:
        recording.close()
        raise InputError(str(exc)) from None
    print(
        f"cfvision view: {scene.rows} rows, {scene.frames} frames of {args.log_dir}",
        file=sys.stderr,
    )
    if recording.uri is None:
        recording.close()
        print(f"saved: {args.save}")
        return 0
    with contextlib.suppress(KeyboardInterrupt):
        serve_until_interrupted(recording.uri, "cfvision view")
    recording.close(timeout_s=1.0)
    return 0
