"""Twin of refine/image.rs: the borrowed image and its bilinear samples."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


class _Image:
    """Bilinear sampling of a borrowed uint8 image (pixel centres at integer coordinates)."""

    def __init__(self, image: npt.NDArray[np.uint8]) -> None:
        self.data = image
        self.h, self.w = image.shape

    def bilinear(self, x: F64, y: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
        valid = (x >= 0.0) & (y >= 0.0) & (x <= self.w - 1) & (y <= self.h - 1)
        xs = np.where(valid, x, 0.0)
        ys = np.where(valid, y, 0.0)
        x0f = np.floor(xs)
        y0f = np.floor(ys)
        fx = xs - x0f
        fy = ys - y0f
        x0 = x0f.astype(np.intp)
        y0 = y0f.astype(np.intp)
        x1 = np.minimum(x0 + 1, self.w - 1)
        y1 = np.minimum(y0 + 1, self.h - 1)
        d = self.data
        a = d[y0, x0].astype(np.float64)
        b = d[y0, x1].astype(np.float64)
        c = d[y1, x0].astype(np.float64)
        e = d[y1, x1].astype(np.float64)
        top = a + fx * (b - a)
        bottom = c + fx * (e - c)
        return top + fy * (bottom - top), valid


def _check_image(image: object) -> npt.NDArray[np.uint8]:
    if not isinstance(image, np.ndarray):
        raise TypeError("image: expected a 2-D uint8 numpy array (H, W)")
    if image.dtype != np.uint8:
        raise TypeError(f"image: expected dtype uint8, got {image.dtype.str}")
    if image.ndim != 2:
        raise ValueError(f"image: expected a 2-D (H, W) grey image, got shape {list(image.shape)}")
    if not image.flags.c_contiguous:
        raise ValueError("image: must be C-contiguous (use numpy.ascontiguousarray)")
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise ValueError(
            f"image: must be at least 2x2 pixels, got {image.shape[0]}x{image.shape[1]}"
        )
    return image
