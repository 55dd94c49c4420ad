"""The renderer's per-pixel kernels in numpy and OpenCV (the twin of crates/cfcore/src/render.rs;
`cfvision.sim.camera.surfaces` says what they draw).

- `trace_room`: the room box traced on a coarse grid of rays (each ray leaves the box through
  one face, whose texture in the atlas is read at the hit point) and scaled up linearly;
- `blend_plane`: a plane's premultiplied texture composited over a pixel box through the
  homography from rays to texture coordinates, supersampled n x n.

The textures (atlas, plane texture) are the renderer's own, built once: their values are not
checked here (a non-finite texel gives a non-finite pixel); everything else is, as in Rust.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.core.twin.checks import (
    MAX_IMAGE_SIDE,
    f64_array,
    finite,
    integer,
    real_list,
)
from cfvision.core.twin.geometry import check_rotation

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

MISS = -1.0e4
MAX_SUPERSAMPLE = 8
# Same limit as crates/cfcore/src/py/render.rs: a 256 MB float32 frame.
MAX_FRAME_PIXELS = 1 << 26


F32_MAX = float(np.finfo(np.float32).max)
INSIDE_M = 1e-3  # how far inside the room's walls a camera outside it is put (m)


def _f32(name: str, obj: object, channels: int | None) -> F32:
    want = "(H, W)" if channels is None else f"(H, W, {channels})"
    if not isinstance(obj, np.ndarray):
        raise TypeError(f"{name}: expected a float32 numpy array {want}")
    if obj.dtype != np.float32:
        raise TypeError(f"{name}: expected dtype float32, got {obj.dtype.str}")
    shape = list(obj.shape)
    ok = len(shape) == 2 if channels is None else len(shape) == 3 and shape[2] == channels
    if not ok or shape[0] == 0 or shape[1] == 0:
        raise ValueError(f"{name}: expected shape {want}, got {shape}")
    if shape[0] > MAX_IMAGE_SIDE or shape[1] > MAX_IMAGE_SIDE:
        raise ValueError(f"{name}: a side of {shape} is above the limit of {MAX_IMAGE_SIDE}")
    if not obj.flags.c_contiguous:
        raise ValueError(f"{name}: must be C-contiguous (use numpy.ascontiguousarray)")
    return obj


def _finite_list(name: str, value: object, n: int) -> list[float]:
    out = real_list(name, value, n)
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise ValueError(f"{name}[{i}]: must be finite, got {v}")
    return out


def _whole(name: str, v: float, lo: int) -> int:
    if not math.isfinite(v) or v != math.floor(v) or not lo <= v <= MAX_IMAGE_SIDE:
        raise ValueError(
            f"{name}: expected a whole number of pixels in {lo}..={MAX_IMAGE_SIDE}, got {v}"
        )
    return int(v)


def trace_room(
    rays: F32,
    R_W_C: F64,
    p_W_C: F64,
    atlas: F32,
    room: Any,
    face_rows: Any,
    out_size: Any,
) -> F32:
    """The room's radiance at every pixel of an image of `out_size` (width, height), from the
    camera at `p_W_C` (inside the room) turned by `R_W_C`: traced on the grid of `rays` ((h, w,
    2) normalised rays) and scaled up linearly. `room`: (back_x, front_x, half_width, height,
    wall texel, floor texel) in metres; `face_rows`: the atlas rows where the back, front,
    left, right, floor and ceiling textures start."""
    rays = _f32("rays", rays, 2)
    atlas = _f32("atlas", atlas, None)
    R = f64_array("R_W_C", R_W_C, (3, 3))
    p = f64_array("p_W_C", p_W_C, (3,))
    back_x, front_x, half_w, height, wall_m, floor_m = _finite_list("room", room, 6)
    if not (back_x < front_x and half_w > 0.0 and height > 0.0):
        raise ValueError("room: expected back_x < front_x and a positive half width and height")
    if not (wall_m > 0.0 and floor_m > 0.0):
        raise ValueError("room: texel sizes must be positive")
    row_back, row_front, row_left, row_right, row_floor, row_ceiling = _finite_list(
        "face_rows", face_rows, 6
    )
    size = real_list("out_size", out_size, 2)
    width, height_px = (_whole(f"out_size[{i}]", v, 1) for i, v in enumerate(size))
    if width * height_px > MAX_FRAME_PIXELS:
        raise ValueError(
            f"out_size: {width} x {height_px} is above the limit of {MAX_FRAME_PIXELS} pixels"
        )
    check_rotation("R_W_C", R)
    if not bool(np.all(np.isfinite(rays))):
        raise ValueError("rays: not finite")
    # float32 as the core computes it, without its warnings: a ray parallel to a face (a
    # component 0, or subnormal in float32) never leaves by it, and a pose far outside the
    # room (not checked, as in the core) gives what float32 gives
    with np.errstate(all="ignore"):
        x, y = rays[..., 0], rays[..., 1]
        dx = (R[0, 0] * x + R[0, 1] * y + R[0, 2]).astype(np.float32)
        dy = (R[1, 0] * x + R[1, 1] * y + R[1, 2]).astype(np.float32)
        dz = (R[2, 0] * x + R[2, 1] * y + R[2, 2]).astype(np.float32)

        # a camera that left the room (a vehicle flown away) sees it from the nearest point
        # inside, a millimetre off the walls (from on a wall a ray would leave it at once)
        def inside(v: float, lo: float, hi: float) -> float:
            return min(max(v, lo + INSIDE_M), max(hi - INSIDE_M, lo + INSIDE_M))

        px = inside(float(p[0]), back_x, front_x)
        py = inside(float(p[1]), -half_w, half_w)
        pz = inside(float(p[2]), 0.0, height)
        tx = np.where(dx < 0, (back_x - px) / dx, (front_x - px) / dx)
        ty = np.where(dy < 0, (-half_w - py) / dy, (half_w - py) / dy)
        tz = np.where(dz < 0, -pz / dz, (height - pz) / dz)
        tx = np.where(np.isfinite(tx) & (tx > 0), tx, np.inf)
        ty = np.where(np.isfinite(ty) & (ty > 0), ty, np.inf)
        tz = np.where(np.isfinite(tz) & (tz > 0), tz, np.inf)
        t = np.minimum(np.minimum(tx, ty), tz)
        hx, hy, hz = px + t * dx, py + t * dy, pz + t * dz
        hit_x = t == tx
        hit_y = ~hit_x & (t == ty)
        hit_z = ~hit_x & ~hit_y
        # atlas coordinates (u: column, v: row), texel centres at integers
        u_wall_x = (hy + half_w) / wall_m - 0.5
        v_wall = (height - hz) / wall_m - 0.5
        u_wall_y = (hx - back_x) / wall_m - 0.5
        u_floor = (hy + half_w) / floor_m - 0.5
        v_floor = (hx - back_x) / floor_m - 0.5
        u = np.select([hit_x, hit_y, hit_z & (dz < 0)], [u_wall_x, u_wall_y, u_floor], default=1.5)
        v = np.select(
            [hit_x & (dx < 0), hit_x, hit_y & (dy > 0), hit_y, hit_z & (dz < 0)],
            [
                v_wall + row_back,
                v_wall + row_front,
                v_wall + row_left,
                v_wall + row_right,
                v_floor + row_floor,
            ],
            default=row_ceiling + 1.5,
        )
    coarse = cv2.remap(
        atlas, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )  # fmt: skip
    if coarse.shape != (height_px, width):
        coarse = cv2.resize(coarse, (width, height_px), interpolation=cv2.INTER_LINEAR)
    return np.asarray(coarse, dtype=np.float32)


def blend_plane(
    image: F32,
    rays: F32,
    box_px: Any,
    homography: F64,
    texture: F32,
    supersample: int,
    v_max: float | None = None,
) -> None:
    """Composites the premultiplied (radiance * coverage, coverage) `texture` of a plane into
    `image` (in place) over the pixel box (x0, y0, x1, y1): each pixel's texture coordinates
    are `homography` of its ray (`rays`: one (x, y) per pixel of the image), 0 where the ray
    meets the plane behind the camera or beyond texture row `v_max`; they are scaled up
    `supersample` times linearly, the samples read and averaged back over each pixel."""
    image = _f32("image", image, None)
    rays = _f32("rays", rays, 2)
    if rays.shape[:2] != image.shape:
        h, w = image.shape
        raise ValueError(
            f"rays: expected one ray per pixel of the {w} x {h} image, "
            f"got {rays.shape[1]} x {rays.shape[0]}"
        )
    texture = _f32("texture", texture, 2)
    box = real_list("box_px", box_px, 4)
    x0, y0, x1, y1 = (_whole(f"box_px[{i}]", v, 0) for i, v in enumerate(box))
    H = f64_array("homography", homography, (3, 3))
    n = integer("supersample", supersample, 1, MAX_SUPERSAMPLE)
    vm = None if v_max is None else finite("v_max", v_max)
    h, w = image.shape
    if x0 >= x1 or y0 >= y1 or x1 > w or y1 > h:
        raise ValueError(
            f"box_px: ({x0}, {y0}, {x1}, {y1}) is empty or not inside the {w} x {h} image"
        )
    r = rays[y0:y1, x0:x1]
    if not bool(np.all(np.isfinite(r))):
        raise ValueError("rays: not finite in the box")
    # Where the plane's horizon crosses the box, rays beyond it meet the plane behind the
    # camera (w <= 0): they must miss. Elsewhere OpenCV's own transform is exact.
    # A homography near the float64 range overflows here to inf (not a miss, as in the core).
    with np.errstate(over="ignore", invalid="ignore"):
        wz = H[2, 0] * r[..., 0] + H[2, 1] * r[..., 1] + H[2, 2]
    uv = cv2.perspectiveTransform(np.ascontiguousarray(r), H)
    miss = wz <= 0.0
    if vm is not None:  # beyond float32's range: no row is past it
        miss |= uv[..., 1] > np.float32(min(max(vm, -F32_MAX), F32_MAX))
    if np.any(miss):
        uv[miss] = MISS
    if n > 1:
        uv = cv2.resize(uv, ((x1 - x0) * n, (y1 - y0) * n), interpolation=cv2.INTER_LINEAR)
    samples = cv2.remap(
        texture, uv, None, cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0, 0.0, 0.0, 0.0),
    )  # fmt: skip
    if n > 1:
        samples = cv2.resize(samples, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    region = image[y0:y1, x0:x1]
    region *= 1.0 - samples[..., 1]
    region += samples[..., 0]


MAX_SAG_STEPS = 64


def bowed_plane_uv(
    rays: F32,
    box_px: Any,
    R_O_C: F64,
    p_O_C: F64,
    sag_m: float,
    half_width_m: float,
    steps: int,
    homography: F64,
) -> F32:
    """Texture coordinates (h, w, 2) float32 where the rays of the pixel box (x0, y0, x1, y1)
    meet a bowed sheet: O's plane bowed by the parabola `sag_m` (1 - (X / half_width_m)^2)
    out of its face (`Scene.sag_O`), seen from the camera at `p_O_C` turned by `R_O_C`. From
    the plane's hit the point moves along its ray to the bow's height, `steps` times (each
    gains the bow's slope over the ray's incidence); `homography` maps O's (X, Y, 1) to the
    texture."""
    rays = _f32("rays", rays, 2)
    box = real_list("box_px", box_px, 4)
    x0, y0, x1, y1 = (_whole(f"box_px[{i}]", v, 0) for i, v in enumerate(box))
    h_img, w_img = rays.shape[:2]
    if x0 >= x1 or y0 >= y1 or x1 > w_img or y1 > h_img:
        raise ValueError(
            f"box_px: ({x0}, {y0}, {x1}, {y1}) is empty or not inside the {w_img} x {h_img} image"
        )
    R_O_C = f64_array("R_O_C", R_O_C, (3, 3))
    p = f64_array("p_O_C", p_O_C, (3,))
    sag = finite("sag_m", sag_m)
    b = finite("half_width_m", half_width_m)
    if not b > 0.0:
        raise ValueError(f"half_width_m: must be positive, got {b}")
    n_steps = integer("steps", steps, 0, MAX_SAG_STEPS)
    H = f64_array("homography", homography, (3, 3))
    r = rays[y0:y1, x0:x1]
    x = r[..., 0].astype(np.float64)
    y = r[..., 1].astype(np.float64)
    dX = R_O_C[0, 0] * x + R_O_C[0, 1] * y + R_O_C[0, 2]
    dY = R_O_C[1, 0] * x + R_O_C[1, 1] * y + R_O_C[1, 2]
    dZ = R_O_C[2, 0] * x + R_O_C[2, 1] * y + R_O_C[2, 2]
    dZ = np.where(np.abs(dZ) > 1e-12, dZ, 1e-12)
    with np.errstate(all="ignore"):  # a ray along the plane: inf or NaN, a miss either way
        Z = np.zeros_like(x)
        for _ in range(n_steps):
            t = (Z - p[2]) / dZ
            Z = sag * (1.0 - ((p[0] + t * dX) / b) ** 2)
        t = (Z - p[2]) / dZ
        X, Y = p[0] + t * dX, p[1] + t * dY
        q = H[:, 0:1, None] * X + H[:, 1:2, None] * Y + H[:, 2:3, None]
        uv = np.stack([q[0] / q[2], q[1] / q[2]], axis=-1)
        # beyond float32's range: inf, which reads nothing, as a miss does
        return np.ascontiguousarray(uv, dtype=np.float32)


def quantize_frame(
    radiance: F32,
    gain: float,
    noise: F32 | None = None,
    noise_sigma: float | None = 0.0,
) -> npt.NDArray[np.uint8]:
    """The 8-bit frame of `radiance` (H, W) float32: radiance * gain + noise_sigma * noise
    (one standard normal draw per pixel, float32 (H, W), or none) + 0.5, clamped to 0..255
    and truncated, all in float32."""
    radiance = _f32("radiance", radiance, None)
    gain_f = finite("gain", gain)
    sigma_f = 0.0 if noise_sigma is None else finite("noise_sigma", noise_sigma)
    if noise is not None:
        noise = _f32("noise", noise, None)
        if noise.shape != radiance.shape:
            raise ValueError(f"noise: expected shape {radiance.shape}, got {noise.shape}")
    # float32 throughout, as the core: a huge gain saturates (inf), clamped below
    with np.errstate(over="ignore", invalid="ignore"):
        img = radiance * np.float32(gain_f)
        if noise is not None:
            img += np.float32(sigma_f) * noise
        np.clip(img + np.float32(0.5), 0.0, 255.0, out=img)
    img[np.isnan(img)] = 0.0
    return img.astype(np.uint8)
