"""Command-line values checked once, for every command: files and numbers.

Each function raises `InputError` whose message names the option (`--scenario my.toml: no
such file`), so a command reads its files and checks its numbers before it starts anything.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

from cfvision.commands.errors import InputError
from cfvision.link.cflib_link import SCHEMES as LINK_SCHEMES

if TYPE_CHECKING:
    from cfvision.mission.config import MissionConfig
    from cfvision.mission.route import Route
    from cfvision.sim.world.scenario import Scenario
    from cfvision.vision.calibration import CameraCalibration

# The largest seed: numpy's generators take any non-negative int, but seeds are written to
# JSON and CSV, where a 64-bit integer is what other tools read back.
MAX_SEED = 2**63 - 1

# The link schemes cflib has drivers for (cflib/crtp/*driver.py) and the forms its radio, USB
# and UDP drivers parse: radio://DEVICE/CHANNEL[/RATE[/ADDRESS]][?rate_limit=N] (DEVICE an
# index or a dongle serial), usb://N, udp://HOST:PORT.
URI_SCHEMES = tuple(s.removesuffix("://") for s in LINK_SCHEMES)
_RADIO_URI = re.compile(
    r"^radio://(\d{1,9}|[0-9A-Fa-f]{10,})(/\d{1,3}(/(250K|1M|2M)(/[0-9A-Fa-f]{1,10})?)?)?/?"
    r"(\?rate_limit=\d+)?$"
)
_USB_URI = re.compile(r"^usb://\d{1,9}$")


def scenario_arg(path: str | Path | None, flag: str = "--scenario") -> Scenario:
    """The scenario file `path` (the thesis scenario for None)."""
    from cfvision.sim.world.scenario import Scenario

    if path is None:
        return Scenario()
    try:
        return Scenario.from_file(path)
    except ValueError as exc:
        raise InputError(f"{flag} {exc}") from None


def config_arg(path: str | Path | None, flag: str = "--config") -> MissionConfig:
    """The mission configuration file `path` (the defaults for None)."""
    from cfvision.mission.config import load_config

    try:
        return load_config(path)
    except ValueError as exc:
        raise InputError(f"{flag} {exc}") from None


def config_calibration(
    config: MissionConfig, path: str | Path | None = None, flag: str = "--config"
) -> CameraCalibration | None:
    """The calibration file the mission configuration (from `path`) names, read now (None:
    none named)."""
    from cfvision.vision.calibration import CameraCalibration

    calibration_file = config.camera.calibration_file
    if not calibration_file:
        return None
    try:
        return CameraCalibration.from_name_or_file(calibration_file)
    except ValueError as exc:
        where = flag if path is None else f"{flag} {path}"
        raise InputError(f"{where}: camera.calibration_file: {exc}") from None


def calibration_arg(value: str, flag: str = "--calib") -> CameraCalibration:
    """A built-in calibration's name or a calibration file."""
    from cfvision.vision.calibration import BUILTIN_CALIBRATIONS, CameraCalibration

    try:
        return CameraCalibration.from_name_or_file(value)
    except ValueError as exc:
        hint = ""
        if not Path(value).exists():
            hint = f" (built-in calibrations: {', '.join(sorted(BUILTIN_CALIBRATIONS))})"
        raise InputError(f"{flag}: {exc}{hint}") from None


def seed_arg(value: int, flag: str = "--seed") -> int:
    if not 0 <= value <= MAX_SEED:
        raise InputError(f"{flag}: must be in [0, 2^63 - 1], got {value}")
    return value


def number_arg(
    value: float,
    flag: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
) -> float:
    """`value` if finite and in [lo, hi] ((lo, hi] with lo_open)."""
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise InputError(f"{flag}: must be a finite number in {left}{lo:g}, {hi:g}], got {value}")
    return value


def int_arg(value: int, flag: str, lo: int, hi: int | None = None) -> int:
    if value < lo or (hi is not None and value > hi):
        shown = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise InputError(f"{flag}: must be {shown}, got {value}")
    return value


def log_format_arg(value: str, flag: str = "--log-format") -> tuple[str, ...]:
    """The flight log's formats ("csv", "mcap", "csv,mcap"); mcap only if it is installed."""
    from cfvision.flightlog.mcap_log import McapUnavailableError, parse_log_formats, require_mcap

    try:
        formats = parse_log_formats(value, flag)
        if "mcap" in formats:
            require_mcap(flag)
    except (ValueError, McapUnavailableError) as exc:
        raise InputError(str(exc)) from None
    return formats


def uri_arg(uri: str, flag: str = "--uri") -> str:
    """A cflib URI of a known scheme; radio, USB and UDP URIs checked for their drivers' form
    (cflib raises bare Exceptions, or worse, on a malformed one)."""
    scheme, sep, rest = uri.partition("://")
    if not sep or scheme not in URI_SCHEMES or not rest:
        raise InputError(
            f"{flag}: {uri!r} is not a Crazyflie URI; expected one of "
            + ", ".join(f"{s}://..." for s in URI_SCHEMES)
            + " (e.g. radio://0/80/2M)"
        )
    if scheme == "radio":
        if not _RADIO_URI.match(uri):
            raise InputError(
                f"{flag}: {uri!r} is not a radio URI; expected radio://DEVICE/CHANNEL/RATE"
                "[/ADDRESS], e.g. radio://0/80/2M or radio://0/80/2M/E7E7E7E7E7"
            )
        parts = uri.split("?")[0].split("/")
        if len(parts) > 3 and parts[3] and not 0 <= int(parts[3]) <= 125:
            raise InputError(f"{flag}: {uri!r}: the radio channel must be in [0, 125]")
    elif scheme == "usb" and not _USB_URI.match(uri):
        raise InputError(f"{flag}: {uri!r} is not a USB URI; expected usb://N, e.g. usb://0")
    elif scheme == "udp":
        parsed = urlparse(uri)
        try:
            port = parsed.port
        except ValueError:
            port = None
        if not parsed.hostname or port is None or port == 0:
            raise InputError(
                f"{flag}: {uri!r} is not a UDP URI; expected udp://HOST:PORT,"
                " e.g. udp://127.0.0.1:19850"
            )
    return uri


def camera_arg(spec: str, flag: str = "--camera") -> str:
    """A camera index, a stream URL (an AI-deck's aideck://HOST[:PORT] checked), or an existing
    video file or device."""
    from cfvision.camera.aideck import AideckUrl, is_aideck_spec

    text = spec.strip()
    if is_aideck_spec(text):
        try:
            AideckUrl.parse(text)
        except ValueError as exc:
            raise InputError(f"{flag}: {str(exc).removeprefix('camera: ')}") from None
        return spec
    if text.lstrip("-").isdigit():
        if int(text) < 0:
            raise InputError(f"{flag}: a camera index must be >= 0, got {spec}")
        return spec
    if "://" in text:
        return spec
    path = Path(text)
    if not path.exists():
        raise InputError(f"{flag}: {spec!r} is no camera index, stream URL or existing file")
    if path.is_dir():
        raise InputError(f"{flag}: {spec!r} is a directory, not a video file or device")
    return spec


def files_named(**paths: str | Path | None) -> str:
    """ "--scenario a.toml and --config b.toml" for the files given (for errors that come from
    their combination)."""
    named = [f"--{flag} {path}" for flag, path in paths.items() if path is not None]
    return " and ".join(named) or "the defaults"


def check_pipeline(
    config: MissionConfig,
    scenario: Scenario | None,
    backend: str,
    calibration: CameraCalibration | None,
    where: str,
) -> None:
    """Builds the detector and the per-frame core a flight would build (`flights.realtime.fly`)
    for `config` in `scenario` (None: a real vehicle), so what they refuse is refused before
    anything starts; `calibration` is the one the configuration names (None: none)."""
    from cfvision.flights.simulated import config_for_sim
    from cfvision.mission.build import FrameCoreAdapter, VisionDetector
    from cfvision.vision.calibration import CameraCalibration

    try:
        if scenario is not None:
            if calibration is None or "camera.calibration_file" not in config.explicit:
                calibration = scenario.camera.calibration(scenario.source_dir)
            config = config_for_sim(config, scenario)
        elif calibration is None:
            calibration = CameraCalibration.default()
        VisionDetector(config, calibration, backend)
        FrameCoreAdapter(config, calibration, backend)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {exc}") from None


def out_dir_arg(path: str | Path, flag: str) -> Path:
    """A folder to write into, existing or to be made: refused if it, or the nearest of its
    parents that exists, is not a directory (checked before anything is written)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{flag} {out}: exists and is not a directory")
    parent = out
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(f"{flag} {out}: {parent} is not a directory")
    return out


def board_squares(text: str) -> tuple[int, int]:
    """An argparse type for a board's `ROWSxCOLS` (`--charuco 5x7`)."""
    rows, sep, cols = text.lower().partition("x")
    if not sep or not rows.strip().isdigit() or not cols.strip().isdigit():
        raise argparse.ArgumentTypeError(f"expected ROWSxCOLS such as 7x5, got {text!r}")
    return int(rows), int(cols)


def labelled_frames(arg: str) -> Iterator[tuple[str, Any]]:
    """(label, frame) of every image of SOURCE: a video (labelled with its frame numbers), an
    image, or a folder of them (`cfvision detect`'s sources); a bad one is an InputError."""
    from cfvision.commands.detect import FrameError, sources_of

    try:
        for source in sources_of(arg):
            for index, frame in source.frames():
                label = source.label if not source.is_video else f"{source.label} frame {index}"
                yield label, frame
    except FrameError as exc:
        raise InputError(f"SOURCE: {exc}") from None


def route_arg(path: str | Path, config: MissionConfig, scenario: Scenario | None) -> Route:
    """The route of `--mission`, checked against its map and the configuration and, in the
    simulator, against the scenario's markers (each waypoint's truth is computed from them),
    every error in one line naming the file."""
    from cfvision.flights.route_truth import spot_in_world
    from cfvision.flights.simulated import config_for_sim
    from cfvision.mission.route import configure, landing_offset, legs_for, load_route

    try:
        route = load_route(path)
        flown = configure(route, config if scenario is None else config_for_sim(config, scenario))
        if scenario is not None:
            for leg in legs_for(route, flown):
                spot_in_world(scenario, leg.marker_id, leg.servo_standoff_m, leg.lateral_m)
            landing_offset(route, flown)
    except ValueError as exc:
        message = str(exc)
        if not message.startswith(f"{path}: "):
            message = f"{path}: {message}"
        raise InputError(f"--mission {message}") from None
    return route
