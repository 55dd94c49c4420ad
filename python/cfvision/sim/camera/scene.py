"""The simulated world the camera sees (world frame W of docs/frames.md).

The marker stands upright at x = 0 facing +x, its centre at (0, 0, marker_height_m), printed on
a white board (the quiet zone) held by a post down to the floor. A landing pad lies on the
floor in front of it. All of it sits in a closed room (floor, four walls, ceiling) so that every
camera ray hits something. Geometry only, plus the textures; the renderer turns it into images
and the vehicle physics uses the same numbers for collisions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.vision.dictionaries import aruco_dictionary

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# The marker's black border, in modules (cv2.aruco's default, and what detectors expect).
MARKER_BORDER_BITS = 1


@dataclass(frozen=True)
class MarkerSpec:
    """Which marker is printed and how big: `size_m` is the side of the black square,
    border included (the white quiet zone around it belongs to the board)."""

    dictionary: str = "ARUCO_MIP_36h12"
    marker_id: int = 24
    size_m: float = 0.2

    def __post_init__(self) -> None:
        n = self.aruco().bytesList.shape[0]
        if not (isinstance(self.marker_id, int) and 0 <= self.marker_id < n):
            raise ValueError(
                f"marker.id: must be an integer in [0, {n}) for {self.dictionary}, "
                f"got {self.marker_id!r}"
            )
        if not (math.isfinite(self.size_m) and 0.005 <= self.size_m <= 5.0):
            raise ValueError(f"marker.size_m: must be in [0.005, 5] m, got {self.size_m}")

    def aruco(self) -> cv2.aruco.Dictionary:
        """The dictionary (cached by vision.dictionaries; read-only)."""
        try:
            return aruco_dictionary(self.dictionary)
        except ValueError as exc:  # "dictionary: unknown ..." -> "marker.dictionary: ..."
            raise ValueError(f"marker.{exc}") from None

    @property
    def modules(self) -> int:
        """Cells across the marker: data bits plus the border on both sides."""
        return int(self.aruco().markerSize) + 2 * MARKER_BORDER_BITS

    @property
    def module_m(self) -> float:
        return self.size_m / self.modules

    def image(self, module_px: int) -> U8:
        """The marker as cv2.aruco draws it, `module_px` pixels per cell (0 black, 255 white)."""
        side = self.modules * module_px
        img = cv2.aruco.generateImageMarker(
            self.aruco(), self.marker_id, side, borderBits=MARKER_BORDER_BITS
        )
        return np.asarray(img, dtype=np.uint8)

    def corners_O(self) -> F64:
        """The four outer corners in the marker object frame O, OpenCV's order (top-left,
        top-right, bottom-right, bottom-left as a viewer sees them)."""
        h = self.size_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class PlacedMarker:
    """A further marker on its own stand (board, post), placed in W: its centre at
    (x_m, y_m, height_m), facing +x turned by yaw_deg about the vertical (toward +y). Its board
    has the main marker's quiet zone and inks, and no bow."""

    marker: MarkerSpec
    x_m: float
    y_m: float
    height_m: float
    yaw_deg: float = 0.0

    @property
    def center_W(self) -> F64:
        return np.array([self.x_m, self.y_m, self.height_m])


@dataclass(frozen=True)
class Scene:
    """Geometry of the world, in metres, world frame W (x out of the marker face, z up)."""

    marker: MarkerSpec = field(default_factory=MarkerSpec)
    marker_height_m: float = 0.3
    # The marker lying face up on the floor at (x, y) of W instead of on its stand (no post):
    # its printed top edge toward +x (O's y along x_W, O's z up).
    marker_on_floor: bool = False
    floor_marker_xy_m: tuple[float, float] = (0.0, 0.0)
    # White margin around the marker on the board, in marker cells (whole cells keep the
    # marker's edges on texel boundaries at every texture level).
    quiet_zone_cells: int = 2
    post_width_m: float = 0.03
    # The printed sheet bowed as a cylinder about the marker's vertical axis: its centre line
    # stands this far in front of (toward +x) its left and right edges (negative: behind).
    board_sag_m: float = 0.0
    # The landing pad: a square printed on the floor (height 0) in front of the marker.
    pad_center_x_m: float = 0.4
    pad_center_y_m: float = 0.0
    pad_side_m: float = 0.3
    # The room around everything (x from room_back_x_m behind the marker to room_front_x_m).
    room_back_x_m: float = -1.5
    room_front_x_m: float = 4.0
    room_half_width_m: float = 3.0
    room_height_m: float = 2.5
    # Reflectance of the surfaces, 0..1 of the camera's white level.
    board_white: float = 0.92
    marker_black: float = 0.06
    post_gray: float = 0.35
    texture_seed: int = 7
    # Further markers on their own stands (a map of markers); the main marker stays the target.
    extra_markers: tuple[PlacedMarker, ...] = ()

    def __post_init__(self) -> None:
        def need(ok: bool, key: str, value: object, rule: str) -> None:
            if not ok:
                raise ValueError(f"scene.{key}: {rule}, got {value!r}")

        half_board = self.board_half_m
        need(
            math.isfinite(self.marker_height_m) and self.marker_height_m - half_board > 0.0,
            "marker_height_m",
            self.marker_height_m,
            f"must leave the board ({2 * half_board:.3f} m) above the floor",
        )
        need(
            isinstance(self.quiet_zone_cells, int) and 0 <= self.quiet_zone_cells <= 16,
            "quiet_zone_cells",
            self.quiet_zone_cells,
            "must be an integer in [0, 16]",
        )
        for key in ("post_width_m", "pad_side_m", "room_half_width_m", "room_height_m"):
            value = getattr(self, key)
            need(math.isfinite(value) and value > 0.0, key, value, "must be positive")
        need(
            self.room_back_x_m < -0.05 and self.room_front_x_m > 0.2,
            "room_back_x_m",
            (self.room_back_x_m, self.room_front_x_m),
            "the room must enclose the marker (back < -0.05 m, front > 0.2 m)",
        )
        need(
            self.room_height_m > self.marker_height_m + half_board,
            "room_height_m",
            self.room_height_m,
            "must be above the board",
        )
        need(
            math.isfinite(self.board_sag_m) and abs(self.board_sag_m) <= 0.25 * half_board,
            "board_sag_m",
            self.board_sag_m,
            f"must be within a quarter of the board's half side ({0.25 * half_board:.3f} m)",
        )
        for key in ("board_white", "marker_black", "post_gray"):
            value = getattr(self, key)
            need(0.0 <= value <= 1.0, key, value, "must be in [0, 1]")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], marker: MarkerSpec | None = None) -> Scene:
        """From a scenario table (`scenario.world`); unknown keys are refused."""
        names = {f.name for f in fields(cls)} - {"marker", "extra_markers", "floor_marker_xy_m"}
        for key in data:
            if key not in names:
                raise ValueError(f"scene.{key}: unknown key; one of {sorted(names)}")
        return cls(marker=marker or MarkerSpec(), **dict(data))

    @property
    def board_half_m(self) -> float:
        """Half the side of the white board the marker is printed on."""
        return self.marker.size_m / 2.0 + self.quiet_zone_cells * self.marker.module_m

    def stand_of(self, placed: PlacedMarker) -> Scene:
        """The scene as `placed`'s own stand sees it: its marker and height, no bow, no further
        markers (what its board and post are drawn from)."""
        return replace(
            self,
            marker=placed.marker,
            marker_height_m=placed.height_m,
            board_sag_m=0.0,
            extra_markers=(),
        )

    @property
    def marker_center_W(self) -> F64:
        if self.marker_on_floor:
            return np.array([self.floor_marker_xy_m[0], self.floor_marker_xy_m[1], 0.0])
        return np.array([0.0, 0.0, self.marker_height_m])

    def sag_O(self, X_O: npt.ArrayLike) -> npt.NDArray:
        """Height of the bowed sheet above the board's plane (O's z, out of the face) at the
        horizontal coordinates `X_O` of the marker frame: a parabola, `board_sag_m` on the
        centre line and 0 at the board's left and right edges."""
        b = self.board_half_m
        x = np.asarray(X_O, dtype=np.float64)
        return self.board_sag_m * (1.0 - (x / b) ** 2)

    def marker_corners_O(self) -> F64:
        """The marker's outer corners on the (bowed) sheet, OpenCV's order."""
        corners = self.marker.corners_O()
        if self.board_sag_m != 0.0:
            corners[:, 2] = self.sag_O(corners[:, 0])
        return corners


# --- textures ------------------------------------------------------------------------------
def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: int) -> npt.NDArray:
    """Random values in [-1, 1] varying over about `cell_px` pixels (blurry blobs)."""
    h, w = shape
    coarse = rng.uniform(-1.0, 1.0, (max(2, h // cell_px + 2), max(2, w // cell_px + 2)))
    return cv2.resize(coarse.astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)


def floor_texture(scene: Scene, texel_m: float) -> tuple[npt.NDArray[np.float32], F64]:
    """The floor (gray 0..1) and the world (x, y) of its texel (0, 0) centre; rows run along
    +x, columns along +y. A matte speckled floor (the flow deck needs texture) with the pad."""
    rng = np.random.default_rng(scene.texture_seed)
    nx = math.ceil((scene.room_front_x_m - scene.room_back_x_m) / texel_m)
    ny = math.ceil(2.0 * scene.room_half_width_m / texel_m)
    tex = 0.45 + 0.10 * smooth_noise(rng, (nx, ny), 40) + 0.05 * smooth_noise(rng, (nx, ny), 4)
    tex += rng.normal(0.0, 0.03, (nx, ny)).astype(np.float32)
    # Floor tiles 0.5 m apart: faint grout lines give the background some straight edges.
    tile_px = max(1, round(0.5 / texel_m))
    tex[::tile_px, :] *= 0.8
    tex[:, ::tile_px] *= 0.8
    origin = np.array([scene.room_back_x_m + texel_m / 2, -scene.room_half_width_m + texel_m / 2])
    # The landing pad: light square with a dark cross marking its centre.
    cx = (scene.pad_center_x_m - origin[0]) / texel_m
    cy = (scene.pad_center_y_m - origin[1]) / texel_m
    half = scene.pad_side_m / 2.0 / texel_m
    x0, x1 = round(cx - half), round(cx + half)
    y0, y1 = round(cy - half), round(cy + half)
    tex[max(x0, 0) : max(x1, 0), max(y0, 0) : max(y1, 0)] = 0.8
    bar = max(1, round(0.01 / texel_m))
    arm = round(half * 0.6)
    ic, jc = round(cx), round(cy)
    tex[max(ic - arm, 0) : ic + arm, max(jc - bar, 0) : jc + bar] = 0.15
    tex[max(ic - bar, 0) : ic + bar, max(jc - arm, 0) : jc + arm] = 0.15
    return np.clip(tex, 0.0, 1.0).astype(np.float32), origin


def wall_texture(seed: int, shape: tuple[int, int]) -> npt.NDArray[np.float32]:
    """A wall (gray 0..1): smooth shading, a few darker and lighter panels (posters,
    doors) whose edges give a detector something that is not a marker."""
    rng = np.random.default_rng(seed)
    h, w = shape
    tex = 0.62 + 0.08 * smooth_noise(rng, shape, max(8, w // 8))
    for _ in range(6):
        ph, pw = int(rng.integers(h // 8, h // 3)), int(rng.integers(w // 12, w // 5))
        r0, c0 = int(rng.integers(0, h - ph)), int(rng.integers(0, w - pw))
        tex[r0 : r0 + ph, c0 : c0 + pw] = float(rng.uniform(0.2, 0.9))
    tex += 0.02 * smooth_noise(rng, shape, 3)
    return np.clip(tex, 0.0, 1.0).astype(np.float32)
