"""What the optics, the sensor and the video link add to the rendered radiance: motion blur,
defocus blur, the analog link's geometric artefacts (rolling shutter, interlacing), exposure,
glare, shot and read noise, contrast, the analog link's bleed, bands and bursts, interference
lines, the 8-bit quantisation and the receiver's JPEG, in that order.

`Effects` says which and how strong (all off by default); `ImageEffects` applies them to one
renderer's frames and holds the generators they draw from: the sensor noise and the
interference from the renderer's seed, the analog artefacts (`sim.camera.analog`) from a
stream of their own. The motion-dependent effects move the image by the image motion of one
point, the marker's centre (a point ahead when the marker is not in front).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.core import load_backend
from cfvision.sim.camera import analog
from cfvision.sim.camera.analog import NO_ANALOG, AnalogLink
from cfvision.sim.camera.lens import LensModel

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

# Second word of the analog artefacts' generator seed (any constant apart from the noise's).
ANALOG_STREAM = 0xA7A1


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


class ImageEffects:
    """Applies `Effects` to the radiance of frames `lens.calibration.image_size` wide and high;
    the noise and interference draw from one generator seeded with `seed`, in frame order."""

    def __init__(self, lens: LensModel, seed: int, backend: str = "rust") -> None:
        self.lens = lens
        self._core = load_backend(backend)
        self.width, self.height = lens.calibration.image_size
        self._rng = np.random.default_rng(seed)
        self._noise: F32 | None = None
        self._seed = seed
        # The analog artefacts draw from their own stream, so turning one on leaves the
        # sensor noise of every frame as it was.
        self._analog_rng: np.random.Generator | None = None

    def _noise_field(self) -> F32:
        n = self.width * self.height
        if self._noise is None:
            self._noise = self._rng.standard_normal(2 * n, dtype=np.float32)
        start = int(self._rng.integers(0, n))
        return self._noise[start : start + n].reshape(self.height, self.width)

    def apply(
        self,
        radiance: F32,
        fx: Effects,
        R_W_C: F64,
        p_W_C: F64,
        p_W_O: F64,
        motion: CameraMotion | None,
    ) -> U8:
        """The 8-bit frame of `radiance` under `fx`, seen from the camera pose (R_W_C, p_W_C)
        moving by `motion`, with the marker's centre at `p_W_O` (where the motion is taken
        and the glare sits)."""
        img = radiance
        if motion is not None and fx.exposure_time_s > 0.0:
            kernel = motion_kernel(self.lens, R_W_C, p_W_C, p_W_O, motion, fx.exposure_time_s)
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
            img = self._analog_geometry(img, link, R_W_C, p_W_C, p_W_O, motion, arng)
        if _gain_and_noise_only(fx):
            # The rest is the gain, the read noise and the 8-bit rounding: one pass in the core.
            noise = self._noise_field() if fx.noise_sigma > 0.0 else None
            return self._core.quantize_frame(
                np.ascontiguousarray(img, dtype=np.float32), 255.0 * fx.exposure, noise,
                fx.noise_sigma,
            )  # fmt: skip
        img = img * np.float32(255.0 * fx.exposure)
        if fx.glare_amplitude > 0.0:
            self._add_glare(img, fx, R_W_C, p_W_C, p_W_O)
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
        p_W_O: F64,
        motion: CameraMotion | None,
        rng: np.random.Generator | None,
    ) -> F32:
        """Rolling shutter and the later odd field (sim.camera.analog), in one resampling."""
        velocity = (0.0, 0.0)
        if motion is not None and link.needs_motion:
            velocity = image_velocity(self.lens, R_W_C, p_W_C, p_W_O, motion)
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

    def _add_glare(self, img: F32, fx: Effects, R_W_C: F64, p_W_C: F64, p_W_O: F64) -> None:
        if fx.glare_position_px is not None:
            cu, cv = fx.glare_position_px
        else:
            # the marker's centre in the camera frame, as Renderer.marker_in_camera has it
            R_C_W = np.asarray(R_W_C, dtype=np.float64).T
            t_C_O = R_C_W @ (p_W_O - np.asarray(p_W_C, dtype=np.float64))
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


def _gain_and_noise_only(fx: Effects) -> bool:
    """Whether after the blurs `fx` only scales, adds read noise and rounds."""
    return (
        fx.glare_amplitude == 0.0
        and fx.shot_noise == 0.0
        and fx.contrast == 1.0
        and fx.brightness == 0.0
        and not fx.analog.active
        and fx.interference_probability == 0.0
    )


def image_velocity(
    lens: LensModel, R_W_C: F64, p_W_C: F64, p_W_O: F64, motion: CameraMotion
) -> tuple[float, float]:
    """Pixels per second of the marker centre's image (a point 2 m ahead when the marker
    is not in front) under `motion`, by a central difference over +-1 ms."""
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
        ends.append(lens.project(X.reshape(1, 3))[0])
    d = (ends[1] - ends[0]) / (2.0 * h)
    return (float(d[0]), float(d[1]))


def motion_kernel(
    lens: LensModel,
    R_W_C: F64,
    p_W_C: F64,
    p_W_O: F64,
    motion: CameraMotion,
    exposure_s: float,
) -> F32 | None:
    """A line kernel along the image motion of the marker's centre over the exposure
    (centred: the rendered pose is mid-exposure)."""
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
        ends.append(lens.project(X.reshape(1, 3))[0])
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


def _axis_angle(axis: F64, angle_rad: float) -> F64:
    n = float(np.linalg.norm(axis))
    if n < 1e-12 or angle_rad == 0.0:
        return np.eye(3)
    k = axis / n
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)
