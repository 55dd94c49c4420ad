"""`cfvision plot LOGDIR`: one flight log as a PNG report."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from cfvision.commands.errors import InputError

HELP = "turn a flight log folder into a PNG report (trajectory, yaw, errors, PID, NIS, loop)"

# What matplotlib's Agg, PDF, PS and SVG backends write (FigureCanvasBase filetypes).
OUT_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".pdf", ".svg", ".eps", ".ps")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log_dir", metavar="LOGDIR", help="a folder written by `cfvision fly`")
    parser.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help=f"image to write, one of {' '.join(OUT_SUFFIXES)} (default LOGDIR/report.png)",
    )


def _check_out(out: Path) -> None:
    if out.is_dir():
        raise InputError(f"--out {out}: is a directory; give a file name such as report.png")
    if out.suffix.lower() not in OUT_SUFFIXES:
        raise InputError(f"--out {out}: unknown image type; end the name in one of {OUT_SUFFIXES}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"--out {out}: no directory {parent}")


def run(args: argparse.Namespace) -> int:
    log_dir = Path(args.log_dir)
    if not log_dir.is_dir():
        raise InputError(
            f"LOGDIR {log_dir}: {'not a directory' if log_dir.exists() else 'no such directory'}"
        )
    if args.out is not None:
        _check_out(Path(args.out))
    # Imported here: matplotlib is slow to import and only this command needs it.
    from cfvision.flightlog.plot import FlightLogError, plot_flight

    try:
        out = plot_flight(log_dir, args.out)
    except FlightLogError as exc:
        raise InputError(f"LOGDIR {log_dir}: {str(exc).removeprefix('log_dir: ')}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"LOGDIR {log_dir}: flight.csv is not a readable log ({exc})") from None
    except OSError as exc:
        where = exc.filename or args.out or log_dir
        raise InputError(f"{where}: {exc.strerror or exc}") from None
    print(out)
    return 0
