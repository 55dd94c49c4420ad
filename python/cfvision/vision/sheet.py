"""Printable sheets: one marker at its true size, or a ChArUco calibration board, on a page.

Everything is laid out in millimetres on the page and drawn as filled rectangles, so a PDF or
SVG holds the exact geometry (a printer at 100 % reproduces it) and a PNG is a raster of it at
the dpi asked for. The marker's size is the side of its outer black square, the length the
pose estimate is given (`marker_length_m`), as OpenCV counts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from cfvision.vision.dictionaries import aruco_dictionary

MM_PER_INCH = 25.4
PAPERS_MM: dict[str, tuple[float, float]] = {
    "a4": (210.0, 297.0),
    "letter": (215.9, 279.4),
    "a3": (297.0, 420.0),
}
FORMATS = (".pdf", ".svg", ".png")
# Most printers leave 3-5 mm at each edge unprinted; what must print stays this far inside.
PRINT_MARGIN_MM = 5.0
# The white around the black border that the detector needs: one module is the usual
# recommendation; less than this is refused (the paper's own edge then touches the border).
MIN_QUIET_ZONE_MM = 5.0
SCALE_BAR_MM = 100.0
# Room under the cut line for the scale bar and the two lines of text.
_FOOTER_MM = 34.0


class SheetError(ValueError):
    """A sheet that cannot be laid out or written as asked (the message says why)."""


@dataclass(frozen=True)
class Rect:
    """A filled black rectangle in page millimetres (origin bottom-left, y up)."""

    x_mm: float
    y_mm: float
    w_mm: float
    h_mm: float


@dataclass(frozen=True)
class Sheet:
    """A laid-out page: black rectangles, a dashed cut line, a scale bar and text."""

    paper: str
    width_mm: float
    height_mm: float
    pattern: tuple[Rect, ...]
    pattern_box_mm: tuple[float, float, float, float]  # x, y, w, h of the pattern's outline
    cut_box_mm: tuple[float, float, float, float]
    quiet_zone_mm: float
    scale_bar_mm: tuple[float, float]  # x, y of its left end
    caption: tuple[str, ...]
    notes: tuple[str, ...] = ()


def _runs_to_rects(black: NDArray[np.bool_], unit_mm: float, x0: float, y_top: float) -> list[Rect]:
    """Rectangles covering the black cells of a binary image (row 0 at the top), one per run
    of black cells in a row, runs repeated on the rows below merged into one taller rect."""
    rects: list[Rect] = []
    open_runs: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row
    rows = black.shape[0]
    for r in range(rows + 1):
        runs: set[tuple[int, int]] = set()
        if r < rows:
            row = np.concatenate(([False], black[r], [False]))
            edges = np.flatnonzero(row[1:] != row[:-1])
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)}
        for run in [k for k in open_runs if k not in runs]:
            r0 = open_runs.pop(run)
            c0, c1 = run
            rects.append(
                Rect(
                    x0 + c0 * unit_mm, y_top - r * unit_mm, (c1 - c0) * unit_mm, (r - r0) * unit_mm
                )
            )
        for run in runs:
            open_runs.setdefault(run, r)
    return rects


def _fraction_mm(value_mm: float) -> Fraction:
    return Fraction(value_mm).limit_denominator(1000)


def marker_sheet(dictionary: str, marker_id: int, size_mm: float, paper: str = "a4") -> Sheet:
    """One marker of `size_mm` (outer black square) centred at the top of the page."""
    aruco = aruco_dictionary(dictionary)
    if not 0 <= marker_id < aruco.bytesList.shape[0]:
        raise SheetError(
            f"--id: {dictionary} has ids 0..{aruco.bytesList.shape[0] - 1}, got {marker_id}"
        )
    if not (math.isfinite(size_mm) and size_mm > 0):
        raise SheetError(f"--size-mm: must be a positive number, got {size_mm}")
    width = _paper(paper)[0]
    modules = aruco.markerSize + 2
    image = cv2.aruco.generateImageMarker(aruco, marker_id, modules, borderBits=1)
    module_mm = size_mm / modules
    quiet = min(module_mm, (width - size_mm) / 2.0)
    if quiet < MIN_QUIET_ZONE_MM:
        raise SheetError(
            f"--size-mm: a {size_mm:g} mm marker needs a page at least "
            f"{size_mm + 2 * MIN_QUIET_ZONE_MM:g} mm wide for its white border; {paper} is "
            f"{width:g} mm (try --paper a3 or a smaller --size-mm)"
        )
    notes = []
    if quiet < module_mm:
        notes.append(
            f"white border {quiet:.1f} mm (less than one module, {module_mm:.1f} mm): "
            "mount the cut-out on a white or plain background"
        )
    caption = (
        f"{dictionary}  id {marker_id}  {size_mm:g} mm (outer black square; "
        f"marker_length_m = {size_mm / 1000:g})",
        "print at 100 % / actual size (no fit-to-page); the bar must measure 100 mm; "
        "cut along the dashed line",
    )
    what = f"a {size_mm:g} mm marker"
    square = (size_mm, size_mm)
    return _laid_out(paper, image < 128, module_mm, square, quiet, caption, what, tuple(notes))


def charuco_sheet(
    dictionary: str,
    squares: tuple[int, int],
    square_mm: float,
    marker_mm: float,
    paper: str = "a4",
) -> Sheet:
    """A ChArUco board of `squares` = (rows, cols), as `cv2.aruco.CharucoBoard` lays it out."""
    rows, cols = squares
    if rows < 2 or cols < 2:
        raise SheetError(f"--charuco: at least 2x2 squares, got {rows}x{cols}")
    if not (math.isfinite(square_mm) and square_mm > 0):
        raise SheetError(f"--square-mm: must be a positive number, got {square_mm}")
    if not (math.isfinite(marker_mm) and 0 < marker_mm < square_mm):
        raise SheetError(
            f"--marker-mm: must be positive and less than --square-mm ({square_mm:g}), "
            f"got {marker_mm}"
        )
    aruco = aruco_dictionary(dictionary)
    needed = (rows * cols + 1) // 2
    if needed > aruco.bytesList.shape[0]:
        raise SheetError(
            f"--charuco: {rows}x{cols} needs {needed} markers, {dictionary} has "
            f"{aruco.bytesList.shape[0]}"
        )
    width = _paper(paper)[0]
    board_w, board_h = cols * square_mm, rows * square_mm
    if board_w + 2 * PRINT_MARGIN_MM > width:
        raise SheetError(
            f"--charuco: the board is {board_w:g} mm wide, {paper} prints "
            f"{width - 2 * PRINT_MARGIN_MM:g} mm"
        )
    # A pixel size that divides the square, the marker's module and its offset in the square,
    # so OpenCV's raster of the board is exact and its runs become exact rectangles.
    modules = aruco.markerSize + 2
    parts = [
        _fraction_mm(square_mm),
        _fraction_mm(marker_mm / modules),
        _fraction_mm((square_mm - marker_mm) / 2),
    ]
    unit = parts[0]
    for part in parts[1:]:
        unit = Fraction(
            math.gcd(unit.numerator * part.denominator, part.numerator * unit.denominator),
            unit.denominator * part.denominator,
        )
    px_w, px_h = int(cols * square_mm / unit), int(rows * square_mm / unit)
    if px_w * px_h > 40_000_000:
        raise SheetError("--square-mm/--marker-mm: choose sizes in whole tenths of a millimetre")
    board = cv2.aruco.CharucoBoard((cols, rows), square_mm / 1000, marker_mm / 1000, aruco)
    image = board.generateImage((px_w, px_h), marginSize=0, borderBits=1)
    quiet = min(square_mm / 2, (width - board_w) / 2.0 - PRINT_MARGIN_MM)
    caption = (
        f"ChArUco {rows}x{cols}  {dictionary}  square {square_mm:g} mm  marker {marker_mm:g} mm",
        "print at 100 % / actual size; glue flat on a rigid board; the bar must measure 100 mm",
    )
    return _laid_out(
        paper, image < 128, float(unit), (board_w, board_h), quiet, caption,
        f"a {board_h:g} mm tall board",
    )  # fmt: skip


def _laid_out(
    paper: str,
    black: NDArray[np.bool_],
    unit_mm: float,
    size_mm: tuple[float, float],
    quiet: float,
    caption: tuple[str, ...],
    what: str,
    notes: tuple[str, ...] = (),
) -> Sheet:
    """The pattern (`black` cells of `unit_mm`, `size_mm` = w, h in all) centred across the
    page and as high as its white border and the printer's margin allow, the cut line that
    border out, the scale bar and caption under it."""
    width, height = _paper(paper)
    w, h = size_mm
    x0 = (width - w) / 2.0
    y_top = height - max(quiet + PRINT_MARGIN_MM, x0)
    _check_footer(y_top - h - quiet, paper, what)
    return Sheet(
        paper=paper,
        width_mm=width,
        height_mm=height,
        pattern=tuple(_runs_to_rects(black, unit_mm, x0, y_top)),
        pattern_box_mm=(x0, y_top - h, w, h),
        cut_box_mm=(x0 - quiet, y_top - h - quiet, w + 2 * quiet, h + 2 * quiet),
        quiet_zone_mm=quiet,
        scale_bar_mm=(_scale_bar_x(width), y_top - h - quiet - 14.0),
        caption=caption,
        notes=notes,
    )


def _paper(paper: str) -> tuple[float, float]:
    try:
        return PAPERS_MM[paper.lower()]
    except KeyError:
        raise SheetError(f"--paper: one of {', '.join(PAPERS_MM)}, got {paper!r}") from None


def _scale_bar_x(width_mm: float) -> float:
    return (width_mm - SCALE_BAR_MM) / 2.0


def _check_footer(cut_bottom_mm: float, paper: str, what: str) -> None:
    if cut_bottom_mm - _FOOTER_MM < PRINT_MARGIN_MM:
        raise SheetError(f"{what} and its scale bar do not fit on {paper} (try --paper a3)")


def write_sheet(sheet: Sheet, out: Path, dpi: int = 300) -> Path:
    """Writes the sheet as PDF, SVG or PNG (by the suffix of `out`)."""
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise SheetError(f"--out: a {', '.join(FORMATS)} file, got {out.name!r}")
    if not 30 <= dpi <= 2400:
        raise SheetError(f"--dpi: 30..2400, got {dpi}")
    # Imported here: matplotlib is slow to import and only this needs it.
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    w, h = sheet.width_mm, sheet.height_mm
    fig = Figure(figsize=(w / MM_PER_INCH, h / MM_PER_INCH))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, h)
    ax.set_axis_off()
    polys = [
        [
            (r.x_mm, r.y_mm),
            (r.x_mm + r.w_mm, r.y_mm),
            (r.x_mm + r.w_mm, r.y_mm + r.h_mm),
            (r.x_mm, r.y_mm + r.h_mm),
        ]
        for r in sheet.pattern
    ]
    ax.add_collection(
        PolyCollection(polys, facecolors="black", edgecolors="none", antialiased=False)
    )
    cx, cy, cw, ch = sheet.cut_box_mm
    ax.add_patch(
        matplotlib.patches.Rectangle(
            (cx, cy), cw, ch, fill=False, edgecolor="0.55", linewidth=0.5, linestyle=(0, (4, 3))
        )
    )
    bx, by = sheet.scale_bar_mm
    ax.plot([bx, bx + SCALE_BAR_MM], [by, by], color="black", linewidth=0.8, solid_capstyle="butt")
    for tick in range(0, int(SCALE_BAR_MM) + 1, 10):
        length = 3.0 if tick % 50 == 0 else 1.5
        ax.plot([bx + tick, bx + tick], [by, by + length], color="black", linewidth=0.5)
    ax.text(bx + SCALE_BAR_MM / 2, by - 2.0, "100 mm", fontsize=7, ha="center", va="top")
    for i, line in enumerate(sheet.caption):
        ax.text(w / 2, by - 9.0 - 5.0 * i, line, fontsize=7, ha="center", va="top")
    out.parent.mkdir(parents=True, exist_ok=True)
    metadata = {"Title": sheet.caption[0]} if suffix == ".pdf" else None
    fig.savefig(out, dpi=dpi, metadata=metadata)
    return out
