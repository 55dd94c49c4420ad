"""`cfvision map`: a map of markers (each marker's pose in the origin marker's frame) from views
of them, by bundle adjustment (`vision.mapping`, `vision.bundle`), written as
`vision.marker_map.MarkerMap` YAML.

SOURCE is a video file, a folder of images (or one image); `--sim SCENARIO` renders views of a
scenario's markers instead (`sim.world.map_views`), through its camera's calibration.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cfvision.commands.errors import EXIT_OK, InputError, one_line
from cfvision.commands.inputs import (
    calibration_arg,
    int_arg,
    labelled_frames,
    number_arg,
    scenario_arg,
    seed_arg,
)

if TYPE_CHECKING:
    from cfvision.sim.world.scenario import Scenario
    from cfvision.vision.calibration import CameraCalibration
    from cfvision.vision.mapping import MapResult, View

HELP = "map several markers' poses (bundle adjustment) from a video, image folder or --sim"

OUT_SUFFIXES = (".yaml", ".yml")
SIM_VIEWS = 40


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "source", metavar="SOURCE", nargs="?", help="video file, folder of images, or an image"
    )
    parser.add_argument(
        "--sim",
        metavar="SCENARIO",
        help="render views of this scenario's markers instead of reading SOURCE",
    )
    parser.add_argument(
        "--dict", default=None, help="the markers' dictionary (default: --sim's, else required)"
    )
    parser.add_argument(
        "--marker-length",
        type=float,
        default=None,
        metavar="L",
        help="side of the markers' black squares, m (default: --sim's sizes, else required)",
    )
    parser.add_argument(
        "--length",
        action="append",
        default=[],
        metavar="ID=L",
        help="side of marker ID, m, where it differs from --marker-length (repeatable)",
    )
    parser.add_argument(
        "--calib",
        metavar="NAME|FILE",
        default=None,
        help="the camera's calibration (default: --sim's camera, else required)",
    )
    parser.add_argument("--out", metavar="FILE", default="map.yaml", help="the map, .yaml/.yml")
    parser.add_argument(
        "--origin",
        type=int,
        default=None,
        metavar="ID",
        help="the marker whose frame is the map's (default: --sim's [marker], else the marker "
        "seen in most views)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    sim = parser.add_argument_group("sim source")
    sim.add_argument("--views", type=int, default=SIM_VIEWS, help="views to render")
    sim.add_argument("--noise", type=float, default=2.0, help="sensor noise sigma, grey levels")
    sim.add_argument("--seed", type=int, default=0, help="seed of the path jitter and the noise")


# --- arguments ----------------------------------------------------------------------------
def _lengths(
    args: argparse.Namespace, scenario: Scenario | None
) -> tuple[float | None, dict[int, float]]:
    """The default side (None: only the ones given) and the sides by id."""
    by_id: dict[int, float] = {}
    default = args.marker_length
    if scenario is not None:
        by_id[scenario.marker.id] = scenario.marker.size_m
        by_id.update({m.id: m.size_m for m in scenario.markers})
        if default is not None:  # one side for all, as a user would say it
            by_id = {}
    elif default is None:
        raise InputError("--marker-length: required (the side of the markers' black squares, m)")
    if default is not None:
        number_arg(default, "--marker-length", 0.005, 5.0)
    for item in args.length:
        key, sep, value = item.partition("=")
        try:
            marker_id, length = int(key), float(value)
        except ValueError:
            marker_id, length = -1, math.nan
        if not sep or marker_id < 0:
            raise InputError(f"--length: expected ID=L (an id >= 0, a side in m), got {item!r}")
        by_id[marker_id] = number_arg(length, f"--length {marker_id}", 0.005, 5.0)
    return default, by_id


def _check_out(value: str) -> Path:
    out = Path(value)
    if out.suffix.lower() not in OUT_SUFFIXES:
        raise InputError(f"--out: a {', '.join(OUT_SUFFIXES)} file, got {out.name!r}")
    if out.is_dir():
        raise InputError(f"--out: {out} is a folder; give a file name such as map.yaml")
    return out


# --- sources ------------------------------------------------------------------------------
def _sim_views(
    args: argparse.Namespace, scenario: Scenario, dictionary: str, calib: CameraCalibration
) -> list[View]:
    """The rendered views, detected; a marker is kept only where its corners are in the part
    of the frame where the simulated lens is the calibration's (`LensModel.exact_radius`)."""
    from cfvision.sim.camera.render import Renderer
    from cfvision.sim.world.map_views import map_views
    from cfvision.vision.mapping import View

    detector = _detector(dictionary, calib)
    truth = Renderer(scenario.camera.calibration(scenario.source_dir), scenario.scene())
    views = []
    for label, image, R_W_C, p_W_C in map_views(scenario, args.views, args.seed, args.noise):
        exact = {k for k, (_, ok) in truth.all_true_corners(R_W_C, p_W_C).items() if ok}
        found = {d.id: d.corners for d in detector.detect(image) if d.id in exact}
        views.append(View(label, found))
    return views


def _detector(dictionary: str, calib: CameraCalibration) -> Any:
    from cfvision.vision.detector import MarkerDetector

    try:
        # Views are independent: no tracking from one to the next. The side only scales
        # the detector's own poses, which are not used.
        return MarkerDetector(dictionary, 0.2, camera=calib, tracking=False)
    except ValueError as exc:
        raise InputError(f"--dict: {exc}") from None


def _file_views(source: str, dictionary: str, calib: CameraCalibration) -> list[View]:
    from cfvision.camera.capture import to_gray
    from cfvision.vision.mapping import View

    if not Path(source).exists():
        raise InputError(f"SOURCE: no such file or folder {source!r}")
    detector = _detector(dictionary, calib)
    views = []
    for label, frame in labelled_frames(source):
        try:
            gray = to_gray(np.asarray(frame))
            if gray.shape[1::-1] != tuple(calib.image_size):
                raise InputError(
                    f"SOURCE: {label} is {gray.shape[1]}x{gray.shape[0]}, the calibration "
                    f"{calib.image_size[0]}x{calib.image_size[1]}"
                )
            found = {d.id: d.corners for d in detector.detect(gray)}
        except ValueError as exc:
            raise InputError(f"SOURCE: {label}: {one_line(str(exc))}") from None
        views.append(View(label, found))
    return views


# --- the run ------------------------------------------------------------------------------
def run(args: argparse.Namespace) -> int:
    from cfvision.vision.mapping import MappingError, build_map

    if (args.source is None) == (args.sim is None):
        raise InputError("SOURCE: give a video or image folder, or --sim SCENARIO (not both)")
    out = _check_out(args.out)
    scenario = scenario_arg(args.sim, "--sim") if args.sim is not None else None
    if scenario is not None:
        int_arg(args.views, "--views", 2, 10_000)
        number_arg(args.noise, "--noise", 0.0, 255.0)
        seed_arg(args.seed)
    dictionary = args.dict or (scenario.marker.dictionary if scenario is not None else None)
    if dictionary is None:
        raise InputError("--dict: required (the markers' dictionary, e.g. ARUCO_MIP_36h12)")
    if args.calib is not None:
        calib = calibration_arg(args.calib)
    elif scenario is not None:
        calib = scenario.camera.calibration(scenario.source_dir)
    else:
        raise InputError("--calib: required (the camera's calibration file)")
    default_length, lengths = _lengths(args, scenario)
    started = time.monotonic()
    if scenario is not None:
        views = _sim_views(args, scenario, dictionary, calib)
    else:
        views = _file_views(args.source, dictionary, calib)
    seen = sorted({m for v in views for m in v.corners})
    for m in seen:
        if m not in lengths:
            if default_length is None:
                raise InputError(f"--length: marker {m} is seen but has no side (add {m}=L)")
            lengths[m] = default_length
    origin = args.origin
    if origin is None:
        origin = scenario.marker.id if scenario is not None else _most_seen(views)
    try:
        result = build_map(views, lengths, origin, calib, dictionary)
    except MappingError as exc:
        raise InputError(str(exc)) from None
    try:
        result.marker_map.save(out)
    except OSError as exc:
        raise InputError(f"--out: cannot write {out}: {exc.strerror or exc}") from None
    summary = _summary(args, result, time.monotonic() - started, out)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_text(summary)
    return EXIT_OK


def _most_seen(views: list[View]) -> int:
    counts: dict[int, int] = {}
    for v in views:
        for m in v.corners:
            counts[m] = counts.get(m, 0) + 1
    if not counts:
        raise InputError(f"SOURCE: no marker found in any of the {len(views)} views")
    return min(counts, key=lambda m: (-counts[m], m))


def _summary(
    args: argparse.Namespace, result: MapResult, elapsed_s: float, out: Path
) -> dict[str, Any]:
    import cv2

    m = result.marker_map
    return {
        "source": args.sim if args.sim is not None else args.source,
        "dictionary": m.dictionary,
        "origin_id": m.origin_id,
        "markers": [
            {
                "id": x.marker_id,
                "length_m": x.length_m,
                "t_m": [round(float(v), 6) for v in x.t_map_O],
                "rvec": [round(float(v), 6) for v in cv2.Rodrigues(x.R_map_O)[0].reshape(3)],
                "sigma_t_m": [round(float(v), 6) for v in x.sigma_t_m],
                "sigma_angle_deg": round(float(x.sigma_angle_deg), 4),
            }
            for x in m.markers
        ],
        "reprojection_rms_px": round(float(m.reprojection_rms_px), 4),
        "views": result.views,
        "views_used": result.views_used,
        "observations_dropped": result.observations_dropped,
        "observations_unmodelled": result.observations_unmodelled,
        "iterations": result.bundle.iterations,
        "written": str(out),
        "elapsed_s": round(elapsed_s, 2),
    }


def _print_text(s: dict[str, Any]) -> None:
    print(
        f"map of {len(s['markers'])} markers ({s['dictionary']}, origin {s['origin_id']}) from "
        f"{s['views_used']} of {s['views']} views, reprojection RMS "
        f"{s['reprojection_rms_px']:.3f} px"
    )
    for x in s["markers"]:
        t = "  ".join(f"{v:+.4f}" for v in x["t_m"])
        st = " ".join(f"{1000 * v:.1f}" for v in x["sigma_t_m"])
        angle = math.degrees(float(np.linalg.norm(x["rvec"])))
        print(
            f"  id {x['id']:>4}  t {t} m  angle {angle:6.2f} deg  "
            f"1-sigma {st} mm, {x['sigma_angle_deg']:.2f} deg"
        )
    if s["observations_unmodelled"]:
        print(
            f"  {s['observations_unmodelled']} marker views left out: a corner where the "
            "calibration's model has no ray (the edge of the image)"
        )
    if s["observations_dropped"]:
        print(f"  {s['observations_dropped']} outlying marker views dropped")
    print(f"wrote {s['written']} ({s['elapsed_s']:.1f} s)", file=sys.stdout)
