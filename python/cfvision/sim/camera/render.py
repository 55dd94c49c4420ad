"""The simulated camera's renderer: the scene of `sim.scene`, seen through a calibrated lens.

How a frame is made (all in numpy and OpenCV, no per-pixel Python):

- Once per renderer, every pixel centre gets its undistorted normalised ray by inverting the
  lens model (Newton's method), at full resolution and on a coarse grid for the background.
- The room (floor, walls, ceiling) is traced on the coarse grid (each ray exits the box through
  one face; the face's texture coordinates follow from the hit point) and scaled up: it is only
  the background.
- The stand board with the marker is a plane: its texture coordinates are a homography of the
  normalised rays. Within the board's bounding box in the image the board is supersampled
  (n x n samples per pixel, from the texture level that matches the sample spacing, then box
  averaged), so each pixel is close to the area integral of the sharp scene over it and the
  marker's edges are where the geometry says, to a few hundredths of a pixel.
- Then the optical and sensor effects (blur, motion blur, glare, exposure, noise, contrast,
  interference lines) and the 8-bit quantisation, and the analog video link's artefacts when
  `Effects.analog` turns them on (`sim.camera.analog`: rolling shutter and interlacing before the
  sensor noise, bleed, bands and bursts after it, the receiver's JPEG after the quantisation).

The lens model is cfvision's (`vision.calibration`, docs/frames.md "Camera model"): the full
camera matrix fx, fy, skew, cx, cy and the Brown coefficients k1 k2 p1 p2 k3, so u = fx xd +
skew yd + cx. That is OpenCV's `projectPoints` with the skew K[0, 1] applied as well (OpenCV
drops it): the detector, refinement and pose, which use the full K, see the scene exactly.
A strongly distorting polynomial (the thesis calibration is one) stops growing with the radius
and folds back; out there it describes no lens. From the radius where the radial curve's slope
has fallen to `BLEND_SLOPE` on, the renderer continues it as a straight line (and holds the
tangential terms), so every pixel still sees one direction and the periphery looks like a
wide-angle lens. Inside that radius (`LensModel.exact_radius`) the model is the calibration's
exactly.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.frames import R_M_O, rot_x, rot_y, rot_z
from cfvision.sim.camera import analog
from cfvision.sim.camera.analog import NO_ANALOG, AnalogLink
from cfvision.sim.camera.scene import MarkerSpec, Scene, floor_texture, wall_texture
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

# Where the extended lens model leaves the polynomial: slope of rd(r) fallen to this.
BLEND_SLOPE = 0.5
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
# Texture coordinate given to samples that miss (behind the camera): far outside any texture.
MISS = -1.0e4
CEILING_GRAY = 0.8
WALL_TEXEL_M = 0.02
POST_TEXEL_M = 0.002
FLOOR_TEXEL_M = 0.01
NEWTON_ITERATIONS = 25
# Second word of the analog artefacts' generator seed (any constant apart from the noise's).
ANALOG_STREAM = 0xA7A1


# --- the lens ------------------------------------------------------------------------------
class LensModel:
    """The pinhole with skew + Brown model of `CameraCalibration`, continued linearly beyond
    `exact_radius` when the polynomial folds back."""

    def __init__(self, calibration: CameraCalibration) -> None:
        self.calibration = calibration
        self.fx, self.fy, self.skew = calibration.fx, calibration.fy, calibration.skew
        self.cx, self.cy = calibration.cx, calibration.cy
        k1, k2, p1, p2, k3 = (float(c) for c in calibration.dist_coeffs)
        self.k1, self.k2, self.p1, self.p2, self.k3 = k1, k2, p1, p2, k3
        self.exact_radius = self._blend_radius()
        rb = self.exact_radius
        if math.isfinite(rb):
            s = rb * rb
            self._g_b = rb * (1.0 + s * (k1 + s * (k2 + s * k3)))
            self._m_b = 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3))
        else:
            self._g_b, self._m_b = math.inf, 1.0

    def _blend_radius(self) -> float:
        fold = self.calibration.max_valid_radius()
        if not math.isfinite(fold):
            return math.inf
        # slope 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 (s = r^2) falls from 1 at 0 to 0 at the fold
        rs = np.linspace(0.0, fold, 20001)
        s = rs * rs
        slope = 1.0 + s * (3.0 * self.k1 + s * (5.0 * self.k2 + s * 7.0 * self.k3))
        below = np.nonzero(slope <= BLEND_SLOPE)[0]
        return float(rs[below[0]]) if below.size else fold

    @property
    def exact_radius_px(self) -> float:
        """Approximate pixel radius around the principal point inside which the model is
        the calibration's exactly (inf when the polynomial never folds)."""
        if not math.isfinite(self.exact_radius):
            return math.inf
        return self._g_b * min(self.fx, self.fy)

    def distort(self, x: npt.NDArray, y: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
        """Normalised undistorted -> normalised distorted coordinates."""
        r2 = x * x + y * y
        q = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xt, yt = x, y
        if math.isfinite(self.exact_radius):
            r = np.sqrt(r2)
            outside = r > self.exact_radius
            if np.any(outside):
                r_safe = np.where(outside, r, 1.0)
                q = np.where(outside, (self._g_b + self._m_b * (r - self.exact_radius)) / r_safe, q)
                # the tangential terms are held at their value on the blend circle
                shrink = np.where(outside, self.exact_radius / r_safe, 1.0)
                xt, yt = x * shrink, y * shrink
        rt2 = xt * xt + yt * yt
        xd = x * q + 2.0 * self.p1 * xt * yt + self.p2 * (rt2 + 2.0 * xt * xt)
        yd = y * q + self.p1 * (rt2 + 2.0 * yt * yt) + 2.0 * self.p2 * xt * yt
        return xd, yd

    def pixels(self, x: npt.NDArray, y: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
        xd, yd = self.distort(x, y)
        return self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy

    def project(self, points_C: npt.ArrayLike) -> F64:
        """Pixels (N, 2) of camera-frame points (N, 3) with z > 0."""
        p = np.asarray(points_C, dtype=np.float64).reshape(-1, 3)
        u, v = self.pixels(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2])
        return np.stack([u, v], axis=1)

    def rays(self, u: npt.NDArray, v: npt.NDArray) -> tuple[F64, F64]:
        """Pixels -> undistorted normalised coordinates (the inverse of `pixels`)."""
        yd = (np.asarray(v, dtype=np.float64) - self.cy) / self.fy
        xd = (np.asarray(u, dtype=np.float64) - self.cx - self.skew * yd) / self.fx
        # Start from the inverse of the radial curve alone (monotone by construction).
        rd = np.hypot(xd, yd)
        r_max = max(4.0, float(rd.max()) * 4.0) if rd.size else 4.0
        table_r = np.linspace(0.0, r_max, 8192)
        table_x, _ = self.distort(table_r, np.zeros_like(table_r))
        # remove the (tiny) tangential contribution so the table is the radial curve only
        table_g = table_x - self.p2 * table_r * table_r
        if math.isfinite(self.exact_radius):
            out = table_r > self.exact_radius
            table_g[out] = self._g_b + self._m_b * (table_r[out] - self.exact_radius)
        r0 = np.interp(rd, table_g, table_r)
        scale = np.where(rd > 0.0, r0 / np.where(rd > 0.0, rd, 1.0), 1.0)
        x, y = xd * scale, yd * scale
        h = 1e-7
        for _ in range(NEWTON_ITERATIONS):
            fx_, fy_ = self.distort(x, y)
            ex, ey = fx_ - xd, fy_ - yd
            ax, ay = self.distort(x + h, y)
            bx, by = self.distort(x, y + h)
            j00, j10 = (ax - fx_) / h, (ay - fy_) / h
            j01, j11 = (bx - fx_) / h, (by - fy_) / h
            det = j00 * j11 - j01 * j10
            det = np.where(np.abs(det) > 1e-12, det, 1e-12)
            x = x - (j11 * ex - j01 * ey) / det
            y = y - (j00 * ey - j10 * ex) / det
        return x, y


@functools.lru_cache(maxsize=8)
def _ray_grid(calibration: CameraCalibration, step: int) -> tuple[F32, F32]:
    """Undistorted normalised rays of the image's pixel centres (step 1), or of the centres of
    step x step blocks (what cv2.resize maps a coarse grid's pixels to)."""
    w, h = calibration.image_size
    lens = LensModel(calibration)
    off = (step - 1) / 2.0
    us = np.arange(w // step) * step + off
    vs = np.arange(h // step) * step + off
    uu, vv = np.meshgrid(us, vs)
    x, y = lens.rays(uu, vv)
    return x.astype(np.float32), y.astype(np.float32)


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
    return out


@dataclass(frozen=True)
class BoardTexture:
    """The stand (board + post) in the marker object frame O as premultiplied (gray*alpha,
    alpha) texture levels; texel (0, 0) of level 0 covers the board's top-left corner."""

    levels: list[F32]
    texel_m: float
    origin_O: tuple[float, float]  # (X, Y) of the top-left texel's outer corner

    def homography(self, level: int) -> F64:
        """(X, Y, 1) in O -> texture coordinates (u, v, 1) of `level` (texel centres at
        integers, as cv2.remap reads them)."""
        s = self.texel_m * (1 << level)
        x0, y0 = self.origin_O
        return np.array([[1.0 / s, 0.0, -x0 / s - 0.5], [0.0, -1.0 / s, y0 / s - 0.5], [0, 0, 1]])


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
    return BoardTexture(_pyramid(premul, TEXTURE_LEVELS), texel_m, (-half, half))


def _post_texture(scene: Scene) -> BoardTexture:
    """The post from the board's lower edge down to the floor, in the board's plane."""
    texel_m = POST_TEXEL_M
    length_m = scene.marker_height_m - scene.board_half_m
    rows = math.ceil(length_m / texel_m)
    cols = math.ceil(scene.post_width_m / texel_m)
    premul = np.zeros((rows + 2, cols + 2, 2), np.float32)
    premul[1 : rows + 1, 1 : cols + 1] = (scene.post_gray, 1.0)
    origin = (-scene.post_width_m / 2.0 - texel_m, -scene.board_half_m + texel_m)
    return BoardTexture(_pyramid(premul, 4), texel_m, origin)


@dataclass(frozen=True)
class _Atlas:
    image: F32
    # per face: row offset in the atlas
    offsets: dict[str, int]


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
    return _Atlas(np.vstack(blocks), offsets)


# --- effects --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Effects:
    """Optical, sensor and video-link effects. Intensities in digital numbers (0..255)."""

    noise_sigma: float = 0.0  # Gaussian read noise
    shot_noise: float = 0.0  # photon noise: sigma at the white level (scales with sqrt)
    blur_sigma_px: float = 0.0  # optical (defocus) blur, Gaussian
    exposure_time_s: float = 0.0  # motion blur when the render gets a motion
    exposure: float = 1.0  # gain on the scene's radiance
    contrast: float = 1.0  # around mid-gray, after the sensor
    brightness: float = 0.0  # offset after the sensor
    glare_amplitude: float = 0.0  # added at the glare spot's centre
    glare_radius_px: float = 40.0
    glare_position_px: tuple[float, float] | None = None  # None: on the marker's centre
    interference_probability: float = 0.0  # chance per frame of analog interference lines
    interference_amplitude: float = 40.0
    analog: AnalogLink = NO_ANALOG  # the FPV link's artefacts (sim.camera.analog), all off

    def __post_init__(self) -> None:
        for name in (
            "noise_sigma",
            "shot_noise",
            "blur_sigma_px",
            "exposure_time_s",
            "glare_amplitude",
            "interference_amplitude",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"effects.{name}: must be >= 0 and finite, got {value!r}")
        for name in ("exposure", "contrast", "glare_radius_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"effects.{name}: must be positive and finite, got {value!r}")
        if not math.isfinite(self.brightness):
            raise ValueError(f"effects.brightness: must be finite, got {self.brightness!r}")
        if not isinstance(self.analog, AnalogLink):
            raise ValueError(
                f"effects.analog: must be a sim.camera.analog.AnalogLink, got {self.analog!r}"
            )
        if not 0.0 <= self.interference_probability <= 1.0:
            raise ValueError(
                "effects.interference_probability: must be in [0, 1], "
                f"got {self.interference_probability!r}"
            )


NO_EFFECTS = Effects()


@dataclass(frozen=True)
class CameraMotion:
    """The camera's motion during the exposure: world velocity and world angular velocity
    (a yaw rate is (0, 0, yaw_rate)). The rendered pose is the middle of the exposure."""

    v_W_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_W_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MarkerOffset:
    """The stand moved from its place (the `marker_moved` fault)."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    dz_m: float = 0.0
    dyaw_deg: float = 0.0


# --- the renderer ---------------------------------------------------------------------------
class Renderer:
    """Renders 8-bit gray frames of `scene` through `calibration` (thesis default)."""

    def __init__(
        self,
        calibration: CameraCalibration | None = None,
        scene: Scene | None = None,
        seed: int = 0,
    ) -> None:
        self.calibration = calibration or CameraCalibration.thesis_default()
        self.scene = scene or Scene()
        self.lens = LensModel(self.calibration)
        self.width, self.height = self.calibration.image_size
        if self.width % BACKGROUND_SCALE or self.height % BACKGROUND_SCALE:
            raise ValueError(
                f"calibration.image_size: must be a multiple of {BACKGROUND_SCALE}, "
                f"got {self.calibration.image_size}"
            )
        rx, ry = _ray_grid(self.calibration, 1)
        self._rays = np.dstack([rx, ry])  # (h, w, 2): what cv2.perspectiveTransform takes
        self._bx, self._by = _ray_grid(self.calibration, BACKGROUND_SCALE)
        self._board = _board_texture(self.scene)
        self._board_back = _board_texture(self.scene, back=True)
        self._post = _post_texture(self.scene)
        self._occluded: dict[int, BoardTexture] = {}
        self._atlas = _room_atlas(self.scene)
        self._rng = np.random.default_rng(seed)
        self._noise: F32 | None = None
        self._seed = seed
        # The analog artefacts draw from their own stream, so turning one on leaves the
        # sensor noise of every frame as it was.
        self._analog_rng: np.random.Generator | None = None

    # --- geometry ------------------------------------------------------------------------
    def marker_pose_W(self, offset: MarkerOffset | None = None) -> tuple[F64, F64]:
        """(R_W_O, p_W_O): the marker object frame in the world."""
        o = offset or MarkerOffset()
        R_W_O = rot_z(math.radians(o.dyaw_deg)) @ R_M_O
        p_W_O = self.scene.marker_center_W + np.array([o.dx_m, o.dy_m, o.dz_m])
        return R_W_O, p_W_O

    def marker_in_camera(
        self, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None = None
    ) -> tuple[F64, F64]:
        """(R_C_O, t_C_O), the true marker pose (frames.marker_in_camera, plus any offset)."""
        R_W_O, p_W_O = self.marker_pose_W(offset)
        R_C_W = np.asarray(R_W_C, dtype=np.float64).T
        return R_C_W @ R_W_O, R_C_W @ (p_W_O - np.asarray(p_W_C, dtype=np.float64))

    def true_corners(
        self, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None = None
    ) -> tuple[F64, bool]:
        """The marker's outer corners in pixels (4, 2), OpenCV order, and whether all four
        are in front of the camera, inside the image and where the lens model is exact."""
        R_C_O, t_C_O = self.marker_in_camera(R_W_C, p_W_C, offset)
        return corners_in_view(self.lens, self.scene.marker, R_C_O, t_C_O)

    # --- rendering -----------------------------------------------------------------------
    def render_linear(
        self,
        R_W_C: F64,
        p_W_C: F64,
        marker_offset: MarkerOffset | None = None,
        occlusion_fraction: float = 0.0,
    ) -> F32:
        """The scene's radiance at each pixel (0..1 of the white level), no effects."""
        R_W_C = np.asarray(R_W_C, dtype=np.float64)
        p_W_C = np.asarray(p_W_C, dtype=np.float64)
        image = self._background(R_W_C, p_W_C)
        self._draw_board(image, R_W_C, p_W_C, marker_offset, occlusion_fraction)
        return image

    def render(
        self,
        R_W_C: F64,
        p_W_C: F64,
        effects: Effects | None = None,
        motion: CameraMotion | None = None,
        marker_offset: MarkerOffset | None = None,
        occlusion_fraction: float = 0.0,
    ) -> U8:
        """One 8-bit gray frame (height, width) from the camera pose (R_W_C, p_W_C)."""
        fx = effects or NO_EFFECTS
        radiance = self.render_linear(R_W_C, p_W_C, marker_offset, occlusion_fraction)
        return self._apply_effects(radiance, fx, R_W_C, p_W_C, motion, marker_offset)

    def _background(self, R: F64, p: F64) -> F32:
        sc = self.scene
        x, y = self._bx, self._by
        # world direction of each coarse ray
        dx = (R[0, 0] * x + R[0, 1] * y + R[0, 2]).astype(np.float32)
        dy = (R[1, 0] * x + R[1, 1] * y + R[1, 2]).astype(np.float32)
        dz = (R[2, 0] * x + R[2, 1] * y + R[2, 2]).astype(np.float32)
        px, py, pz = (
            float(np.clip(p[0], sc.room_back_x_m + 1e-3, sc.room_front_x_m - 1e-3)),
            float(np.clip(p[1], -sc.room_half_width_m + 1e-3, sc.room_half_width_m - 1e-3)),
            float(np.clip(p[2], 1e-3, sc.room_height_m - 1e-3)),
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx < 0, (sc.room_back_x_m - px) / dx, (sc.room_front_x_m - px) / dx)
            ty = np.where(
                dy < 0, (-sc.room_half_width_m - py) / dy, (sc.room_half_width_m - py) / dy
            )
            tz = np.where(dz < 0, -pz / dz, (sc.room_height_m - pz) / dz)
        tx = np.where(np.isfinite(tx) & (tx > 0), tx, np.inf)
        ty = np.where(np.isfinite(ty) & (ty > 0), ty, np.inf)
        tz = np.where(np.isfinite(tz) & (tz > 0), tz, np.inf)
        t = np.minimum(np.minimum(tx, ty), tz)
        hx, hy, hz = px + t * dx, py + t * dy, pz + t * dz
        off = self._atlas.offsets
        hit_x = t == tx
        hit_y = ~hit_x & (t == ty)
        hit_z = ~hit_x & ~hit_y
        # atlas coordinates (u: column, v: row), texel centres at integers
        u_wall_x = (hy + sc.room_half_width_m) / WALL_TEXEL_M - 0.5
        v_wall = (sc.room_height_m - hz) / WALL_TEXEL_M - 0.5
        u_wall_y = (hx - sc.room_back_x_m) / WALL_TEXEL_M - 0.5
        u_floor = (hy + sc.room_half_width_m) / FLOOR_TEXEL_M - 0.5
        v_floor = (hx - sc.room_back_x_m) / FLOOR_TEXEL_M - 0.5
        u = np.select([hit_x, hit_y, hit_z & (dz < 0)], [u_wall_x, u_wall_y, u_floor], default=1.5)
        v = np.select(
            [
                hit_x & (dx < 0),
                hit_x,
                hit_y & (dy > 0),
                hit_y,
                hit_z & (dz < 0),
            ],
            [
                v_wall + off["back"],
                v_wall + off["front"],
                v_wall + off["left"],
                v_wall + off["right"],
                v_floor + off["floor"],
            ],
            default=off["ceiling"] + 1.5,
        )
        coarse = cv2.remap(
            self._atlas.image,
            u.astype(np.float32),
            v.astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        full = cv2.resize(coarse, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        return np.asarray(full, dtype=np.float32)

    def _texture_for(self, occlusion_fraction: float) -> BoardTexture:
        if occlusion_fraction <= 0.0:
            return self._board
        key = round(min(occlusion_fraction, 1.0) * 64)
        if key == 0:
            return self._board
        if key not in self._occluded:
            self._occluded[key] = _board_texture(self.scene, key / 64.0)
        return self._occluded[key]

    def _draw_board(
        self,
        image: F32,
        R_W_C: F64,
        p_W_C: F64,
        offset: MarkerOffset | None,
        occlusion_fraction: float,
    ) -> None:
        R_C_O, t_C_O = self.marker_in_camera(R_W_C, p_W_C, offset)
        p_O_C = -R_C_O.T @ t_C_O
        back = p_O_C[2] <= 0.0
        board = self._board_back if back else self._texture_for(occlusion_fraction)
        b = self.scene.board_half_m
        self._draw_plane(image, R_C_O, t_C_O, board, (-b, b, -b, b), supersample=True)
        # The post stands on the floor: with the stand lowered, its end is below the floor.
        _, p_W_O = self.marker_pose_W(offset)
        floor_Y = -float(p_W_O[2])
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
    ) -> None:
        """Composites the part `rect_O` (X0, X1, Y0, Y1) of a texture lying in the O plane."""
        box = self._plane_bbox(R_C_O, t_C_O, rect_O)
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
            n = int(
                np.clip(math.isqrt(SAMPLE_BUDGET // max(area, 1)), MIN_SUPERSAMPLE, MAX_SUPERSAMPLE)
            )
            if area > FULL_SAMPLING_MAX_AREA_PX:
                n = 1  # a marker filling the frame: one sample per pixel keeps the frame fast
        footprint = self._footprint(tex.homography(0) @ M_inv, t_C_O, box)
        level = math.floor(math.log2(max(footprint / n, 1e-6)) + LEVEL_BIAS)
        level = int(np.clip(level, 0, len(tex.levels) - 1))
        H = tex.homography(level) @ M_inv
        rays = self._rays[y0:y1, x0:x1]
        # Where the plane's horizon crosses the box, rays beyond it meet the plane behind the
        # camera (w <= 0): they must miss. Elsewhere OpenCV's own transform is exact.
        w = H[2, 0] * rays[..., 0] + H[2, 1] * rays[..., 1] + H[2, 2]
        uv = cv2.perspectiveTransform(np.ascontiguousarray(rays), H)
        behind = w <= 0.0
        if np.any(behind):
            uv[behind] = MISS
        # The texture must not show beyond rect_O (the post ends at the floor, say).
        scale = 1.0 / (1 << level)
        v_max = ((tex.origin_O[1] - rect_O[2]) / tex.texel_m) * scale - 0.5
        if v_max < tex.levels[level].shape[0] - 1:
            uv[uv[..., 1] > v_max] = MISS
        if n > 1:
            # Bilinear resizing puts the sub-samples of pixel (i, j) at (j + (k + 0.5)/n - 0.5,
            # ...): the texture coordinates of the n x n sub-pixel centres, to first order.
            uv = cv2.resize(uv, ((x1 - x0) * n, (y1 - y0) * n), interpolation=cv2.INTER_LINEAR)
        samples = cv2.remap(
            tex.levels[level],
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
        self, R_C_O: F64, t_C_O: F64, rect_O: tuple[float, float, float, float]
    ) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1) holding the rectangle rect_O of the O plane."""
        ax, bx, ay, by = rect_O
        t = np.linspace(0.0, 1.0, 17)
        outline = np.vstack(
            [
                np.column_stack([ax + (bx - ax) * t, np.full_like(t, by)]),
                np.column_stack([np.full_like(t, bx), by + (ay - by) * t]),
                np.column_stack([bx + (ax - bx) * t, np.full_like(t, ay)]),
                np.column_stack([np.full_like(t, ax), ay + (by - ay) * t]),
            ]
        )
        pts_C = outline @ R_C_O[:, :2].T + t_C_O
        if np.all(pts_C[:, 2] <= 0.0):
            return None
        if np.any(pts_C[:, 2] <= 1e-3):
            return (0, 0, self.width, self.height)
        px = self.lens.project(pts_C)
        x0 = int(max(math.floor(px[:, 0].min()) - 2, 0))
        y0 = int(max(math.floor(px[:, 1].min()) - 2, 0))
        x1 = int(min(math.ceil(px[:, 0].max()) + 3, self.width))
        y1 = int(min(math.ceil(px[:, 1].max()) + 3, self.height))
        if x1 <= x0 or y1 <= y0:
            return None
        return (x0, y0, x1, y1)

    # --- effects -------------------------------------------------------------------------
    def _noise_field(self) -> F32:
        n = self.width * self.height
        if self._noise is None:
            self._noise = self._rng.standard_normal(2 * n, dtype=np.float32)
        start = int(self._rng.integers(0, n))
        return self._noise[start : start + n].reshape(self.height, self.width)

    def _apply_effects(
        self,
        radiance: F32,
        fx: Effects,
        R_W_C: F64,
        p_W_C: F64,
        motion: CameraMotion | None,
        offset: MarkerOffset | None,
    ) -> U8:
        img = radiance
        if motion is not None and fx.exposure_time_s > 0.0:
            kernel = self._motion_kernel(R_W_C, p_W_C, motion, fx.exposure_time_s, offset)
            if kernel is not None:
                img = np.asarray(
                    cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT), np.float32
                )
        if fx.blur_sigma_px > 0.0:
            img = np.asarray(
                cv2.GaussianBlur(img, (0, 0), fx.blur_sigma_px, borderType=cv2.BORDER_REFLECT),
                np.float32,
            )
        link = fx.analog
        arng = self._analog_generator() if link.active else None
        if link.rolling_shutter or link.interlace:
            img = self._analog_geometry(img, link, R_W_C, p_W_C, motion, offset, arng)
        img = img * np.float32(255.0 * fx.exposure)
        if fx.glare_amplitude > 0.0:
            self._add_glare(img, fx, R_W_C, p_W_C, offset)
        if fx.shot_noise > 0.0:
            img += (
                np.float32(fx.shot_noise / math.sqrt(255.0))
                * np.sqrt(np.maximum(img, 0.0))
                * self._noise_field()
            )
        if fx.noise_sigma > 0.0:
            img += np.float32(fx.noise_sigma) * self._noise_field()
        if fx.contrast != 1.0 or fx.brightness != 0.0:
            img = (img - 127.5) * np.float32(fx.contrast) + np.float32(127.5 + fx.brightness)
        if arng is not None:
            if link.bleed:
                kernel = analog.bleed_kernel(
                    link.bleed_smear_px, link.bleed_ringing, link.bleed_ringing_period_px
                )
                img = analog.bleed(img, kernel)
            if link.bands_probability > 0.0 and arng.random() < link.bands_probability:
                analog.add_bands(img, link, arng)
            if link.bursts_probability > 0.0 and arng.random() < link.bursts_probability:
                analog.add_burst(img, link, arng)
        if fx.interference_probability > 0.0 and self._rng.random() < fx.interference_probability:
            self._add_interference(img, fx.interference_amplitude)
        out = np.empty(img.shape, np.uint8)
        np.clip(img + 0.5, 0.0, 255.0, out=img)
        out[...] = img
        if link.jpeg_quality > 0:
            out = analog.jpeg(out, link.jpeg_quality)
        return out

    def _analog_generator(self) -> np.random.Generator:
        if self._analog_rng is None:
            self._analog_rng = np.random.default_rng([abs(self._seed), ANALOG_STREAM])
        return self._analog_rng

    def _analog_geometry(
        self,
        img: F32,
        link: AnalogLink,
        R_W_C: F64,
        p_W_C: F64,
        motion: CameraMotion | None,
        offset: MarkerOffset | None,
        rng: np.random.Generator | None,
    ) -> F32:
        """Rolling shutter and the later odd field (sim.camera.analog), in one resampling."""
        velocity = (0.0, 0.0)
        if motion is not None and link.needs_motion:
            velocity = self.image_velocity(R_W_C, p_W_C, motion, offset)
        shift = (0.0, 0.0)
        if link.interlace:
            jitter = 0.0
            if link.interlace_jitter_px > 0.0 and rng is not None:
                jitter = link.interlace_jitter_px * float(rng.standard_normal())
            period = link.interlace_field_period_s
            shift = (
                velocity[0] * period + link.interlace_shift_px[0] + jitter,
                velocity[1] * period + link.interlace_shift_px[1],
            )
        if link.rolling_shutter:
            return analog.rolling_shutter(img, velocity, link.rolling_shutter_readout_s, shift)
        return analog.interlace(img, shift)

    def image_velocity(
        self,
        R_W_C: F64,
        p_W_C: F64,
        motion: CameraMotion,
        offset: MarkerOffset | None = None,
    ) -> tuple[float, float]:
        """Pixels per second of the marker centre's image (a point 2 m ahead when the marker
        is not in front) under `motion`, by a central difference over +-1 ms."""
        _, p_W_O = self.marker_pose_W(offset)
        target = p_W_O
        if (R_W_C.T @ (target - p_W_C))[2] <= 0.05:
            target = p_W_C + 2.0 * R_W_C[:, 2]
        v = np.asarray(motion.v_W_mps, dtype=np.float64)
        w = np.asarray(motion.omega_W_radps, dtype=np.float64)
        h = 1e-3
        ends = []
        for dt in (-h, h):
            R_step = _axis_angle(w, float(np.linalg.norm(w)) * dt) @ R_W_C
            X = R_step.T @ (target - (p_W_C + v * dt))
            if X[2] <= 1e-3:
                return (0.0, 0.0)
            ends.append(self.lens.project(X.reshape(1, 3))[0])
        d = (ends[1] - ends[0]) / (2.0 * h)
        return (float(d[0]), float(d[1]))

    def _motion_kernel(
        self,
        R_W_C: F64,
        p_W_C: F64,
        motion: CameraMotion,
        exposure_s: float,
        offset: MarkerOffset | None,
    ) -> F32 | None:
        """A line kernel along the image motion of the marker's centre over the exposure
        (centred: the rendered pose is mid-exposure)."""
        _, p_W_O = self.marker_pose_W(offset)
        target = p_W_O
        if (R_W_C.T @ (target - p_W_C))[2] <= 0.05:
            target = p_W_C + 2.0 * R_W_C[:, 2]  # the marker is not in front: a point ahead
        v = np.asarray(motion.v_W_mps, dtype=np.float64)
        w = np.asarray(motion.omega_W_radps, dtype=np.float64)
        ends = []
        for sign in (-0.5, 0.5):
            dt = sign * exposure_s
            angle = float(np.linalg.norm(w)) * dt
            R_step = _axis_angle(w, angle) @ R_W_C
            p_step = p_W_C + v * dt
            X = R_step.T @ (target - p_step)
            if X[2] <= 1e-3:
                return None
            ends.append(self.lens.project(X.reshape(1, 3))[0])
        d = ends[1] - ends[0]
        length = float(np.hypot(d[0], d[1]))
        if length < 0.5:
            return None
        size = 2 * math.ceil(length / 2.0) + 3
        kernel = np.zeros((size, size), np.float32)
        c = size // 2
        m = max(16, math.ceil(length * 4))
        for s in (np.arange(m) + 0.5) / m - 0.5:
            x, y = c + s * d[0], c + s * d[1]
            ix, iy = math.floor(x), math.floor(y)
            fx_, fy_ = x - ix, y - iy
            kernel[iy, ix] += (1 - fx_) * (1 - fy_)
            kernel[iy, ix + 1] += fx_ * (1 - fy_)
            kernel[iy + 1, ix] += (1 - fx_) * fy_
            kernel[iy + 1, ix + 1] += fx_ * fy_
        return kernel / kernel.sum()

    def _add_glare(
        self, img: F32, fx: Effects, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None
    ) -> None:
        if fx.glare_position_px is not None:
            cu, cv = fx.glare_position_px
        else:
            _, t_C_O = self.marker_in_camera(R_W_C, p_W_C, offset)
            if t_C_O[2] <= 1e-3:
                return
            cu, cv = self.lens.project(t_C_O.reshape(1, 3))[0]
        r = fx.glare_radius_px
        x0, x1 = max(int(cu - 3 * r), 0), min(int(cu + 3 * r) + 1, self.width)
        y0, y1 = max(int(cv - 3 * r), 0), min(int(cv + 3 * r) + 1, self.height)
        if x1 <= x0 or y1 <= y0:
            return
        gx = np.exp(-0.5 * ((np.arange(x0, x1) - cu) / r) ** 2).astype(np.float32)
        gy = np.exp(-0.5 * ((np.arange(y0, y1) - cv) / r) ** 2).astype(np.float32)
        img[y0:y1, x0:x1] += np.float32(fx.glare_amplitude) * np.outer(gy, gx)

    def _add_interference(self, img: F32, amplitude: float) -> None:
        """Analog video-link interference: a few bright/dark horizontal bands with a ripple,
        and a torn (shifted) stretch of rows."""
        rng = self._rng
        cols = np.arange(self.width, dtype=np.float32)
        for _ in range(int(rng.integers(1, 4))):
            row = int(rng.integers(0, self.height))
            rows = int(rng.integers(1, 4))
            ripple = np.sin(cols * float(rng.uniform(0.05, 0.5)) + float(rng.uniform(0, 6.3)))
            level = float(rng.choice([-1.0, 1.0])) * amplitude * float(rng.uniform(0.5, 1.0))
            img[row : row + rows] += np.float32(level) * (0.6 + 0.4 * ripple)
        start = int(rng.integers(0, self.height - 8))
        shift = int(rng.integers(-12, 13))
        img[start : start + 8] = np.roll(img[start : start + 8], shift, axis=1)


def _axis_angle(axis: F64, angle_rad: float) -> F64:
    n = float(np.linalg.norm(axis))
    if n < 1e-12 or angle_rad == 0.0:
        return np.eye(3)
    k = axis / n
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)


# --- marker views for vision tests ----------------------------------------------------------
def corners_in_view(
    lens: LensModel, marker: MarkerSpec, R_C_O: F64, t_C_O: F64
) -> tuple[F64, bool]:
    """The marker's outer corners in pixels (4, 2) for the pose (R_C_O, t_C_O), and whether
    all are in front, in the image and inside the lens model's exact region."""
    pts_C = marker.corners_O() @ np.asarray(R_C_O).T + np.asarray(t_C_O).reshape(1, 3)
    if np.any(pts_C[:, 2] <= 1e-6):
        return np.full((4, 2), np.nan), False
    px = lens.project(pts_C)
    w, h = lens.calibration.image_size
    inside = bool(np.all((px >= 0) & (px <= [w - 1, h - 1])))
    r = np.hypot(pts_C[:, 0] / pts_C[:, 2], pts_C[:, 1] / pts_C[:, 2])
    return px, inside and bool(np.all(r <= lens.exact_radius))


def marker_pose_facing(
    distance_m: float,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    offset_C_m: tuple[float, float] = (0.0, 0.0),
) -> tuple[F64, F64]:
    """(R_C_O, t_C_O) of a marker `distance_m` in front of the camera, facing it, turned by
    `yaw_deg` about its own vertical axis (the tilt of thesis Table 5.3), `pitch_deg` about
    its horizontal axis and `roll_deg` in its plane, shifted by `offset_C_m` (x right, y down)."""
    facing = np.diag([1.0, -1.0, -1.0])  # O's z toward the camera, O's y up
    R_C_O = (
        facing
        @ rot_y(math.radians(yaw_deg))
        @ rot_x(math.radians(pitch_deg))
        @ rot_z(math.radians(roll_deg))
    )
    return R_C_O, np.array([offset_C_m[0], offset_C_m[1], distance_m], dtype=np.float64)


@functools.lru_cache(maxsize=8)
def _cached_renderer(calibration: CameraCalibration, scene: Scene, seed: int) -> Renderer:
    return Renderer(calibration, scene, seed)


def render_marker_view(
    R_C_O: F64,
    t_C_O: F64,
    calibration: CameraCalibration | None = None,
    marker: MarkerSpec | None = None,
    effects: Effects | None = None,
    seed: int = 0,
    occlusion_fraction: float = 0.0,
    scene: Scene | None = None,
    motion: CameraMotion | None = None,
) -> tuple[U8, F64]:
    """A frame showing the marker at pose (R_C_O, t_C_O) in the camera frame (the rest of
    the scene around it), and the true corner pixels (4, 2) in OpenCV order.

    The renderer for (calibration, scene, seed) is cached, so sweeps are cheap; its noise
    generator carries on between calls. `motion` is the camera's (world frame), for motion
    blur and the analog link's rolling shutter and interlacing."""
    calibration = calibration or CameraCalibration.thesis_default()
    if scene is None:
        scene = Scene(marker=marker or MarkerSpec())
    elif marker is not None and marker != scene.marker:
        raise ValueError("marker: given both a scene and a different marker")
    renderer = _cached_renderer(calibration, scene, seed)
    R_C_O = np.asarray(R_C_O, dtype=np.float64)
    t_C_O = np.asarray(t_C_O, dtype=np.float64).reshape(3)
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    p_W_C = p_W_O - R_W_C @ t_C_O
    image = renderer.render(
        R_W_C, p_W_C, effects=effects, motion=motion, occlusion_fraction=occlusion_fraction
    )
    corners, _ = corners_in_view(renderer.lens, scene.marker, R_C_O, t_C_O)
    return image, corners
