"""A ChArUco calibration board seen by the simulated camera: what `cfvision calibrate sim`
collects its views from.

The board (`cv2.aruco.CharucoBoard.generateImage`, the same board `cfvision marker --charuco`
prints) lies on a plane in front of the camera. Each pixel is drawn the way the renderer draws
the marker's stand (`sim.camera.surfaces`): the lens model's ray through the pixel centre
(`lens.ray_grid`) meets the plane through a homography, the board is supersampled n x n per
pixel from the texture level that matches the sample spacing, and the sensor adds optical blur,
Gaussian noise and the 8-bit quantisation. The true chessboard corners are the lens model's
projection of the board's corners (`LensModel.project`), so a calibration from these views can
be checked against the lens that drew them.

Poses (`BoardRenderer.random_pose`) are what a hand holding the board in front of the camera
reaches: the board's centre on the ray through a pixel drawn cell by cell over the frame (so the
views cover it), at a distance in `distance_m` (capped where the marker's cells get too small to
read), facing the camera within `max_tilt_deg`, turned in its plane at random.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.sim.camera.lens import LensModel, plane_pixel_box, ray_grid
from cfvision.sim.camera.surfaces import blend_texture
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.charuco import CharucoSpec

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

# Texels per chessboard square at the finest level, and the number of halving levels.
SQUARE_TEXELS = 96
TEXTURE_LEVELS = 7
# Supersampling of the board: n x n samples per pixel, fewer where the board is large.
SAMPLE_BUDGET = 1_500_000
MAX_SUPERSAMPLE = 4
# Radiance (0..1 of the white level) of the paper, the ink and what is behind the board.
PAPER = 0.86
INK = 0.08
BACKGROUND = 0.4
# The pixel grid cells the board's centre is drawn from in turn (across, down).
POSE_CELLS = (4, 3)
# A view must show at least this many of the board's corners inside the frame.
MIN_CORNERS_IN_FRAME = 6


@dataclass(frozen=True)
class BoardViewSettings:
    """Where the board may be and what the sensor adds."""

    distance_m: tuple[float, float] = (0.3, 1.2)
    max_tilt_deg: float = 45.0
    noise_sigma: float = 2.0  # Gaussian read noise, grey levels
    blur_sigma_px: float = 0.0  # optical blur, Gaussian
    # The far distance is capped where a marker cell would image smaller than this.
    min_cell_px: float = 2.0

    def __post_init__(self) -> None:
        near, far = self.distance_m
        if not (math.isfinite(near) and math.isfinite(far) and 0.05 <= near <= far):
            raise ValueError(f"distance_m: expected 0.05 <= near <= far, got {self.distance_m}")
        if not (0.0 <= self.max_tilt_deg < 80.0):
            raise ValueError(f"max_tilt_deg: expected 0..80, got {self.max_tilt_deg}")
        for key in ("noise_sigma", "blur_sigma_px", "min_cell_px"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{key}: expected a finite value >= 0, got {value}")


def _pyramid(image: F32, levels: int) -> list[F32]:
    out = [image]
    for _ in range(levels - 1):
        h, w = out[-1].shape[:2]
        if h < 4 or w < 4:
            break
        half = cv2.resize(out[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        out.append(np.asarray(half, dtype=np.float32))
    return out


class BoardRenderer:
    """Renders 8-bit gray views of the ChArUco board `spec` through `calibration`'s lens."""

    def __init__(
        self,
        calibration: CameraCalibration,
        spec: CharucoSpec,
        settings: BoardViewSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.calibration = calibration
        self.spec = spec
        self.settings = settings or BoardViewSettings()
        self.lens = LensModel(calibration)
        self.width, self.height = calibration.image_size
        rx, ry = ray_grid(calibration, 1)
        self._rays = np.ascontiguousarray(np.dstack([rx, ry]))
        self._rng = np.random.default_rng(seed)
        self._cells: list[tuple[int, int]] = []
        board = spec.board()
        self.corners_B = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
        self.square_m = spec.square_mm / 1000.0
        self._texel_m = self.square_m / SQUARE_TEXELS
        # half a square of paper around the squares, as the printed sheet has
        self._margin = SQUARE_TEXELS // 2
        w_px, h_px = spec.cols * SQUARE_TEXELS, spec.rows * SQUARE_TEXELS
        image = board.generateImage((w_px, h_px), marginSize=0, borderBits=1)
        paper = np.full((h_px + 2 * self._margin, w_px + 2 * self._margin), 1.0, np.float32)
        paper[self._margin : self._margin + h_px, self._margin : self._margin + w_px] = (
            image.astype(np.float32) / 255.0
        )
        gray = INK + (PAPER - INK) * paper
        # premultiplied (gray, alpha): outside the paper the texture reads (0, 0)
        self._levels = _pyramid(np.dstack([gray, np.ones_like(gray)]), TEXTURE_LEVELS)
        self._far_m = self._legible_distance_m()

    # --- geometry ------------------------------------------------------------------------
    def _legible_distance_m(self) -> float:
        """The far end of the distance range, capped where a marker cell images smaller
        than `min_cell_px` on the optical axis."""
        cells = self.spec.board().getDictionary().markerSize + 2
        cell_m = self.spec.marker_mm / 1000.0 / cells
        f = min(self.calibration.fx, self.calibration.fy)
        near, far = self.settings.distance_m
        if self.settings.min_cell_px <= 0.0:
            return far
        return max(near, min(far, f * cell_m / self.settings.min_cell_px))

    @property
    def distance_range_m(self) -> tuple[float, float]:
        return (self.settings.distance_m[0], self._far_m)

    def true_corners(self, R_C_B: F64, t_C_B: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
        """The board's chessboard corners in pixels (N, 2), in OpenCV's corner-id order, and
        which are in front of the camera and inside the frame."""
        pts = self.corners_B @ np.asarray(R_C_B).T + np.asarray(t_C_B).reshape(1, 3)
        front = pts[:, 2] > 1e-6
        px = np.full((len(pts), 2), np.nan)
        if np.any(front):
            px[front] = self.lens.project(pts[front])
        inside = front & (px[:, 0] >= 0) & (px[:, 0] <= self.width - 1)
        inside &= (px[:, 1] >= 0) & (px[:, 1] <= self.height - 1)
        return px, inside

    def _next_cell(self) -> tuple[int, int]:
        if not self._cells:
            nx, ny = POSE_CELLS
            order = self._rng.permutation(nx * ny)
            self._cells = [(int(k % nx), int(k // nx)) for k in order]
        return self._cells.pop()

    def random_pose(self) -> tuple[F64, F64]:
        """(R_C_B, t_C_B): the board frame (origin at its first square's outer corner, x
        across, y down, z into the board) in the camera frame, for a view that shows at least
        `MIN_CORNERS_IN_FRAME` corners."""
        rng = self._rng
        near, far = self.distance_range_m
        centre_B = np.array(
            [self.spec.cols * self.square_m / 2, self.spec.rows * self.square_m / 2, 0]
        )
        for _ in range(1000):
            i, j = self._next_cell()
            nx, ny = POSE_CELLS
            u = (i + rng.uniform()) * self.width / nx
            v = (j + rng.uniform()) * self.height / ny
            x, y = self.lens.rays(np.array([u]), np.array([v]))
            z0 = np.array([float(x[0]), float(y[0]), 1.0])
            z0 /= np.linalg.norm(z0)
            x0 = np.array([1.0, 0.0, 0.0]) - z0[0] * z0
            x0 /= np.linalg.norm(x0)
            y0 = np.cross(z0, x0)
            facing = np.column_stack([x0, y0, z0])  # the board square to the line of sight
            phi = rng.uniform(0.0, 2.0 * math.pi)
            tilt = math.radians(self.settings.max_tilt_deg) * math.sqrt(rng.uniform())
            axis = math.cos(phi) * x0 + math.sin(phi) * y0
            R_tilt, _ = cv2.Rodrigues(axis * tilt)
            roll = rng.uniform(-math.pi, math.pi)
            R_roll, _ = cv2.Rodrigues(np.array([0.0, 0.0, roll]))
            R = R_tilt @ facing @ R_roll
            d = rng.uniform(near, far)
            t = z0 * d - R @ centre_B
            _, inside = self.true_corners(R, t)
            if int(inside.sum()) >= MIN_CORNERS_IN_FRAME:
                return R, t
        raise ValueError("board: no pose shows enough of it; a larger board or a wider range")

    # --- drawing -------------------------------------------------------------------------
    def _box(self, R: F64, t: F64) -> tuple[int, int, int, int] | None:
        m = self._margin * self._texel_m
        rect = (-m, self.spec.cols * self.square_m + m, -m, self.spec.rows * self.square_m + m)
        return plane_pixel_box(self.lens, R, t, rect, (self.width, self.height), samples=33)

    def radiance(self, R_C_B: F64, t_C_B: F64) -> F32:
        """The view's radiance (0..1 of the white level), no sensor effects."""
        R = np.asarray(R_C_B, dtype=np.float64)
        t = np.asarray(t_C_B, dtype=np.float64).reshape(3)
        image = np.full((self.height, self.width), BACKGROUND, np.float32)
        if (R.T @ -t)[2] >= 0.0:
            return image  # the camera is behind the board: its back is plain
        box = self._box(R, t)
        if box is None:
            return image
        x0, y0, x1, y1 = box
        M = np.column_stack([R[:, 0], R[:, 1], t])
        if abs(np.linalg.det(M)) < 1e-12:
            return image
        M_inv = np.linalg.inv(M)
        rays = self._rays[y0:y1, x0:x1]
        area = (x1 - x0) * (y1 - y0)
        n = int(np.clip(math.isqrt(SAMPLE_BUDGET // max(area, 1)), 1, MAX_SUPERSAMPLE))
        level = self._level(M_inv, t, n)
        scale = 1.0 / (1 << level)
        m = self._margin
        T = np.array(
            [
                [scale / self._texel_m, 0.0, m * scale - 0.5],
                [0.0, scale / self._texel_m, m * scale - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        H = T @ M_inv
        w = H[2, 0] * rays[..., 0] + H[2, 1] * rays[..., 1] + H[2, 2]
        uv = cv2.perspectiveTransform(rays, H)
        uv[w <= 0.0] = -1.0e4  # rays that meet the plane behind the camera miss it
        blend_texture(image, self._levels[level], uv, (x0, y0, x1, y1), n)
        return image

    def _level(self, M_inv: F64, t: F64, n: int) -> int:
        """The texture level whose texels match the sample spacing at the board's centre."""
        c = self.lens.project(t.reshape(1, 3) + 0.0)[0]
        i = int(np.clip(round(c[1]), 1, self.height - 2))
        j = int(np.clip(round(c[0]), 1, self.width - 2))
        pts = self._rays[[i, i, i - 1, i + 1], [j - 1, j + 1, j, j]].astype(np.float64)
        q = np.column_stack([pts, np.ones(4)]) @ M_inv.T
        if np.any(q[:, 2] <= 0.0):
            return 0
        uv = q[:, :2] / q[:, 2:3] / self._texel_m
        footprint = max(float(np.hypot(*(uv[1] - uv[0]))), float(np.hypot(*(uv[3] - uv[2])))) / 2
        level = math.floor(math.log2(max(footprint / n, 1e-6)) + 0.5)
        return int(np.clip(level, 0, len(self._levels) - 1))

    def render(self, R_C_B: F64, t_C_B: F64) -> U8:
        """One 8-bit gray view: the radiance, blurred, with noise, quantised."""
        img = self.radiance(R_C_B, t_C_B) * np.float32(255.0)
        if self.settings.blur_sigma_px > 0.0:
            img = np.asarray(
                cv2.GaussianBlur(img, (0, 0), self.settings.blur_sigma_px), dtype=np.float32
            )
        if self.settings.noise_sigma > 0.0:
            noise = self._rng.standard_normal(img.shape, dtype=np.float32)
            img += np.float32(self.settings.noise_sigma) * noise
        return np.asarray(np.clip(np.rint(img), 0, 255), dtype=np.uint8)

    def views(self) -> Iterator[tuple[U8, F64, F64]]:
        """Endless views at random poses: (image, R_C_B, t_C_B)."""
        while True:
            R, t = self.random_pose()
            yield self.render(R, t), R, t
