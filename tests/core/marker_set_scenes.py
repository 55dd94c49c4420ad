"""Synthetic scenes for the multi-marker pose tests: a map of markers placed in the target's
frame T and camera poses that see them, projected through a lens with pixel noise."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cfvision.core import load_backend

PY = load_backend("python")

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.1, 0.05, 0.001, -0.001, 0.0])
WIDTH, HEIGHT = 640, 480


@dataclass(frozen=True)
class MarkerSetMap:
    """Placements in T: ids (N,), half lengths (N,), R_T_O (N, 3, 3), t_T_O (N, 3)."""

    ids: list[int]
    half_lengths: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray

    def corners_T(self, i: int) -> np.ndarray:
        h = self.half_lengths[i]
        obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return obj @ self.rotations[i].T + self.translations[i]

    def subset(self, keep: list[int]) -> MarkerSetMap:
        return MarkerSetMap(
            [self.ids[i] for i in keep],
            self.half_lengths[keep],
            self.rotations[keep],
            self.translations[keep],
        )


def rotation(rvec: np.ndarray | list[float]) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return np.asarray(R, dtype=np.float64)


def three_marker_map() -> MarkerSetMap:
    """The target (id 7, 20 cm) at the origin; id 8 (15 cm) to its right on the same wall;
    id 9 (20 cm) left and below, turned 30 deg about the vertical."""
    return MarkerSetMap(
        [7, 8, 9],
        np.array([0.1, 0.075, 0.1]),
        np.stack([np.eye(3), np.eye(3), rotation([0.0, 0.5, 0.0])]),
        np.array([[0.0, 0.0, 0.0], [0.45, 0.05, 0.0], [-0.4, -0.25, 0.05]]),
    )


def random_map(rng: np.random.Generator, n: int) -> MarkerSetMap:
    """The target at the origin and n - 1 markers around it, tilted up to ~25 deg."""
    rots = [np.eye(3)]
    ts = [np.zeros(3)]
    for _ in range(n - 1):
        rots.append(rotation(rng.uniform(-0.45, 0.45, 3)))
        ts.append(
            np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.1)])
        )
    return MarkerSetMap(
        list(range(10, 10 + n)),
        np.concatenate([[0.1], rng.uniform(0.05, 0.1, n - 1)]),
        np.stack(rots),
        np.stack(ts),
    )


def look_at(
    camera_T: np.ndarray, point_T: np.ndarray, roll_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """(R_C_T, t_C_T) of a camera at camera_T looking at point_T, image y down along -y_T."""
    z = point_T - camera_T
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0])
    y = -(up - up.dot(z) * z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    R_T_C = np.stack([x, y, z], axis=1) @ rotation([0.0, 0.0, roll_rad])
    R_C_T = R_T_C.T
    return R_C_T, -R_C_T @ camera_T


def random_camera(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A camera 1 to 2.5 m in front of the wall, off to a side, looking near the target."""
    c = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 2.5)])
    p = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.0])
    return look_at(c, p, rng.uniform(-0.2, 0.2))


def project(m: MarkerSetMap, R_C_T: np.ndarray, t_C_T: np.ndarray, i: int) -> np.ndarray | None:
    """Marker i's distorted corner pixels, or None when not wholly in the image."""
    p = m.corners_T(i) @ R_C_T.T + t_C_T
    if np.any(p[:, 2] <= 0.1):
        return None
    norm = np.ascontiguousarray(p[:, :2] / p[:, 2:3])
    if np.max(np.hypot(norm[:, 0], norm[:, 1])) > 0.7:
        return None
    px = PY.distort_points(norm, K, DIST)
    inside = (px[:, 0] > 0) & (px[:, 0] < WIDTH) & (px[:, 1] > 0) & (px[:, 1] < HEIGHT)
    return px if bool(np.all(inside)) else None


def observe(
    m: MarkerSetMap, R_C_T: np.ndarray, t_C_T: np.ndarray, rng: np.random.Generator, sigma_px: float
) -> tuple[list[int], np.ndarray]:
    """The ids in view and their noisy corners (N, 4, 2)."""
    ids, quads = [], []
    for i, marker_id in enumerate(m.ids):
        px = project(m, R_C_T, t_C_T, i)
        if px is not None:
            ids.append(marker_id)
            quads.append(px + rng.normal(0.0, sigma_px, px.shape))
    return ids, np.array(quads, dtype=np.float64).reshape(-1, 4, 2)


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
