"""Scenario files: the world a simulated flight happens in, as TOML (docs/scenario.md).

Every table and key is optional; the defaults are the thesis scenario (marker ARUCO_MIP_36h12
id 24, 200 mm; the vehicle on the floor 1.5 m from the marker, 30 degrees off its axis, facing
it). Unknown keys and bad values are refused with a ValueError naming the key, for example
"scenario.start.x_m: must be a number, got 'a'".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import Field, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from cfvision.config_fields import DOC, check_ranged, documented, is_ranged, markdown_table, ranged
from cfvision.config_files import FileInputError, load_toml, parse_toml
from cfvision.sim.camera.analog import AnalogLink
from cfvision.sim.camera.camera import SimCameraConfig
from cfvision.sim.camera.miscalibration import CalibrationUncertainty
from cfvision.sim.camera.scene import MarkerSpec
from cfvision.sim.faults import Fault, FaultSchedule
from cfvision.sim.physics.battery import BatteryConfig
from cfvision.sim.physics.charger import ChargerConfig
from cfvision.sim.physics.geometry import (
    Box,
    Geometry,
    Room,
    boxes_overlap,
    marker_stand,
    takeoff_platform,
    turned_stand,
)
from cfvision.sim.physics.vehicle import VehicleConfig
from cfvision.sim.physics.wind import WindConfig
from cfvision.sim.stand import MarkerPath, PathSegment
from cfvision.sim.world.goal import LandingGoal

_THESIS_START_DISTANCE_M = 1.5
_THESIS_START_ANGLE_DEG = 30.0
# The marker stand as a slab: its thickness behind the marker face.
_STAND_THICKNESS_M = 0.05
_MIN_PHYSICS_RATE_HZ = 200.0
# Cells across an ARUCO_MIP_36h12 marker (6 bits and the border), when OpenCV is not at hand.


def _thesis_start() -> tuple[float, float, float]:
    angle = math.radians(_THESIS_START_ANGLE_DEG)
    x = _THESIS_START_DISTANCE_M * math.cos(angle)
    y = _THESIS_START_DISTANCE_M * math.sin(angle)
    # Facing the marker centre: the body x axis points from (x, y) back to the origin.
    return x, y, math.degrees(math.atan2(-y, -x))


_START_X, _START_Y, _START_YAW = _thesis_start()


@dataclass(frozen=True)
class SimMarkerConfig:
    """The marker standing in the simulated world (a scenario's `[marker]` table); the
    mission's own `[marker]` settings are `mission.config.MarkerConfig`."""

    dictionary: str = documented(
        "ARUCO_MIP_36h12", "any OpenCV ArUco/AprilTag dictionary name (`DICT_` prefix optional)"
    )
    # The dictionary bounds the id from above (checked with it).
    id: int = ranged(24, 0, math.inf, "marker id within the dictionary")
    size_m: float = ranged(0.2, 0.005, 5.0, "side of the black square, border included")
    height_m: float = documented(
        0.3, "height of the marker centre above the floor; the board must clear the floor"
    )
    yaw_deg: float = documented(
        0.0,
        "the marker turned about its vertical axis from facing +x; only 0 is accepted for now"
        " (the world frame is the marker's: turn the start pose instead)",
    )
    quiet_zone_cells: int = ranged(2, 0, 16, "white board around the marker, in marker cells")
    placement: str = documented(
        "wall",
        "'wall': on its stand at the origin of W, facing +x; 'floor': lying face up on the floor"
        " at (floor_x_m, floor_y_m), its printed top edge toward +x, no stand (a downward"
        " camera lands on it: camera.mount_pitch_deg = -90)",
    )
    floor_x_m: float = documented(0.0, "with placement 'floor': the marker centre's x in W")
    floor_y_m: float = documented(0.0, "with placement 'floor': the marker centre's y in W")
    # --- marker error sources (off by default) ---------------------------------------------
    # size_m is the printed truth; the mission is told nominal_size_m (what was ordered),
    # unless its own config sets marker.length_m. 0: told size_m (no print error).
    nominal_size_m: float = ranged(
        0.0, 0.0, 5.0, "the side the mission is told when its config leaves it open; 0: size_m"
    )
    sag_mm: float = ranged(
        0.0,
        -50.0,
        50.0,
        "bow of the printed sheet: its vertical centre line this far in front of its left"
        " and right edges (negative: behind)",
        unit="mm",
    )
    # [[marker.path]]: how the stand moves (documented in its own table)
    path: MarkerPath = field(
        default_factory=MarkerPath, metadata={DOC: "the stand's path ([[marker.path]] tables)"}
    )

    def modules(self) -> int:
        """Cells across the marker (bits plus border), from the dictionary."""
        spec = MarkerSpec(dictionary=self.dictionary, marker_id=self.id, size_m=self.size_m)
        return spec.modules

    @property
    def board_half_m(self) -> float:
        return self.size_m / 2.0 + self.quiet_zone_cells * self.size_m / self.modules()

    @property
    def on_floor(self) -> bool:
        return self.placement == "floor"

    @property
    def told_size_m(self) -> float:
        """The side the mission is told (nominal_size_m, or size_m when that is 0)."""
        return self.nominal_size_m if self.nominal_size_m > 0.0 else self.size_m


@dataclass(frozen=True)
class SimMapMarker:
    """A further marker in the room (one `[[markers]]` table): on its own stand, printed from
    the `[marker]` table's dictionary with its quiet zone; the `[marker]` stays the target at
    the origin of W."""

    id: int = ranged(0, 0, math.inf, "marker id within the dictionary; required, unique")
    size_m: float = ranged(0.2, 0.005, 5.0, "side of the black square, border included")
    x_m: float = documented(0.0, "the marker centre in W; required")
    y_m: float = documented(0.0, "required")
    height_m: float = documented(0.3, "height of the marker centre; the board must clear the floor")
    yaw_deg: float = ranged(
        0.0, -180.0, 180.0, "turned about the vertical from facing +x (positive: toward +y)"
    )

    def board_half_m(self, dictionary: str, quiet_zone_cells: int) -> float:
        spec = MarkerSpec(dictionary=dictionary, marker_id=self.id, size_m=self.size_m)
        return self.size_m / 2.0 + quiet_zone_cells * self.size_m / spec.modules


_MAP_MARKER_REQUIRED = ("id", "x_m", "y_m")


@dataclass(frozen=True)
class StartPose:
    """Where the vehicle stands at the start, in W; it must be inside the room and clear of
    the marker stand."""

    x_m: float = documented(_START_X, "start position in W (the default: 1.5 cos 30°)")
    y_m: float = documented(_START_Y, "(the default: 1.5 sin 30°)")
    z_m: float = documented(
        0.0,
        "height of the surface it starts on; above 0 a 0.2 m square take-off platform of that"
        " height stands there",
    )
    yaw_deg: float = documented(_START_YAW, "heading; the default faces the marker centre")


@dataclass(frozen=True)
class Scenario:
    name: str = documented("thesis", "a label, printed by `cfvision sim`")
    physics_rate_hz: float = ranged(
        500.0,
        _MIN_PHYSICS_RATE_HZ,
        5000.0,
        "fixed internal rate of the vehicle physics and firmware loop",
    )
    marker: SimMarkerConfig = field(default_factory=SimMarkerConfig)
    markers: tuple[SimMapMarker, ...] = ()  # further markers on their own stands
    camera: SimCameraConfig = field(default_factory=SimCameraConfig)
    start: StartPose = field(default_factory=StartPose)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    charger: ChargerConfig = field(default_factory=ChargerConfig)  # a Qi pad, off by default
    room: Room = field(default_factory=Room)
    wind: WindConfig = field(default_factory=WindConfig)  # steady wind and turbulence
    faults: tuple[Fault, ...] = ()
    # What `cfvision eval` holds this world's landings to (the still-air goal by default).
    goal: LandingGoal = field(default_factory=LandingGoal)
    source_dir: Path | None = None  # the scenario file's folder, for relative paths in it

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """The scenario in the TOML file at `path`; any error (a missing, unreadable or
        malformed file, a bad key) is a ValueError whose message starts with the path."""
        path = Path(path)
        data = load_toml(path)
        try:
            return cls.from_mapping(data, base_dir=path.parent)
        except ValueError as exc:
            raise FileInputError(f"{path}: {exc}") from None

    @classmethod
    def from_text(cls, text: str) -> Scenario:
        return cls.from_mapping(parse_toml(text, "scenario"))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], base_dir: Path | None = None) -> Scenario:
        tables = set(_TABLES)
        scalars = {"name", "physics_rate_hz"}
        for key in data:
            if key not in tables | scalars:
                raise ValueError(f"scenario.{key}: unknown key; one of {sorted(tables | scalars)}")
        out = cls()
        if "name" in data:
            if not isinstance(data["name"], str):
                raise ValueError(f"scenario.name: must be a string, got {data['name']!r}")
            out = replace(out, name=data["name"])
        if "physics_rate_hz" in data:
            key = "scenario.physics_rate_hz"
            rate = _in_range(key, _FIELDS["physics_rate_hz"], _number(key, data["physics_rate_hz"]))
            out = replace(out, physics_rate_hz=rate)
        marker_table = dict(_table(data, "marker"))
        path = MarkerPath.from_list(marker_table.pop("path", []))
        marker = _dataclass_from("marker", SimMarkerConfig, marker_table)
        marker = replace(marker, path=path)
        _check_marker(marker)
        start = _dataclass_from("start", StartPose, _table(data, "start"))
        vehicle = _wrapped(
            "vehicle", lambda: VehicleConfig.from_mapping(dict(_table(data, "vehicle")))
        )
        battery = _wrapped(
            "battery", lambda: _dataclass_from("battery", BatteryConfig, _table(data, "battery"))
        )
        charger = _wrapped(
            "charger", lambda: _dataclass_from("charger", ChargerConfig, _table(data, "charger"))
        )
        room = _wrapped("room", lambda: _dataclass_from("room", Room, _table(data, "room")))
        wind = _wrapped("wind", lambda: _dataclass_from("wind", WindConfig, _table(data, "wind")))
        goal = _wrapped("goal", lambda: _dataclass_from("goal", LandingGoal, _table(data, "goal")))
        faults_raw = data.get("faults", [])
        if not isinstance(faults_raw, list) or not all(isinstance(f, dict) for f in faults_raw):
            raise ValueError("scenario.faults: must be an array of tables ([[faults]])")
        for i, item in enumerate(faults_raw):
            # every value but the kind is a number (the fault's own checks take floats)
            for key, value in item.items():
                if key == "kind":
                    if not isinstance(value, str):
                        raise ValueError(
                            f"scenario.faults[{i}].kind: must be a string, got {value!r}"
                        )
                elif not (key == "duration_s" and value == math.inf):  # inf: forever
                    _number(f"scenario.faults[{i}].{key}", value)
        schedule = _wrapped("faults", lambda: FaultSchedule.from_list(faults_raw))
        # SimCameraConfig's errors already say "scenario.camera.<key>".
        camera = SimCameraConfig.from_mapping(_table(data, "camera"))
        if camera.calibration_file is not None:
            # Read now, so a bad file is refused before anything starts, not by the camera.
            try:
                camera.calibration(base_dir)
            except ValueError as exc:
                raise ValueError(f"scenario.camera.calibration_file: {exc}") from None
        markers = _map_markers(data.get("markers", []), marker, room)
        out = replace(
            out,
            marker=marker,
            markers=markers,
            start=start,
            vehicle=vehicle,
            battery=battery,
            charger=charger,
            room=room,
            wind=wind,
            faults=tuple(schedule.faults),
            goal=goal,
            camera=camera,
            source_dir=base_dir,
        )
        _check_start(out)
        _check_path(out)
        return out

    def fault_schedule(self) -> FaultSchedule:
        """A fresh schedule for one run (tests may add faults to it while it runs)."""
        return FaultSchedule(list(self.faults))

    def scene(self) -> Any:
        """The renderer's `sim.camera.scene.Scene` with this scenario's markers and room (the
        same numbers the physics collides with)."""
        from cfvision.sim.camera.scene import MarkerSpec, PlacedMarker, Scene

        marker, room = self.marker, self.room
        return Scene(
            marker=MarkerSpec(
                dictionary=marker.dictionary, marker_id=marker.id, size_m=marker.size_m
            ),
            marker_height_m=marker.height_m,
            marker_on_floor=marker.on_floor,
            floor_marker_xy_m=(marker.floor_x_m, marker.floor_y_m),
            quiet_zone_cells=marker.quiet_zone_cells,
            board_sag_m=marker.sag_mm / 1000.0,
            extra_markers=tuple(
                PlacedMarker(
                    MarkerSpec(dictionary=marker.dictionary, marker_id=m.id, size_m=m.size_m),
                    m.x_m,
                    m.y_m,
                    m.height_m,
                    m.yaw_deg,
                )
                for m in self.markers
            ),
            room_back_x_m=room.back_x_m,
            room_front_x_m=room.front_x_m,
            room_half_width_m=room.half_width_m,
            room_height_m=room.height_m,
        )

    def geometry(self) -> Geometry:
        marker = self.marker
        stand = marker_stand(
            marker.height_m,
            marker.size_m,
            marker.board_half_m - marker.size_m / 2.0,
            _STAND_THICKNESS_M,
        )
        surfaces: tuple[Box, ...] = ()
        if self.start.z_m > 0.0:
            surfaces = (takeoff_platform(self.start.x_m, self.start.y_m, self.start.z_m),)
        # A marker on the floor has no stand to collide with: the vehicle lands on it.
        main = () if marker.on_floor else (stand,)
        stands = (*main, *(self.map_marker_stand(m) for m in self.markers))
        return Geometry(room=self.room, obstacles=stands, surfaces=surfaces)

    def map_marker_stand(self, m: SimMapMarker) -> Box:
        """The stand of a further marker, as the physics collides with it."""
        half = m.board_half_m(self.marker.dictionary, self.marker.quiet_zone_cells)
        return turned_stand(
            f"marker stand {m.id}", (m.x_m, m.y_m), m.yaw_deg, m.height_m, m.size_m,
            half - m.size_m / 2.0, _STAND_THICKNESS_M,
        )  # fmt: skip

    def true_marker_poses(self) -> dict[int, tuple[Any, Any]]:
        """(R_O_Oi, t_O_Oi) of every marker in the main marker's frame O (the frame a map of
        markers with the main marker as origin is in): ground truth for `cfvision map`."""
        import numpy as np

        from cfvision.frames import R_M_O, rot_z

        out: dict[int, tuple[Any, Any]] = {self.marker.id: (np.eye(3), np.zeros(3))}
        p_W_O = np.array([0.0, 0.0, self.marker.height_m])
        for m in self.markers:
            R_W_Oi = rot_z(math.radians(m.yaw_deg)) @ R_M_O
            p_W_Oi = np.array([m.x_m, m.y_m, m.height_m])
            out[m.id] = (R_M_O.T @ R_W_Oi, R_M_O.T @ (p_W_Oi - p_W_O))
        return out


_FIELDS = {f.name: f for f in fields(Scenario)}
# The scenario's tables (every other key is a scalar).
_TABLES = (
    "marker", "markers", "camera", "start", "vehicle", "battery", "charger", "room", "wind",
    "faults", "goal",
)  # fmt: skip


def reference_tables() -> dict[str, str]:
    """The key tables of docs/scenario.md, by block name, from the fields above (written into
    the page by `cfvision.reference_docs`)."""
    top_level = frozenset(_TABLES)
    tables = {
        "scenario-top": markdown_table(Scenario, skip=top_level | {"source_dir"}),
        "scenario-marker": markdown_table(SimMarkerConfig, skip=frozenset({"path"})),
        "scenario-marker-path": markdown_table(PathSegment),
        "scenario-markers": markdown_table(SimMapMarker),
        # its two sub-tables have their own blocks
        "scenario-camera": markdown_table(
            SimCameraConfig, skip=frozenset({"analog", "calibration_error"})
        ),
        "scenario-calibration-error": markdown_table(CalibrationUncertainty),
        "scenario-analog": markdown_table(AnalogLink),
        "scenario-start": markdown_table(StartPose),
        "scenario-battery": markdown_table(BatteryConfig),
        "scenario-charger": markdown_table(ChargerConfig),
        "scenario-room": markdown_table(Room),
        "scenario-vehicle": markdown_table(VehicleConfig),
        "scenario-wind": markdown_table(WindConfig),
        "scenario-goal": markdown_table(LandingGoal),
    }
    return {name: "\n".join(lines) for name, lines in tables.items()}


# -- validation helpers -------------------------------------------------------------------------


def _table(data: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, Mapping):
        raise ValueError(f"scenario.{name}: must be a table, got {value!r}")
    return value


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key}: must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{key}: must be finite, got {value}")
    return float(value)


def _dataclass_from(table: str, cls: type, data: Mapping[str, Any]) -> Any:
    """Builds `cls` from a table: every key must be a field, of the field's kind."""
    by_name = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in by_name:
            raise ValueError(f"scenario.{table}.{key}: unknown key; one of {sorted(by_name)}")
        default = getattr(cls(), key)
        name = f"scenario.{table}.{key}"
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{name}: must be true or false, got {value!r}")
        elif isinstance(default, int) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name}: must be an integer, got {value!r}")
        elif isinstance(default, float):
            value = _number(name, value)
        elif isinstance(default, str) and not isinstance(value, str):
            raise ValueError(f"{name}: must be a string, got {value!r}")
        kwargs[key] = _in_range(name, by_name[key], value) if is_ranged(by_name[key]) else value
    return cls(**kwargs)


def _in_range(key: str, f: Field[Any], value: Any) -> Any:
    """A value of the right type (checked above, with this module's wording) in `f`'s range."""
    try:
        return check_ranged(key, f, value)
    except TypeError as exc:  # not reached: the kind was checked first
        raise ValueError(str(exc)) from None


def _wrapped(table: str, build: Any) -> Any:
    """Runs a constructor whose errors say "<table>.<key>: ..." and adds "scenario."."""
    try:
        return build()
    except ValueError as exc:
        message = str(exc)
        if message.startswith("scenario."):
            raise
        if not message.startswith(f"{table}."):
            message = f"{table}: {message}"
        raise ValueError(f"scenario.{message}") from None


def _check_marker(marker: SimMarkerConfig) -> None:
    # size_m, id and quiet_zone_cells are ranged fields, checked as the table was read.
    if marker.yaw_deg != 0.0:
        # The world frame is the marker's own, and neither the renderer nor the stand's
        # collision box turns yet: refuse rather than fly a world that disagrees with itself.
        raise ValueError(
            "scenario.marker.yaw_deg: only 0 is supported (the world frame is the marker's; "
            f"turn the start pose instead), got {marker.yaw_deg}"
        )
    _check_dictionary(marker)
    if marker.placement not in ("wall", "floor"):
        raise ValueError(
            f"scenario.marker.placement: expected 'wall' or 'floor', got {marker.placement!r}"
        )
    if 0.0 < marker.nominal_size_m < 0.005:
        raise ValueError(
            "scenario.marker.nominal_size_m: must be 0 (size_m) or in [0.005, 5] m, "
            f"got {marker.nominal_size_m}"
        )
    if abs(marker.sag_mm) / 1000.0 > 0.25 * marker.board_half_m:
        raise ValueError(
            "scenario.marker.sag_mm: a bow deeper than a quarter of the board's half side "
            f"({250.0 * marker.board_half_m:.1f} mm) is not a sheet on a board, got {marker.sag_mm}"
        )
    if marker.height_m - marker.board_half_m <= 0.0:
        raise ValueError(
            f"scenario.marker.height_m: the board must clear the floor, got {marker.height_m}"
        )


def _check_dictionary(marker: SimMarkerConfig) -> None:
    """Dictionary and id, checked by the renderer's marker model."""
    try:
        MarkerSpec(dictionary=marker.dictionary, marker_id=marker.id, size_m=marker.size_m)
    except ValueError as exc:
        raise ValueError(f"scenario.{exc}") from None


def _check_start(scenario: Scenario) -> None:
    start, room = scenario.start, scenario.room
    if not room.back_x_m < start.x_m < room.front_x_m:
        raise ValueError(f"scenario.start.x_m: must be inside the room, got {start.x_m}")
    if not abs(start.y_m) < room.half_width_m:
        raise ValueError(f"scenario.start.y_m: must be inside the room, got {start.y_m}")
    if not 0.0 <= start.z_m < room.height_m - 0.2:
        raise ValueError(f"scenario.start.z_m: must be in [0, room height - 0.2), got {start.z_m}")
    radius = scenario.vehicle.body_radius_m
    for stand in scenario.geometry().obstacles:
        if stand.distance_m(start.x_m, start.y_m, start.z_m + radius) < radius:
            raise ValueError(
                f"scenario.start.x_m: the vehicle would start inside the {stand.name}, "
                f"got {start.x_m}"
            )


def _check_path(scenario: Scenario) -> None:
    """The stand's path keeps it inside the room (checked where each segment ends: a segment
    is straight, so between its ends it stays inside too)."""
    path, room = scenario.marker.path, scenario.room
    margin = scenario.marker.board_half_m
    t = 0.0
    for i, seg in enumerate(path.segments):
        t += seg.duration_s
        o = path.offset_at(t)
        if not (
            room.back_x_m + margin < o.dx_m < room.front_x_m - margin
            and abs(o.dy_m) < room.half_width_m - margin
        ):
            raise ValueError(
                f"scenario.marker.path[{i}]: takes the stand out of the room, to"
                f" ({o.dx_m:.2f}, {o.dy_m:.2f}) m at {t:g} s"
            )


def _map_markers(raw: Any, main: SimMarkerConfig, room: Room) -> tuple[SimMapMarker, ...]:
    """The `[[markers]]` tables, each checked alone and against the others: ids unique in the
    dictionary, boards above the floor and below the ceiling, stands inside the room and
    apart from every other stand."""
    if not isinstance(raw, list) or not all(isinstance(m, Mapping) for m in raw):
        raise ValueError("scenario.markers: must be an array of tables ([[markers]])")
    q = main.quiet_zone_cells
    main_half = main.board_half_m
    stands = [(f"the [marker] {main.id}",
               marker_stand(main.height_m, main.size_m, main_half - main.size_m / 2.0,
                            _STAND_THICKNESS_M))]  # fmt: skip
    ids = {main.id: "the [marker]"}
    out = []
    for i, item in enumerate(raw):
        where = f"scenario.markers[{i}]"
        for key in _MAP_MARKER_REQUIRED:
            if key not in item:
                raise ValueError(f"{where}.{key}: missing (required in every [[markers]] table)")
        m = _dataclass_from(f"markers[{i}]", SimMapMarker, item)
        try:
            half = m.board_half_m(main.dictionary, q)
        except ValueError as exc:  # "marker.id: ..." from the marker model
            raise ValueError(f"{where}.{str(exc).removeprefix('marker.')}") from None
        if m.id in ids:
            raise ValueError(f"{where}.id: {m.id} is already the id of {ids[m.id]}")
        ids[m.id] = f"markers[{i}]"
        if m.height_m - half <= 0.0:
            raise ValueError(f"{where}.height_m: the board must clear the floor, got {m.height_m}")
        if m.height_m + half >= room.height_m:
            raise ValueError(
                f"{where}.height_m: the board must stay below the ceiling, got {m.height_m}"
            )
        box = turned_stand(f"marker stand {m.id}", (m.x_m, m.y_m), m.yaw_deg, m.height_m,
                           m.size_m, half - m.size_m / 2.0, _STAND_THICKNESS_M)  # fmt: skip
        if not (room.back_x_m < box.x_min_m and box.x_max_m < room.front_x_m):
            raise ValueError(f"{where}.x_m: the stand must be inside the room, got {m.x_m}")
        if not (-room.half_width_m < box.y_min_m and box.y_max_m < room.half_width_m):
            raise ValueError(f"{where}.y_m: the stand must be inside the room, got {m.y_m}")
        for other, other_box in stands:
            if boxes_overlap(box, other_box):
                raise ValueError(f"{where}: its stand overlaps the stand of {other}")
        stands.append((f"markers[{i}] (id {m.id})", box))
        out.append(m)
    return tuple(out)
