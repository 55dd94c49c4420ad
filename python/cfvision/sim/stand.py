"""Where the marker stand is at a simulated time: displaced from its place (W's origin, facing
+x) by an offset that the scenario's `[[marker.path]]` and the `marker_moved` fault make up.

One answer for every part of the world: the renderer draws the board there, the physics
collides with the slab there and the landing is graded against the spot in front of it there
(`World.stand_offset`). The path is what precision landing on a moving target (PX4's
precland, ArduPilot's AC_PrecLand) is asked to follow: straight stretches at constant
velocity, turns and stops.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from cfvision.config_fields import check_fields, ranged
from cfvision.sim.faults import FaultSchedule


@dataclass(frozen=True)
class StandOffset:
    """The stand turned by `dyaw_deg` about the vertical through its home centre (W's z axis),
    then moved by (dx_m, dy_m, dz_m) in W."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    dz_m: float = 0.0
    dyaw_deg: float = 0.0

    @property
    def still(self) -> bool:
        return self == STILL

    def plus(self, other: StandOffset) -> StandOffset:
        """Both displacements at once (the fault's added to the path's, each about home)."""
        return StandOffset(
            self.dx_m + other.dx_m,
            self.dy_m + other.dy_m,
            self.dz_m + other.dz_m,
            self.dyaw_deg + other.dyaw_deg,
        )

    def to_world(self, x_m: float, y_m: float) -> tuple[float, float]:
        """A point given in the stand's home frame (W while it is home), in W now."""
        if self.still:
            return x_m, y_m
        a = math.radians(self.dyaw_deg)
        c, s = math.cos(a), math.sin(a)
        return c * x_m - s * y_m + self.dx_m, s * x_m + c * y_m + self.dy_m

    def to_home(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """A point in W, in the stand's home frame (the inverse of `to_world`, with z)."""
        if self.still:
            return x_m, y_m, z_m
        a = math.radians(self.dyaw_deg)
        c, s = math.cos(a), math.sin(a)
        px, py = x_m - self.dx_m, y_m - self.dy_m
        return c * px + s * py, -s * px + c * py, z_m - self.dz_m


STILL = StandOffset()

# The limits of one path segment: a stand carried or rolled about a room, not flown.
_MAX_SPEED_MPS = 2.0
_MAX_YAW_RATE_DEG_S = 90.0


@dataclass(frozen=True)
class PathSegment:
    """One stretch of the stand's path: constant velocity in W and yaw rate for `duration_s`
    (all 0: a stop). After the last segment the stand stays where it ended."""

    duration_s: float = ranged(
        1.0, 0.0, 3600.0, "how long the segment lasts (every segment gives it)", lo_open=True
    )
    vx_mps: float = ranged(
        0.0, -_MAX_SPEED_MPS, _MAX_SPEED_MPS, "velocity of the stand along W's x (out of the face)"
    )
    vy_mps: float = ranged(0.0, -_MAX_SPEED_MPS, _MAX_SPEED_MPS, "velocity along W's y")
    yaw_rate_deg_s: float = ranged(
        0.0,
        -_MAX_YAW_RATE_DEG_S,
        _MAX_YAW_RATE_DEG_S,
        "turn about the stand's vertical axis (positive: counter-clockwise seen from above)",
    )

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], key: str) -> PathSegment:
        """From one `[[marker.path]]` table; errors start with `key` ("scenario.marker.path[0]")."""
        known = {f.name for f in fields(cls)}
        for name in data:
            if name not in known:
                raise ValueError(f"{key}.{name}: unknown key; one of {sorted(known)}")
        if "duration_s" not in data:
            raise ValueError(f"{key}.duration_s: every segment needs its duration")
        try:
            return cls(**dict(data))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{key}.{exc}") from None


@dataclass(frozen=True)
class MarkerPath:
    """The stand's path: its segments one after the other from t = 0 (none: it stands still)."""

    segments: tuple[PathSegment, ...] = ()

    @classmethod
    def from_list(cls, items: Any, key: str = "scenario.marker.path") -> MarkerPath:
        if not isinstance(items, Sequence) or isinstance(items, str):
            raise ValueError(f"{key}: must be an array of tables ([[marker.path]])")
        segments = []
        for i, item in enumerate(items):
            if not isinstance(item, Mapping):
                raise ValueError(f"{key}[{i}]: must be a table, got {item!r}")
            segments.append(PathSegment.from_mapping(item, f"{key}[{i}]"))
        return cls(tuple(segments))

    @property
    def end_s(self) -> float:
        """When the last segment ends (0 for a still stand)."""
        return sum(s.duration_s for s in self.segments)

    def offset_at(self, t_s: float) -> StandOffset:
        """Where the path has taken the stand by `t_s`."""
        if not self.segments:
            return STILL
        x = y = yaw = 0.0
        t0 = 0.0
        for seg in self.segments:
            dt = min(max(t_s - t0, 0.0), seg.duration_s)
            x += seg.vx_mps * dt
            y += seg.vy_mps * dt
            yaw += seg.yaw_rate_deg_s * dt
            t0 += seg.duration_s
            if t_s <= t0:
                break
        return StandOffset(x, y, 0.0, yaw)

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        """(vx_mps, vy_mps, yaw_rate_deg_s) of the stand at `t_s` (0 outside the path)."""
        t0 = 0.0
        for seg in self.segments:
            if t0 <= t_s < t0 + seg.duration_s:
                return seg.vx_mps, seg.vy_mps, seg.yaw_rate_deg_s
            t0 += seg.duration_s
        return 0.0, 0.0, 0.0


def fault_offset(faults: FaultSchedule, t_s: float) -> StandOffset:
    """The `marker_moved` fault's displacement at `t_s` (STILL when none is active)."""
    moved = faults.active("marker_moved", t_s)
    if moved is None:
        return STILL
    return StandOffset(
        moved.param("dx_m"), moved.param("dy_m"), moved.param("dz_m"), moved.param("dyaw_deg")
    )


def stand_offset(path: MarkerPath, faults: FaultSchedule, t_s: float) -> StandOffset:
    """The stand's displacement at `t_s`: its path's and any `marker_moved` fault's."""
    along = path.offset_at(t_s)
    moved = fault_offset(faults, t_s)
    if moved.still:
        return along
    return along.plus(moved)
