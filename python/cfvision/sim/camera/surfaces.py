"""What the simulated camera draws: the room around it and the marker's stand, as radiance
(0..1 of the white level). The per-pixel work is the core's (`trace_room`, `blend_plane` of
`core.load_backend(backend)`: Rust, or its numpy/OpenCV twin); here is what to draw where.

- The room (floor, walls, ceiling) is traced on a grid `BACKGROUND_SCALE` times coarser than
  the image (each ray exits the box through one face; the face's texture coordinates follow
  from the hit point) and scaled up: it is only the background.
- The stand's board with the marker is a plane: its texture coordinates are a homography of
  the normalised rays. Within the board's bounding box in the image the board is supersampled
  (n x n samples per pixel, from the texture level that matches the sample spacing, then box
  averaged), so each pixel is close to the area integral of the sharp scene over it and the
  marker's edges are where the geometry says, to a few hundredths of a pixel. The post below
  it is a plane of the same kind, and a sheet over the board (an occlusion) is in its texture.
  A bowed sheet (`Scene.board_sag_m`) is traced instead: each ray meets the plane, then the
  cylinder of the bow by a few fixed-point steps (the bow is shallow: they converge at once).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.core import load_backend
from cfvision.sim.camera.lens import LensModel, plane_pixel_box, ray_pairs
from cfvision.sim.camera.scene import Scene, floor_texture, wall_texture
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

# Texels per marker cell at the finest texture level, and the number of levels (each halves).
CELL_TEXELS = 64
TEXTURE_LEVELS = 9
# The background is traced on a grid this many times coarser than the image.
BACKGROUND_SCALE = 4
# Board supersampling: at most this many samples per frame, and n x n per pixel within limits.
SAMPLE_BUDGET = 120_000
MIN_SUPERSAMPLE = 2
# Texture level: floor(log2(texels per sample) + LEVEL_BIAS); 1 would never alias, 0.5 rounds.
LEVEL_BIAS = 0.5
MAX_SUPERSAMPLE = 4
# Boxes larger than this (the board wider than ~250 px, the marker closer than ~0.3 m) get
# one sample per pixel: corners then land within ~0.06 px instead of ~0.01 px, and the frame
# stays within its time budget.
FULL_SAMPLING_MAX_AREA_PX = 60_000
# Fixed-point steps from the plane's hit to the bowed sheet's (each gains the ratio of the
# bow's slope to the ray's incidence, well below 1e-2 for bows of a few per cent).
SAG_STEPS = 4
# Texture coordinate given to samples that miss (behind the camera): far outside any texture.
MISS = -1.0e4
CEILING_GRAY = 0.8
WALL_TEXEL_M = 0.02
POST_TEXEL_M = 0.002
FLOOR_TEXEL_M = 0.01


# --- textures -------------------------------------------------------------------------------
def _pyramid(image: F32, levels: int) -> list[F32]:
    """Box-filtered levels (each texel the mean of 2x2 of the level below)."""
    out = [image]
    for _ in range(levels - 1):
        prev = out[-1]
        h, w = prev.shape[:2]
        if h < 2 or w < 2:
            break
        half = cv2.resize(prev, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        out.append(np.asarray(half, dtype=np.float32))
    for level in out:
        level.setflags(write=False)  # cached and shared by every renderer of the scene
    return out


@dataclass(frozen=True)
class BoardTexture:
    """The stand (board + post) in the marker object frame O as premultiplied (gray*alpha,
    alpha) texture levels; texel (0, 0) of level 0 covers the board's top-left corner."""

    levels: tuple[F32, ...]
    texel_m: float
    origin_O: tuple[float, float]  # (X, Y) of the top-left texel's outer corner

    def homography(self, level: int) -> F64:
        """(X, Y, 1) in O -> texture coordinates (u, v, 1) of `level` (texel centres at
        integers, as cv2.remap reads them)."""
        s = self.texel_m * (1 << level)
        x0, y0 = self.origin_O
        return np.array([[1.0 / s, 0.0, -x0 / s - 0.5], [0.0, -1.0 / s, y0 / s - 0.5], [0, 0, 1]])


@functools.lru_cache(maxsize=12)
def _board_texture(
    scene: Scene, occlusion_fraction: float = 0.0, back: bool = False
) -> BoardTexture:
    """The white board with the marker (or its plain back, or a sheet over part of it)."""
    marker = scene.marker
    cells = marker.modules
    texel_m = marker.module_m / CELL_TEXELS
    q = scene.quiet_zone_cells * CELL_TEXELS
    board_px = cells * CELL_TEXELS + 2 * q
    align = 1 << (TEXTURE_LEVELS - 1)
    side = int(math.ceil(board_px / align) * align)
    gray = np.zeros((side, side), np.float32)
    alpha = np.zeros((side, side), np.float32)
    gray[:board_px, :board_px] = scene.board_white
    alpha[:board_px, :board_px] = 1.0
    if back:
        gray[:board_px, :board_px] = 0.5 * scene.board_white
    else:
        code = marker.image(CELL_TEXELS).astype(np.float32) / 255.0
        ink = scene.marker_black + (scene.board_white - scene.marker_black) * code
        gray[q : q + cells * CELL_TEXELS, q : q + cells * CELL_TEXELS] = ink
    if occlusion_fraction > 0.0 and not back:
        # A sheet hanging over the board from its left edge, covering that fraction of the
        # marker (all of the board when the fraction is 1).
        right = q + round(occlusion_fraction * cells * CELL_TEXELS)
        if occlusion_fraction >= 1.0:
            right = board_px
        rng = np.random.default_rng(scene.texture_seed + 101)
        sheet = 0.45 + 0.05 * rng.standard_normal((board_px, right), dtype=np.float32)
        gray[:board_px, :right] = np.clip(sheet, 0.0, 1.0)
    premul = np.dstack([gray * alpha, alpha])
    half = scene.board_half_m
    return BoardTexture(tuple(_pyramid(premul, TEXTURE_LEVELS)), texel_m, (-half, half))


@functools.lru_cache(maxsize=8)
def _post_texture(scene: Scene) -> BoardTexture:
    """The post from the board's lower edge down to the floor, in the board's plane."""
    texel_m = POST_TEXEL_M
    length_m = scene.marker_height_m - scene.board_half_m
    rows = math.ceil(length_m / texel_m)
    cols = math.ceil(scene.post_width_m / texel_m)
    premul = np.zeros((rows + 2, cols + 2, 2), np.float32)
    premul[1 : rows + 1, 1 : cols + 1] = (scene.post_gray, 1.0)
    origin = (-scene.post_width_m / 2.0 - texel_m, -scene.board_half_m + texel_m)
    return BoardTexture(tuple(_pyramid(premul, 4)), texel_m, origin)


@dataclass(frozen=True)
class _Atlas:
    image: F32
    # per face: row offset in the atlas
    offsets: dict[str, int]


@functools.lru_cache(maxsize=8)
def _room_atlas(scene: Scene) -> _Atlas:
    floor, _ = floor_texture(scene, FLOOR_TEXEL_M)
    depth = scene.room_front_x_m - scene.room_back_x_m
    width = 2.0 * scene.room_half_width_m
    rows = math.ceil(scene.room_height_m / WALL_TEXEL_M)
    seed = scene.texture_seed
    faces = {
        "floor": floor,
        "back": wall_texture(seed + 1, (rows, math.ceil(width / WALL_TEXEL_M))),
        "front": wall_texture(seed + 2, (rows, math.ceil(width / WALL_TEXEL_M))),
        "left": wall_texture(seed + 3, (rows, math.ceil(depth / WALL_TEXEL_M))),
        "right": wall_texture(seed + 4, (rows, math.ceil(depth / WALL_TEXEL_M))),
        "ceiling": np.full((4, 4), CEILING_GRAY, np.float32),
    }
    cols = max(f.shape[1] for f in faces.values())
    offsets: dict[str, int] = {}
    blocks = []
    row = 0
    for name, tex in faces.items():
        # one texel of gap between faces so bilinear reads never bleed across
        block = np.zeros((tex.shape[0] + 2, cols), np.float32)
        block[1 : 1 + tex.shape[0], : tex.shape[1]] = tex
        block[1 : 1 + tex.shape[0], tex.shape[1] :] = tex[:, -1:]
        offsets[name] = row + 1
        blocks.append(block)
        row += block.shape[0]
    atlas = np.vstack(blocks)
    atlas.setflags(write=False)  # cached and shared by every renderer of the scene
    return _Atlas(atlas, offsets)


# --- drawing --------------------------------------------------------------------------------


def blend_texture(
    image: F32,
    texture: npt.NDArray[np.float32],
    uv: npt.NDArray[Any],
    box: tuple[int, int, int, int],
    n: int,
) -> None:
    """Composites `texture` (premultiplied radiance and coverage, 2 channels) into the pixel
    `box` of `image`, sampled at texture coordinates `uv` (one per pixel of the box),
    supersampled n x n: bilinear resizing puts the sub-samples of pixel (i, j) at
    (j + (k + 0.5)/n - 0.5, ...), the texture coordinates of the sub-pixel centres to first
    order, and the area average brings them back."""
    x0, y0, x1, y1 = box
    if n > 1:
        uv = cv2.resize(uv, ((x1 - x0) * n, (y1 - y0) * n), interpolation=cv2.INTER_LINEAR)
    samples = cv2.remap(
        texture,
        uv,
        None,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0.0, 0.0, 0.0, 0.0),
    )
    if n > 1:
        samples = cv2.resize(samples, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    region = image[y0:y1, x0:x1]
    region *= 1.0 - samples[..., 1]
    region += samples[..., 0]


@dataclass(frozen=True)
class _Stand:
    """A further marker's stand: its scene (`Scene.stand_of`) and textures."""

    scene: Scene
    board: BoardTexture
    back: BoardTexture
    post: BoardTexture

    @classmethod
    def of(cls, scene: Scene) -> _Stand:
        return cls(
            scene, _board_texture(scene), _board_texture(scene, back=True), _post_texture(scene)
        )


class Surfaces:
    """The room and the stand of `scene`, drawn through `lens` at `calibration`'s size."""

    def __init__(
        self,
        calibration: CameraCalibration,
        scene: Scene,
        lens: LensModel,
        backend: str = "rust",
    ) -> None:
        self.scene = scene
        self._core = load_backend(backend)
        self.lens = lens
        self.width, self.height = calibration.image_size
        if self.width % BACKGROUND_SCALE or self.height % BACKGROUND_SCALE:
            raise ValueError(
                f"calibration.image_size: must be a multiple of {BACKGROUND_SCALE}, "
                f"got {calibration.image_size}"
            )
        self._rays = ray_pairs(calibration, 1)  # (h, w, 2) float32
        self._coarse_rays = ray_pairs(calibration, BACKGROUND_SCALE)
        # Textures depend on the scene alone: built once per process for each scene.
        self._board = _board_texture(self.scene)
        self._board_back = _board_texture(self.scene, back=True)
        self._post = _post_texture(self.scene)
        self._atlas = _room_atlas(self.scene)
        self._extra_stands = tuple(
            _Stand.of(self.scene.stand_of(placed)) for placed in self.scene.extra_markers
        )
        sc = self.scene
        self._room = (
            sc.room_back_x_m, sc.room_front_x_m, sc.room_half_width_m, sc.room_height_m,
            WALL_TEXEL_M, FLOOR_TEXEL_M,
        )  # fmt: skip
        off = self._atlas.offsets
        self._face_rows = tuple(
            float(off[f]) for f in ("back", "front", "left", "right", "floor", "ceiling")
        )

    def radiance(
        self,
        R_W_C: F64,
        p_W_C: F64,
        R_C_O: F64,
        t_C_O: F64,
        floor_Y: float,
        occlusion_fraction: float,
        extra_poses: Sequence[tuple[F64, F64]] = (),
    ) -> F32:
        """The scene's radiance at each pixel from the camera pose (R_W_C, p_W_C), the stand
        at (R_C_O, t_C_O) with the floor at Y = `floor_Y` of its frame O; `extra_poses` are
        the (R_C_O, t_C_O) of the scene's further markers, in its order (their floor is at
        their own stand's foot)."""
        image = self._background(R_W_C, p_W_C)
        if len(extra_poses) != len(self._extra_stands):
            raise ValueError(
                f"extra_poses: {len(self._extra_stands)} expected, got {len(extra_poses)}"
            )
        if not extra_poses:
            self._draw_board(image, R_C_O, t_C_O, floor_Y, occlusion_fraction)
            return image
        # Painter's order: the farthest stand first, so nearer boards cover it.
        draws: list[tuple[float, int]] = [(float(np.linalg.norm(t_C_O)), -1)]
        draws += [(float(np.linalg.norm(t)), k) for k, (_, t) in enumerate(extra_poses)]
        for _, k in sorted(draws, reverse=True):
            if k < 0:
                self._draw_board(image, R_C_O, t_C_O, floor_Y, occlusion_fraction)
            else:
                R, t = extra_poses[k]
                self._draw_stand(image, self._extra_stands[k], R, t)
        return image

    def _draw_stand(self, image: F32, stand: _Stand, R_C_O: F64, t_C_O: F64) -> None:
        """A further marker's flat board and its post down to the floor."""
        sc = stand.scene
        back = (-R_C_O.T @ t_C_O)[2] <= 0.0
        b = sc.board_half_m
        board = stand.back if back else stand.board
        self._draw_plane(image, R_C_O, t_C_O, board, (-b, b, -b, b), supersample=True)
        hw = sc.post_width_m / 2.0
        if -sc.marker_height_m < -b:
            self._draw_plane(
                image, R_C_O, t_C_O, stand.post, (-hw, hw, -sc.marker_height_m, -b),
                supersample=False,
            )  # fmt: skip

    def _background(self, R: F64, p: F64) -> F32:
        sc = self.scene
        inside = np.array([
            np.clip(p[0], sc.room_back_x_m + 1e-3, sc.room_front_x_m - 1e-3),
            np.clip(p[1], -sc.room_half_width_m + 1e-3, sc.room_half_width_m - 1e-3),
            np.clip(p[2], 1e-3, sc.room_height_m - 1e-3),
        ], dtype=np.float64)  # fmt: skip
        return self._core.trace_room(
            self._coarse_rays, np.ascontiguousarray(R, dtype=np.float64), inside,
            self._atlas.image, self._room, self._face_rows, (self.width, self.height),
        )  # fmt: skip

    def _texture_for(self, occlusion_fraction: float) -> BoardTexture:
        if occlusion_fraction <= 0.0:
            return self._board
        key = round(min(occlusion_fraction, 1.0) * 64)
        if key == 0:
            return self._board
        return _board_texture(self.scene, key / 64.0)

    def _draw_board(
        self,
        image: F32,
        R_C_O: F64,
        t_C_O: F64,
        floor_Y: float,
        occlusion_fraction: float,
    ) -> None:
        p_O_C = -R_C_O.T @ t_C_O
        back = p_O_C[2] <= 0.0
        board = self._board_back if back else self._texture_for(occlusion_fraction)
        b = self.scene.board_half_m
        self._draw_plane(image, R_C_O, t_C_O, board, (-b, b, -b, b), supersample=True, bowed=True)
        if self.scene.marker_on_floor:
            return  # a board lying on the floor has no post
        # The post stands on the floor: with the stand lowered, its end is below the floor.
        hw = self.scene.post_width_m / 2.0
        post_bottom = max(-self.scene.marker_height_m, floor_Y)
        if post_bottom < -b:
            self._draw_plane(
                image, R_C_O, t_C_O, self._post, (-hw, hw, post_bottom, -b), supersample=False
            )

    def _draw_plane(
        self,
        image: F32,
        R_C_O: F64,
        t_C_O: F64,
        tex: BoardTexture,
        rect_O: tuple[float, float, float, float],
        supersample: bool,
        bowed: bool = False,
    ) -> None:
        """Composites the part `rect_O` (X0, X1, Y0, Y1) of a texture lying in the O plane
        (on the scene's bowed sheet with `bowed`)."""
        bowed = bowed and self.scene.board_sag_m != 0.0
        box = self._plane_bbox(R_C_O, t_C_O, rect_O, bowed)
        if box is None:
            return
        x0, y0, x1, y1 = box
        # Plane -> normalised image: q ~ M (X, Y, 1); its inverse maps rays to the plane.
        M = np.column_stack([R_C_O[:, 0], R_C_O[:, 1], t_C_O])
        if abs(np.linalg.det(M)) < 1e-12:
            return  # the camera is in the plane: it sees the board edge-on
        M_inv = np.linalg.inv(M)
        area = (x1 - x0) * (y1 - y0)
        n = 1
        if supersample:
            n = min(
                max(math.isqrt(SAMPLE_BUDGET // max(area, 1)), MIN_SUPERSAMPLE), MAX_SUPERSAMPLE
            )
            if area > FULL_SAMPLING_MAX_AREA_PX:
                n = 1  # a marker filling the frame: one sample per pixel keeps the frame fast
        footprint = self._footprint(tex.homography(0) @ M_inv, t_C_O, box)
        level = math.floor(math.log2(max(footprint / n, 1e-6)) + LEVEL_BIAS)
        level = min(max(level, 0), len(tex.levels) - 1)
        H = tex.homography(level) @ M_inv
        # The texture must not show beyond rect_O (the post ends at the floor, say).
        scale = 1.0 / (1 << level)
        v_max: float | None = ((tex.origin_O[1] - rect_O[2]) / tex.texel_m) * scale - 0.5
        if v_max is not None and v_max >= tex.levels[level].shape[0] - 1:
            v_max = None
        if not bowed:
            self._core.blend_plane(image, self._rays, box, H, tex.levels[level], n, v_max)
            return
        rays = self._rays[y0:y1, x0:x1]
        # Rays beyond the plane's horizon meet it behind the camera (w <= 0): they miss.
        w = H[2, 0] * rays[..., 0] + H[2, 1] * rays[..., 1] + H[2, 2]
        R_O_C = R_C_O.T
        p_O_C = -R_O_C @ t_C_O
        uv = self._core.bowed_plane_uv(
            self._rays, box, np.ascontiguousarray(R_O_C), p_O_C, self.scene.board_sag_m,
            self.scene.board_half_m, SAG_STEPS, tex.homography(level),
        )  # fmt: skip
        behind = w <= 0.0
        if np.any(behind):
            uv[behind] = MISS
        if v_max is not None:
            uv[uv[..., 1] > v_max] = MISS
        blend_texture(image, tex.levels[level], uv, (x0, y0, x1, y1), n)

    def _footprint(self, H0: F64, t_C_O: F64, box: tuple[int, int, int, int]) -> float:
        """Level-0 texels per pixel at the plane origin's image (the marker's centre), or at
        the box's centre when that is not in view."""
        x0, y0, x1, y1 = box
        i, j = (y0 + y1) // 2, (x0 + x1) // 2
        if t_C_O[2] > 1e-6:
            c = self.lens.project(t_C_O.reshape(1, 3))[0]
            if x0 <= c[0] < x1 and y0 <= c[1] < y1:
                i, j = round(c[1]), round(c[0])
        i = min(max(i, 1), self.height - 2)
        j = min(max(j, 1), self.width - 2)
        pts = self._rays[[i, i, i, i - 1, i + 1], [j, j - 1, j + 1, j, j]].astype(np.float64)
        q = np.column_stack([pts, np.ones(5)]) @ H0.T
        if np.any(q[:, 2] <= 0.0):
            return 1.0
        uv = q[:, :2] / q[:, 2:3]
        fu = float(np.hypot(*(uv[2] - uv[1]))) / 2.0
        fv = float(np.hypot(*(uv[4] - uv[3]))) / 2.0
        return max(fu, fv)

    def _plane_bbox(
        self,
        R_C_O: F64,
        t_C_O: F64,
        rect_O: tuple[float, float, float, float],
        bowed: bool = False,
    ) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1) holding the rectangle rect_O of the O plane (of the
        bowed sheet with `bowed`)."""
        sag = self.scene.sag_O if bowed else None
        return plane_pixel_box(
            self.lens, R_C_O, t_C_O, rect_O, (self.width, self.height), sag_O=sag
        )
