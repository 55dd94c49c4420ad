"""A route over a marker map: waypoints in front of mapped markers, then a landing at one.

A route file (TOML) names a marker map (as `cfvision map` writes it; a relative path is
relative to the route file) and the waypoints in order, each given by a mapped marker and
where to stop in front of it (its frame M, docs/frames.md: `offset_m` along the marker's
axis, `lateral_m` to the viewer's right, facing the marker), the height to hold there and
how long to hold; `land_at` is the marker the route lands in front of, as a mission without
a route does (`approach.standoff_m`, then the blind stretch):

    map_file = "map.yaml"

    [[waypoints]]
    marker = 7
    offset_m = 0.5
    hold_s = 1.0

    [[waypoints]]
    marker = 12
    offset_m = 0.6
    lateral_m = 0.1
    height_m = 0.4

    [land_at]          # or: land_at = 24
    marker = 24

Each leg is flown by the mission's own states (search, align, lock, approach) with the core
re-targeted to the leg's marker: the map re-expressed relative to it (every mapped marker in
view still localises), shifted by the lateral offset, with the waypoint's stand-off as the
forward setpoint. Any error is a `RouteError` naming the key (`waypoints[1].marker: ...`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cfvision.config_fields import check_ranged, documented, ranged
from cfvision.config_files import MAX_FILE_BYTES, load_toml
from cfvision.mission.config import ConfigError, MissionConfig

if TYPE_CHECKING:
    from cfvision.vision.marker_map import MarkerMap


class RouteError(ValueError):
    """A route file or one of its keys is wrong; the message names the key."""


@dataclass(frozen=True)
class Waypoint:
    """A stop in front of one mapped marker (its frame M), facing it."""

    marker: int = ranged(0, 0, 4095, "the mapped marker to stop in front of")
    offset_m: float = ranged(0.5, 0.2, 3.0, "distance in front of the marker plane")
    lateral_m: float = ranged(
        0.0, -1.0, 1.0, "offset along the marker's y axis (to the viewer's right)"
    )
    height_m: float = ranged(
        math.nan, 0.1, 1.5, "height held there; NaN (left out): flight.hover_height_m"
    )
    hold_s: float = ranged(1.0, 0.0, 60.0, "hold this long once arrived, then the next leg")


@dataclass(frozen=True)
class Landing:
    """The marker to land in front of (at `approach.standoff_m`, as without a route)."""

    marker: int = ranged(0, 0, 4095, "the mapped marker to land in front of")
    lateral_m: float = ranged(
        0.0, -1.0, 1.0, "offset along the marker's y axis (to the viewer's right)"
    )
    height_m: float = ranged(
        math.nan, 0.1, 1.5, "height of the approach; NaN (left out): flight.hover_height_m"
    )


@dataclass(frozen=True)
class Route:
    map_file: str = documented("", "the marker map (YAML, `cfvision map`)")
    waypoints: tuple[Waypoint, ...] = ()
    land_at: Landing = dataclasses.field(default_factory=Landing)

    def marker_ids(self) -> list[int]:
        return [w.marker for w in self.waypoints] + [self.land_at.marker]


@dataclass(frozen=True)
class Leg:
    """What the mission flies on one leg: the core's target marker and setpoints."""

    index: int
    marker_id: int
    servo_standoff_m: float  # the forward setpoint of the vision servo
    lateral_m: float  # the marker-frame lateral offset the servo holds (the map is shifted)
    height_m: float
    hold_s: float
    lands: bool  # the last leg: approach, blind stretch, land

    @property
    def name(self) -> str:
        return f"land at {self.marker_id}" if self.lands else f"waypoint {self.index + 1}"


# --- reading ---------------------------------------------------------------------------------
def _fill(key: str, cls: type[Any], table: object) -> Any:
    if not isinstance(table, Mapping):
        raise RouteError(f"{key}: expected a table, got {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for name, value in table.items():
        if name not in fields:
            raise RouteError(f"{key}.{name}: unknown key; known keys: {sorted(fields)}")
        try:
            values[name] = check_ranged(f"{key}.{name}", fields[name], value)
        except (TypeError, ValueError) as exc:
            raise RouteError(str(exc)) from None
    if "marker" not in values:
        raise RouteError(f"{key}.marker: missing (the mapped marker's id)")
    return cls(**values)


def route_from_mapping(data: Mapping[str, Any], base_dir: str | Path = ".") -> Route:
    """A Route from parsed TOML; a relative `map_file` is taken relative to `base_dir`."""
    known = {"map_file", "waypoints", "land_at"}
    for key in data:
        if key not in known:
            raise RouteError(f"{key}: unknown key; known keys: {sorted(known)}")
    map_file = data.get("map_file")
    if not isinstance(map_file, str) or not map_file:
        raise RouteError(f"map_file: expected the marker map's file name, got {map_file!r}")
    if not Path(map_file).is_absolute():
        map_file = str(Path(base_dir) / map_file)
    raw = data.get("waypoints", [])
    if not isinstance(raw, list):
        raise RouteError(f"waypoints: expected a list of tables [[waypoints]], got {raw!r}")
    waypoints = tuple(_fill(f"waypoints[{i}]", Waypoint, w) for i, w in enumerate(raw))
    if "land_at" not in data:
        raise RouteError("land_at: missing (the marker to land in front of)")
    land = data["land_at"]
    if isinstance(land, int) and not isinstance(land, bool):
        land = {"marker": land}
    landing = _fill("land_at", Landing, land)
    return Route(map_file, waypoints, landing)


def load_route(path: str | Path) -> Route:
    """The route in the TOML file at `path`; a RouteError starting with the path."""
    p = Path(path)
    try:
        return route_from_mapping(load_toml(p, MAX_FILE_BYTES), p.parent)
    except ValueError as exc:
        message = str(exc)
        if not message.startswith(f"{p}: "):
            message = f"{p}: {message}"
        raise RouteError(message) from None


# --- against the map and the mission -----------------------------------------------------
def load_route_map(route: Route) -> MarkerMap:
    from cfvision.vision.marker_map import MarkerMap, MarkerMapError

    try:
        return MarkerMap.load(route.map_file)
    except MarkerMapError as exc:
        raise RouteError(f"map_file: {exc}") from None


def configure(route: Route, config: MissionConfig) -> MissionConfig:
    """The mission config for flying `route`: the route's map as `marker.map_file` and the
    first leg's marker as the target (with its mapped size). RouteError if a marker of the
    route is not in the map, or a height is not below `safety.max_height_m`."""
    mapped = load_route_map(route)
    for key, marker_id in _marker_keys(route):
        if marker_id not in mapped.ids:
            raise RouteError(
                f"{key}: marker {marker_id} is not in {route.map_file} (ids {list(mapped.ids)})"
            )
    for key, height in _height_keys(route):
        if math.isfinite(height) and height >= config.safety.max_height_m:
            raise RouteError(
                f"{key}: {height:g} m must be below safety.max_height_m"
                f" ({config.safety.max_height_m:g} m)"
            )
    first = route.marker_ids()[0]
    try:
        return config.replace(
            "marker", map_file=route.map_file, id=first, length_m=mapped.marker(first).length_m
        )
    except ConfigError as exc:
        raise RouteError(f"map_file: {exc}") from None


def _marker_keys(route: Route) -> list[tuple[str, int]]:
    keys = [(f"waypoints[{i}].marker", w.marker) for i, w in enumerate(route.waypoints)]
    return [*keys, ("land_at.marker", route.land_at.marker)]


def _height_keys(route: Route) -> list[tuple[str, float]]:
    keys = [(f"waypoints[{i}].height_m", w.height_m) for i, w in enumerate(route.waypoints)]
    return [*keys, ("land_at.height_m", route.land_at.height_m)]


def legs_for(route: Route, config: MissionConfig) -> tuple[Leg, ...]:
    """The legs the mission flies: one per waypoint, then the landing."""
    hover = config.flight.hover_height_m

    def height(h: float) -> float:
        return h if math.isfinite(h) else hover

    legs = [
        Leg(i, w.marker, w.offset_m, w.lateral_m, height(w.height_m), w.hold_s, False)
        for i, w in enumerate(route.waypoints)
    ]
    land = route.land_at
    legs.append(
        Leg(
            len(legs),
            land.marker,
            config.approach.vision_standoff_m,
            land.lateral_m,
            height(land.height_m),
            0.0,
            True,
        )
    )
    return tuple(legs)


def landing_offset(route: Route, config: MissionConfig) -> tuple[float, float]:
    """(forward, lateral) of the landing spot in the landing marker's frame M."""
    return config.approach.standoff_m, route.land_at.lateral_m


def legs_summary(legs: Sequence[Leg]) -> str:
    """The legs in words, one line (for people)."""
    return " -> ".join(
        f"{leg.marker_id}" if leg.lands else f"{leg.marker_id} @ {leg.servo_standoff_m:g} m"
        for leg in legs
    )
