"""`cfvision marker`: a marker (or a ChArUco board) to print at its true size."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cfvision.commands.errors import InputError

HELP = "write a marker or a ChArUco calibration board to print at true scale (PDF, SVG or PNG)"


def _squares(text: str) -> tuple[int, int]:
    rows, sep, cols = text.lower().partition("x")
    if not sep or not rows.strip().isdigit() or not cols.strip().isdigit():
        raise argparse.ArgumentTypeError(f"expected ROWSxCOLS such as 5x7, got {text!r}")
    return int(rows), int(cols)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from cfvision.vision.sheet import PAPERS_MM

    parser.add_argument("--dict", default="ARUCO_MIP_36h12", help="marker dictionary")
    parser.add_argument("--id", type=int, default=24, help="marker id")
    parser.add_argument(
        "--size-mm", type=float, default=200.0, help="side of the marker's outer black square"
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        default="marker.pdf",
        help="output file; .pdf or .svg (vector, exact size) or .png (raster at --dpi)",
    )
    parser.add_argument("--paper", choices=sorted(PAPERS_MM), default="a4", help="page size")
    parser.add_argument("--dpi", type=int, default=300, help="resolution of a .png")
    parser.add_argument(
        "--charuco",
        metavar="ROWSxCOLS",
        type=_squares,
        default=None,
        help="write a ChArUco calibration board of this many squares instead of one marker",
    )
    parser.add_argument(
        "--square-mm", type=float, default=30.0, help="ChArUco: side of a chessboard square"
    )
    parser.add_argument(
        "--marker-mm", type=float, default=22.0, help="ChArUco: side of a marker in its square"
    )
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")


def run(args: argparse.Namespace) -> int:
    from cfvision.vision.sheet import SheetError, charuco_sheet, marker_sheet, write_sheet

    out = Path(args.out)
    if out.is_dir():
        raise InputError(f"--out: {out} is a folder; give a file name such as marker.pdf")
    if out.exists() and not args.force:
        raise InputError(f"--out: {out} exists (use --force to overwrite)")
    try:
        if args.charuco is not None:
            sheet = charuco_sheet(
                args.dict, args.charuco, args.square_mm, args.marker_mm, paper=args.paper
            )
        else:
            sheet = marker_sheet(args.dict, args.id, args.size_mm, paper=args.paper)
        written = write_sheet(sheet, out, dpi=args.dpi)
    except (SheetError, ValueError) as exc:
        raise InputError(str(exc)) from exc
    except OSError as exc:
        raise InputError(f"--out: cannot write {out}: {exc.strerror or exc}") from exc
    for note in sheet.notes:
        print(f"cfvision marker: note: {note}", file=sys.stderr)
    print(f"wrote {written} ({sheet.caption[0]}; {args.paper.upper()}, print at 100 %)")
    return 0
