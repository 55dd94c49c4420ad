"""Conversions between the frames of docs/frames.md: camera C, body B, marker object O,
marker M and world W. This is the one place they happen on the Python side."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

# Columns are the C axes expressed in B: x_C = -y_B, y_C = -z_B, z_C = x_B.
R_B_C_LEVEL: F64 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# Columns are the O axes expressed in M: x_O = y_M, y_O = z_M, z_O = x_M.
R_M_O: F64 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# A marker lying face up on the floor has its own M (docs/frames.md, "A marker on the floor"):
# z_M up out of the face, x_M along the printed top edge's direction (y_O), y_M = z x x.
# Columns are the O axes in that M: x_O = -y_M, y_O = x_M, z_O = z_M.
R_M_O_FLOOR: F64 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

# The two marker geometries, by the name the configuration gives them (`marker_geometry`):
# a marker on a wall stand, approached face on, and one on the floor, landed on.
MARKER_GEOMETRIES = ("wall", "floor")


@dataclass(frozen=True)
class MarkerGeometry:
    """How the marker frame M sits on the marker, and the body yaw in M at which the relative
    yaw is zero: on the wall the body faces the marker (yaw pi in M), on the floor its x axis
    runs along x_M (yaw 0)."""

    name: str
    R_M_O: F64
    yaw_offset_rad: float


WALL = MarkerGeometry("wall", R_M_O, math.pi)
FLOOR = MarkerGeometry("floor", R_M_O_FLOOR, 0.0)


def marker_geometry(name: str | MarkerGeometry) -> MarkerGeometry:
    """The geometry called `name` ("wall" or "floor"); a ValueError names the key otherwise."""
    if isinstance(name, MarkerGeometry):
        return name
    if name == "wall":
        return WALL
    if name == "floor":
        return FLOOR
    raise ValueError(f"marker_geometry: expected 'wall' or 'floor', got {name!r}")


def rot_z(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_zyx(yaw_rad: float, pitch_rad: float = 0.0, roll_rad: float = 0.0) -> F64:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the Crazyflie's (and the thesis's) convention."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def yaw_from_rotation(R: F64) -> float:
    """The ZYX yaw of R (well defined unless the body points straight up or down)."""
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def wrap_angle(angle_rad: float) -> float:
    """Wraps to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the body. A positive pitch tilts the optical axis up, a
    positive yaw turns it left (about body z), a positive roll turns the camera clockwise as
    seen from behind it (right-handed about the optical axis: the scene turns the other way in
    the image)."""

    pitch_up_rad: float = 0.0
    t_B_C: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_left_rad: float = 0.0
    roll_rad: float = 0.0
    R_B_C: F64 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Pitching the camera up is a rotation about body y by -pitch (y is left).
        R_B_C = rot_y(-self.pitch_up_rad) @ R_B_C_LEVEL
        if self.yaw_left_rad != 0.0 or self.roll_rad != 0.0:
            R_B_C = rot_z(self.yaw_left_rad) @ R_B_C @ rot_z(self.roll_rad)
        object.__setattr__(self, "R_B_C", R_B_C)

    @property
    def t_B_C_vec(self) -> F64:
        return np.asarray(self.t_B_C, dtype=np.float64)


@dataclass(frozen=True)
class RelativePose:
    """The body relative to the marker, as the filter tracks it (docs/frames.md)."""

    yaw_rel_rad: float
    lateral_m: float
    forward_m: float
    up_m: float

    def as_measurement(self) -> F64:
        """The filter's measurement vector, thesis order: yaw, lateral, forward, up."""
        return np.array([self.yaw_rel_rad, self.lateral_m, self.forward_m, self.up_m])


def body_in_marker(
    R_C_O: F64,
    t_C_O: F64,
    mount: CameraMount | None = None,
    geometry: str | MarkerGeometry = WALL,
) -> tuple[F64, F64]:
    """(R_M_B, p_M_B) from the marker's pose in the camera frame."""
    mount = mount or CameraMount()
    R_m_o = marker_geometry(geometry).R_M_O
    R_O_C = R_C_O.T
    p_O_C = -R_O_C @ t_C_O
    R_M_C = R_m_o @ R_O_C
    p_M_C = R_m_o @ p_O_C
    R_C_B = mount.R_B_C.T
    R_M_B = R_M_C @ R_C_B
    p_M_B = p_M_C - R_M_B @ mount.t_B_C_vec
    return R_M_B, p_M_B


def relative_pose_from_body_in_marker(
    R_M_B: F64, p_M_B: F64, geometry: str | MarkerGeometry = WALL
) -> RelativePose:
    offset = marker_geometry(geometry).yaw_offset_rad
    return RelativePose(
        yaw_rel_rad=wrap_angle(yaw_from_rotation(R_M_B) - offset),
        lateral_m=float(p_M_B[1]),
        forward_m=float(p_M_B[0]),
        up_m=float(p_M_B[2]),
    )


def relative_pose_from_marker_pose(
    R_C_O: F64,
    t_C_O: F64,
    mount: CameraMount | None = None,
    geometry: str | MarkerGeometry = WALL,
) -> RelativePose:
    """The filter's measurement from a detection's pose (R_C_O, t_C_O)."""
    g = marker_geometry(geometry)
    return relative_pose_from_body_in_marker(*body_in_marker(R_C_O, t_C_O, mount, g), g)


def camera_in_world(p_W_B: F64, R_W_B: F64, mount: CameraMount | None = None) -> tuple[F64, F64]:
    """(R_W_C, p_W_C) of the camera for a body pose in the world (for rendering)."""
    mount = mount or CameraMount()
    return R_W_B @ mount.R_B_C, p_W_B + R_W_B @ mount.t_B_C_vec


def marker_in_camera(R_W_C: F64, p_W_C: F64, marker_height_m: float) -> tuple[F64, F64]:
    """(R_C_O, t_C_O): the true marker pose a perfect detector would report."""
    p_W_O = np.array([0.0, 0.0, marker_height_m])
    R_C_W = R_W_C.T
    return R_C_W @ R_M_O, R_C_W @ (p_W_O - p_W_C)


def yaw_in_marker_from_relative(yaw_rel_rad: float, geometry: str | MarkerGeometry = WALL) -> float:
    """Body yaw in M (and W) from the relative yaw."""
    return wrap_angle(yaw_rel_rad + marker_geometry(geometry).yaw_offset_rad)


def expected_marker_rotation(
    yaw_rel_rad: float, mount: CameraMount, geometry: str | MarkerGeometry = WALL
) -> F64:
    """R_C_O a level body at relative yaw `yaw_rel_rad` would see: the reference that resolves
    the pose ambiguity (the Rust core's frame::expected_marker_rotation)."""
    g = marker_geometry(geometry)
    R_M_C = rot_z(yaw_rel_rad + g.yaw_offset_rad) @ mount.R_B_C
    return R_M_C.T @ g.R_M_O


def body_velocity_from_marker_velocity(
    vx_M_mps: float,
    vy_M_mps: float,
    yaw_rel_rad: float,
    geometry: str | MarkerGeometry = WALL,
) -> tuple[float, float]:
    """Horizontal velocity in M -> body frame (vx forward, vy left)."""
    yaw = yaw_in_marker_from_relative(yaw_rel_rad, geometry)
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx_M_mps + s * vy_M_mps, -s * vx_M_mps + c * vy_M_mps
