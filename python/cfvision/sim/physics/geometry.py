"""What the simulated vehicle can touch, in the world frame W (docs/frames.md): the floor, the
room's walls and ceiling, the marker stand at x = 0 (or wherever `sim.stand` has moved it),
and the surface it takes off from."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from cfvision.config_fields import documented
from cfvision.sim.stand import STILL, StandOffset


@dataclass(frozen=True)
class Box:
    """A box, axis-aligned in W where `placement` (a moved stand's) is STILL; otherwise these
    are its bounds in its home frame, and `placement` carries it into W. (What the vehicle
    hits is decided in its physics step: the core's `Geometry.collision` in
    crates/cfcore/src/vehicle.rs and its twin.)"""

    name: str
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    z_min_m: float
    z_max_m: float
    placement: StandOffset = STILL

    def distance_m(self, x: float, y: float, z: float) -> float:
        """Distance from the point to the box (0 inside): the scenario's start check."""
        if self.placement is not STILL:
            x, y, z = self.placement.to_home(x, y, z)
        dx = max(self.x_min_m - x, 0.0, x - self.x_max_m)
        dy = max(self.y_min_m - y, 0.0, y - self.y_max_m)
        dz = max(self.z_min_m - z, 0.0, z - self.z_max_m)
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def covers(self, x: float, y: float) -> bool:
        return self.x_min_m <= x <= self.x_max_m and self.y_min_m <= y <= self.y_max_m


@dataclass(frozen=True)
class Room:
    """The room around the marker: x from `back_x_m` (behind the marker) to `front_x_m`."""

    back_x_m: float = documented(-1.5, "the wall behind the marker (< -0.05)")
    front_x_m: float = documented(4.0, "the wall in front of it (> 0.2)")
    half_width_m: float = documented(3.0, "walls at y = ± this")
    height_m: float = documented(2.5, "the ceiling")

    def __post_init__(self) -> None:
        if not (self.back_x_m < -0.05 and self.front_x_m > 0.2):
            raise ValueError(
                "room.back_x_m: the room must enclose the marker "
                f"(back < -0.05 m, front > 0.2 m), got {self.back_x_m}, {self.front_x_m}"
            )
        for key in ("half_width_m", "height_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"room.{key}: must be positive, got {value}")


@dataclass(frozen=True)
class Geometry:
    room: Room = field(default_factory=Room)
    obstacles: tuple[Box, ...] = ()
    # Raised surfaces one can stand on (their top is z_max_m); the floor is z = 0.
    surfaces: tuple[Box, ...] = ()

    def ground_height_m(self, x: float, y: float) -> float:
        height = 0.0
        for surface in self.surfaces:
            if surface.covers(x, y):
                height = max(height, surface.z_max_m)
        return height

    def with_stand_at(self, offset: StandOffset) -> Geometry:
        """This geometry with the marker stand displaced by `offset` from its home."""
        placed = STILL if offset.still else offset
        obstacles = tuple(
            replace(box, placement=placed) if box.name == STAND_NAME else box
            for box in self.obstacles
        )
        return replace(self, obstacles=obstacles)


STAND_NAME = "marker stand"


def marker_stand(height_m: float, size_m: float, margin_m: float, thickness_m: float) -> Box:
    """The board the marker is printed on and the post below it, as one slab behind x = 0."""
    half = size_m / 2.0 + margin_m
    return Box(
        name=STAND_NAME,
        x_min_m=-thickness_m,
        x_max_m=0.0,
        y_min_m=-half,
        y_max_m=half,
        z_min_m=0.0,
        z_max_m=height_m + half,
    )


def takeoff_platform(x_m: float, y_m: float, height_m: float, half_side_m: float = 0.1) -> Box:
    return Box(
        name="take-off platform",
        x_min_m=x_m - half_side_m,
        x_max_m=x_m + half_side_m,
        y_min_m=y_m - half_side_m,
        y_max_m=y_m + half_side_m,
        z_min_m=0.0,
        z_max_m=height_m,
    )


def turned_stand(
    name: str,
    center_xy_m: tuple[float, float],
    yaw_deg: float,
    height_m: float,
    size_m: float,
    margin_m: float,
    thickness_m: float,
) -> Box:
    """A further marker's stand: the slab behind a board centred at `center_xy_m` facing +x
    turned by `yaw_deg`, as the axis-aligned box around it (the collision model has boxes
    only, so a turned slab is a little larger than it is)."""
    half = size_m / 2.0 + margin_m
    yaw = math.radians(yaw_deg)
    normal = (math.cos(yaw), math.sin(yaw))
    right = (-math.sin(yaw), math.cos(yaw))
    xs, ys = [], []
    for across in (-half, half):
        for depth in (-thickness_m, 0.0):
            xs.append(center_xy_m[0] + across * right[0] + depth * normal[0])
            ys.append(center_xy_m[1] + across * right[1] + depth * normal[1])
    return Box(name, min(xs), max(xs), min(ys), max(ys), 0.0, height_m + half)


def boxes_overlap(a: Box, b: Box) -> bool:
    """Whether two boxes share a volume (touching faces do not count)."""
    return (
        a.x_min_m < b.x_max_m
        and b.x_min_m < a.x_max_m
        and a.y_min_m < b.y_max_m
        and b.y_min_m < a.y_max_m
        and a.z_min_m < b.z_max_m
        and b.z_min_m < a.z_max_m
    )
