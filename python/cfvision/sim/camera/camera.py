"""The simulated on-board camera: frames at the frame rate from the vehicle's true pose at the
exposure, delivered one video-link latency later, with the camera faults of the schedule.

Three ways to drive it:

- `capture_times_s(t0, t1)` + `capture(t)`: what the lockstep runner (`sim.drivers.lockstep`) calls;
  the world stands at `t` when `capture(t)` renders.
- `frame_at(t)`: pull; renders every exposure up to `t` that is not rendered yet and returns
  the newest frame delivered by `t` (for a runner stepping simulated time itself).
- `start(callback)`: a thread that renders at the exposure times of a real-time clock and
  calls `callback(image, t_capture_s)` when each frame arrives, `latency_s` later.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.camera.slot import Frame
from cfvision.config_fields import check_ranged, documented, ranged
from cfvision.frames import CameraMount, camera_in_world
from cfvision.sim.camera.analog import NO_ANALOG, AnalogLink
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.miscalibration import NO_CALIBRATION_ERROR, CalibrationUncertainty
from cfvision.sim.camera.render import Renderer
from cfvision.sim.camera.scene import Scene
from cfvision.sim.faults import FaultSchedule
from cfvision.sim.stand import StandOffset, fault_offset
from cfvision.vision.calibration import BUILTIN_CALIBRATIONS, CameraCalibration

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# (R_W_B, p_W_B, v_W_B, yaw_rate_radps) of the vehicle at a simulated time.
PoseSource = Callable[[float], tuple[F64, F64, F64, float]]
# The vehicle's angular velocity in W (roll, pitch and yaw rates together) at a simulated time.
RatesSource = Callable[[float], F64]
# t -> where the marker stand is (the world's `stand_offset`)
StandSource = Callable[[float], StandOffset]

BLACKOUT_MODES = ("black", "snow", "none")
# What a frame's capture time is, as the mission gets it: the exposure's true time, or what a
# receiver can know (arrival less the latency the mission assumes).
FRAME_TIMESTAMPS = ("exposure", "receiver")
CORRUPT_KINDS = ("garbage", "wrong_size", "partial")
# Exposure times are k / rate: compare them with a little slack so 0.1 * 3 counts as 0.3.
TIME_EPS_S = 1e-9
_EFFECT_KEYS = tuple(
    f.name for f in fields(Effects) if f.name not in ("glare_position_px", "analog")
)
_RANGED_KEYS = ("mount_yaw_deg", "mount_roll_deg")


@dataclass(frozen=True)
class SimCameraConfig:
    """The simulated camera of a scenario (`[camera]` table); see `from_mapping`."""

    frame_rate_hz: float = documented(30.0, "frames per second")
    latency_s: float = documented(0.100, "exposure to arrival over the video link (thesis 2.1.3)")
    latency_jitter_s: float = documented(0.0, "uniform extra delay in [0, jitter]")
    resolution: tuple[int, int] = documented(
        (640, 480), "width, height; the calibration is scaled to it"
    )
    calibration_file: str | None = documented(
        None,
        "calibration file (relative to the scenario file) or a built-in calibration's name "
        "(thesis, thesis_whole_frame); none: the thesis camera over its whole frame"
        " (thesis_whole_frame)",
    )
    mount_pitch_deg: float = documented(0.0, "optical axis tilted up from the body's x axis")
    mount_offset_m: tuple[float, float, float] = documented(
        (0.0, 0.0, 0.0), "camera centre in the body frame"
    )
    drop_probability: float = documented(0.0, "frames lost on the link")
    blackout_mode: str = documented(
        "black", "what a `camera_blackout` fault delivers: `black`, `snow` or none (no frames)"
    )
    first_exposure_s: float = documented(0.0, "phase of the frame clock")
    # image effects (sim.camera.effects.Effects)
    noise_sigma: float = documented(2.0, "sensor noise (gray levels)")
    shot_noise: float = documented(0.0, "signal-dependent noise")
    blur_sigma_px: float = documented(0.0, "optical blur")
    exposure_time_s: float = documented(
        0.005,
        "exposure, for motion blur from the vehicle's motion (velocity and yaw rate; with "
        "`blur_body_rates` its roll and pitch rates too): the image smears along the motion the "
        "exposure sees",
    )
    exposure: float = documented(1.0, "brightness gain")
    contrast: float = documented(1.0, "contrast")
    brightness: float = documented(0.0, "offset")
    glare_amplitude: float = documented(0.0, "glare spot strength")
    glare_radius_px: float = documented(40.0, "glare spot size")
    interference_probability: float = documented(
        0.0, "per-frame chance of analog interference lines"
    )
    interference_amplitude: float = documented(40.0, "their strength")
    # the analog FPV link's artefacts, the `[camera.analog]` table (sim.camera.analog), all off
    analog: AnalogLink = NO_ANALOG
    # --- camera-side error sources (all off: the mission's assumptions hold exactly) ---------
    # The mission assumes its own mount (mission config: pitch only, no yaw or roll), so any
    # yaw or roll here is a mount error it does not know of.
    mount_yaw_deg: float = ranged(
        0.0, -45.0, 45.0, "optical axis turned left of the body's x axis", unit="deg"
    )
    mount_roll_deg: float = ranged(
        0.0,
        -45.0,
        45.0,
        "camera turned about its optical axis, clockwise seen from behind it",
        unit="deg",
    )
    frame_timestamps: str = documented(
        "exposure",
        "the capture time the mission gets: 'exposure' (the true exposure time) or 'receiver'"
        " (arrival, latency and jitter included, less the mission's camera.video_latency_s)",
    )
    # Motion blur from the vehicle's roll and pitch rates as well as its yaw rate.
    blur_body_rates: bool = documented(
        False,
        "motion blur from the vehicle's roll and pitch rates as well as its yaw rate (its angular "
        "velocity from the true attitude), over `exposure_time_s`; off: velocity and yaw rate "
        "only, as before",
    )
    # The calibration the mission is told differs from the lens by draws of these sigmas
    # (the `[camera.calibration_error]` table, sim.camera.miscalibration), all 0.
    calibration_error: CalibrationUncertainty = NO_CALIBRATION_ERROR

    def __post_init__(self) -> None:
        def bad(key: str, rule: str) -> ValueError:
            return ValueError(f"scenario.camera.{key}: {rule}, got {getattr(self, key)!r}")

        def finite(key: str) -> float:
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise bad(key, "must be a number")
            if not math.isfinite(value):
                raise bad(key, "must be finite")
            return float(value)

        if not 0.5 <= finite("frame_rate_hz") <= 240.0:
            raise bad("frame_rate_hz", "must be in [0.5, 240] Hz")
        if not 0.0 <= finite("latency_s") <= 5.0:
            raise bad("latency_s", "must be in [0, 5] s")
        if not 0.0 <= finite("latency_jitter_s") <= 1.0:
            raise bad("latency_jitter_s", "must be in [0, 1] s")
        if not 0.0 <= finite("drop_probability") <= 1.0:
            raise bad("drop_probability", "must be in [0, 1]")
        if not -90.0 <= finite("mount_pitch_deg") <= 90.0:
            raise bad("mount_pitch_deg", "must be in [-90, 90] deg")
        if finite("first_exposure_s") < 0.0:
            raise bad("first_exposure_s", "must be >= 0")
        res = self.resolution
        if (
            not isinstance(res, tuple | list)
            or len(res) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in res)
            or not (16 <= res[0] <= 4096 and 16 <= res[1] <= 4096)
            or res[0] % 4
            or res[1] % 4
        ):
            raise bad(
                "resolution", "must be [width, height], integers in [16, 4096], multiples of 4"
            )
        object.__setattr__(self, "resolution", (int(res[0]), int(res[1])))
        off = self.mount_offset_m
        if (
            not isinstance(off, tuple | list)
            or len(off) != 3
            or not all(isinstance(v, int | float) and math.isfinite(v) for v in off)
            or max(abs(float(v)) for v in off) > 0.5
        ):
            raise bad("mount_offset_m", "must be [x, y, z] in metres, each within 0.5 m")
        object.__setattr__(self, "mount_offset_m", tuple(float(v) for v in off))
        if self.blackout_mode not in BLACKOUT_MODES:
            raise bad("blackout_mode", f"must be one of {list(BLACKOUT_MODES)}")
        if self.calibration_file is not None and not isinstance(self.calibration_file, str):
            raise bad("calibration_file", "must be a path string")
        for key in _EFFECT_KEYS:
            finite(key)
        if not isinstance(self.analog, AnalogLink):
            raise bad("analog", "must be a table ([camera.analog])")
        by_name = {f.name: f for f in fields(self)}
        for key in _RANGED_KEYS:
            try:
                value = check_ranged(f"scenario.camera.{key}", by_name[key], getattr(self, key))
            except TypeError as exc:
                raise ValueError(str(exc)) from None
            object.__setattr__(self, key, value)
        if self.frame_timestamps not in FRAME_TIMESTAMPS:
            raise bad("frame_timestamps", f"must be one of {list(FRAME_TIMESTAMPS)}")
        if not isinstance(self.blur_body_rates, bool):
            raise bad("blur_body_rates", "must be true or false")
        if not isinstance(self.calibration_error, CalibrationUncertainty):
            raise bad("calibration_error", "must be a table ([camera.calibration_error])")
        try:
            self.effects()
        except ValueError as exc:
            raise ValueError(str(exc).replace("effects.", "scenario.camera.", 1)) from None

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> SimCameraConfig:
        """From the scenario's `[camera]` table; unknown keys are refused by name."""
        names = [f.name for f in fields(cls)]
        for key in data:
            if key not in names:
                raise ValueError(f"scenario.camera.{key}: unknown key; one of {sorted(names)}")
        values = dict(data)
        for key in ("resolution", "mount_offset_m"):
            if isinstance(values.get(key), list):
                values[key] = tuple(values[key])
        if "analog" in values:
            table = values["analog"]
            if not isinstance(table, Mapping):
                raise ValueError(
                    f"scenario.camera.analog: must be a table ([camera.analog]), got {table!r}"
                )
            try:
                values["analog"] = AnalogLink.from_mapping(table)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"scenario.camera.{exc}") from None
        if "calibration_error" in values:
            table = values["calibration_error"]
            if not isinstance(table, Mapping):
                raise ValueError(
                    "scenario.camera.calibration_error: must be a table "
                    f"([camera.calibration_error]), got {table!r}"
                )
            values["calibration_error"] = CalibrationUncertainty.from_mapping(table)
        return cls(**values)

    @property
    def frame_period_s(self) -> float:
        return 1.0 / self.frame_rate_hz

    @property
    def mount(self) -> CameraMount:
        return CameraMount(
            pitch_up_rad=math.radians(self.mount_pitch_deg),
            t_B_C=(self.mount_offset_m[0], self.mount_offset_m[1], self.mount_offset_m[2]),
            yaw_left_rad=math.radians(self.mount_yaw_deg),
            roll_rad=math.radians(self.mount_roll_deg),
        )

    def effects(self) -> Effects:
        return Effects(**{key: getattr(self, key) for key in _EFFECT_KEYS}, analog=self.analog)

    def calibration(self, base_dir: Path | None = None) -> CameraCalibration:
        """The calibration file's (or the default), scaled to `resolution` if it differs."""
        if self.calibration_file is None:
            cal = CameraCalibration.default()
        elif self.calibration_file in BUILTIN_CALIBRATIONS:
            cal = CameraCalibration.builtin(self.calibration_file)
        else:
            path = Path(self.calibration_file)
            if base_dir is not None and not path.is_absolute():
                path = base_dir / path
            cal = CameraCalibration.load(path)
        return scaled_calibration(cal, self.resolution)


def scaled_calibration(cal: CameraCalibration, size: tuple[int, int]) -> CameraCalibration:
    """The same lens at another resolution (same field of view): K scaled, distortion kept."""
    if cal.image_size == size:
        return cal
    sx, sy = size[0] / cal.width, size[1] / cal.height
    K = cal.camera_matrix.copy()
    # pixel centres at integers: u' + 0.5 = s (u + 0.5)
    K[0, 0], K[0, 1], K[0, 2] = K[0, 0] * sx, K[0, 1] * sx, (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1], K[1, 2] = K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5
    return CameraCalibration(K, cal.dist_coeffs, size, name=cal.name, model=cal.model)


@dataclass(frozen=True)
class _Pending:
    t_delivery_s: float
    frame: Frame


class SimCamera:
    """Frames of the simulated world as the vehicle's camera sees them."""

    def __init__(
        self,
        config: SimCameraConfig | None = None,
        renderer: Renderer | None = None,
        pose_source: PoseSource | None = None,
        faults: FaultSchedule | None = None,
        seed: int = 0,
        scene: Scene | None = None,
        rates_source: RatesSource | None = None,
        stand_source: StandSource | None = None,
    ) -> None:
        """`rates_source` (t -> the vehicle's angular velocity in W) is what motion blur
        takes with `blur_body_rates`; without it the blur turns with the yaw rate only.
        `stand_source` (t -> the marker stand's displacement) is the world's; without it the
        stand is where the `marker_moved` faults of `faults` put it."""
        self.config = config or SimCameraConfig()
        if renderer is None:
            renderer = Renderer(self.config.calibration(), scene or Scene(), seed=seed)
        if renderer.calibration.image_size != self.config.resolution:
            raise ValueError(
                f"renderer: renders {renderer.calibration.image_size}, the camera is "
                f"configured for {self.config.resolution}"
            )
        if pose_source is None:
            raise ValueError("pose_source: the camera needs the vehicle's pose (t -> pose)")
        self.renderer = renderer
        self.pose_source = pose_source
        self.rates_source = rates_source
        self.faults = faults if faults is not None else FaultSchedule()
        self.stand_source = stand_source
        self.seed = seed
        self._effects = self.config.effects()
        self._mount = self.config.mount
        self._seq = 0
        self._last_good: U8 | None = None  # what a frozen camera keeps sending
        self._next_index = 0  # the next exposure frame_at has not rendered yet
        self._pending: list[tuple[float, int, Frame]] = []  # delivery heap
        self._newest: Frame | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.counts = {"rendered": 0, "dropped": 0, "blackout": 0, "frozen": 0, "corrupt": 0}

    # --- the frame clock ------------------------------------------------------------------
    def exposure_time(self, index: int) -> float:
        return self.config.first_exposure_s + index * self.config.frame_period_s

    def _first_index_after(self, t_s: float) -> int:
        """The smallest index whose exposure time is > t_s."""
        k = math.floor((t_s - self.config.first_exposure_s) / self.config.frame_period_s) + 1
        k = max(k, 0)
        while k > 0 and self.exposure_time(k - 1) > t_s + TIME_EPS_S:
            k -= 1
        while self.exposure_time(k) <= t_s + TIME_EPS_S:
            k += 1
        return k

    def capture_times_s(self, t0_s: float, t1_s: float) -> list[float]:
        """Exposure times in (t0_s, t1_s]."""
        k = self._first_index_after(t0_s)
        out = []
        while self.exposure_time(k) <= t1_s + TIME_EPS_S:
            out.append(self.exposure_time(k))
            k += 1
        return out

    def _index_of(self, t_s: float) -> int:
        return max(round((t_s - self.config.first_exposure_s) / self.config.frame_period_s), 0)

    # --- one exposure ---------------------------------------------------------------------
    def capture(self, t_s: float) -> tuple[U8, float, str] | None:
        """Renders the frame exposed at `t_s` with the world's faults at that time; returns
        (image, delivery time, corrupt reason) or None when the frame never arrives."""
        cfg = self.config
        rng = np.random.default_rng([self.seed, self._index_of(t_s)])
        t_delivery = t_s + cfg.latency_s + cfg.latency_jitter_s * float(rng.random())
        if cfg.drop_probability > 0.0 and rng.random() < cfg.drop_probability:
            self.counts["dropped"] += 1
            return None
        h, w = cfg.resolution[1], cfg.resolution[0]
        if self.faults.active("camera_blackout", t_s) is not None:
            self.counts["blackout"] += 1
            if cfg.blackout_mode == "none":
                return None
            if cfg.blackout_mode == "snow":
                return rng.integers(0, 256, (h, w), dtype=np.uint8), t_delivery, ""
            return np.zeros((h, w), np.uint8), t_delivery, ""
        if self.faults.active("camera_freeze", t_s) is not None:
            if self._last_good is None:
                self._last_good = self._render(t_s)
            self.counts["frozen"] += 1
            return self._last_good.copy(), t_delivery, ""
        image = self._render(t_s)
        self._last_good = image
        corrupt = self.faults.active("corrupt_frames", t_s)
        if corrupt is not None and rng.random() < corrupt.param("probability"):
            self.counts["corrupt"] += 1
            return _corrupt(image, rng), t_delivery, ""
        return image, t_delivery, ""

    def _render(self, t_s: float) -> U8:
        R_W_B, p_W_B, v_W_B, yaw_rate = self.pose_source(t_s)
        R_W_B = np.asarray(R_W_B, dtype=np.float64)
        p_W_B = np.asarray(p_W_B, dtype=np.float64)
        R_W_C, p_W_C = camera_in_world(p_W_B, R_W_B, self._mount)
        motion = None
        if self._effects.exposure_time_s > 0.0 or self._effects.analog.needs_motion:
            v = np.asarray(v_W_B, dtype=np.float64)
            omega = (0.0, 0.0, float(yaw_rate))
            if self.config.blur_body_rates and self.rates_source is not None:
                w = np.asarray(self.rates_source(t_s), dtype=np.float64)
                omega = (float(w[0]), float(w[1]), float(w[2]))
            motion = CameraMotion(
                v_W_mps=(float(v[0]), float(v[1]), float(v[2])), omega_W_radps=omega
            )
        occluded = self.faults.active("marker_occluded", t_s)
        if self.stand_source is not None:
            offset = self.stand_source(t_s)
        else:
            offset = fault_offset(self.faults, t_s)
        self.counts["rendered"] += 1
        return self.renderer.render(
            R_W_C,
            p_W_C,
            effects=self._effects,
            motion=motion,
            marker_offset=None if offset.still else offset,
            occlusion_fraction=occluded.param("fraction") if occluded is not None else 0.0,
        )

    def _make_frame(self, t_s: float) -> tuple[float, Frame] | None:
        shot = self.capture(t_s)
        if shot is None:
            return None
        image, t_delivery, corrupt = shot
        self._seq += 1
        return t_delivery, Frame(image, t_s, t_delivery, self._seq, corrupt)

    # --- pull -----------------------------------------------------------------------------
    def frame_at(self, t_s: float) -> Frame | None:
        """The newest frame delivered by `t_s` (None before the first arrives). Renders the
        exposures up to `t_s` not rendered yet: call it as simulated time advances (the pose
        source is asked for each exposure time)."""
        with self._lock:
            while self.exposure_time(self._next_index) <= t_s + TIME_EPS_S:
                made = self._make_frame(self.exposure_time(self._next_index))
                self._next_index += 1
                if made is not None:
                    heapq.heappush(self._pending, (made[0], made[1].seq, made[1]))
            while self._pending and self._pending[0][0] <= t_s + TIME_EPS_S:
                _, _, frame = heapq.heappop(self._pending)
                if self._newest is None or frame.t_capture_s >= self._newest.t_capture_s:
                    self._newest = frame
            return self._newest

    # --- push (real time) -----------------------------------------------------------------
    def start(
        self,
        callback: Callable[[U8, float], None],
        clock: Callable[[], float] | None = None,
    ) -> SimCamera:
        """Renders on a thread at the exposure times of `clock` (simulated seconds, running
        in real time; default: seconds since start) and calls `callback(image, t_capture_s)`
        as each frame arrives. Stop with `stop()`."""
        if self._thread is not None:
            raise RuntimeError("SimCamera.start: already running")
        if clock is None:
            t0 = time.monotonic()

            def clock() -> float:
                return time.monotonic() - t0

        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, args=(callback, clock), name="sim-camera", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def _run(self, callback: Callable[[U8, float], None], clock: Callable[[], float]) -> None:
        pending: list[tuple[float, int, Frame]] = []
        index = self._first_index_after(clock())
        while not self._stop.is_set():
            t_next_exposure = self.exposure_time(index)
            t_next = min(t_next_exposure, pending[0][0]) if pending else t_next_exposure
            wait = t_next - clock()
            if wait > 0.0 and self._stop.wait(wait):
                break
            now = clock()
            if self.exposure_time(index) <= now:
                with self._lock:
                    made = self._make_frame(self.exposure_time(index))
                # a camera that cannot keep up loses the exposures it missed
                following = self._first_index_after(now)
                self.counts["dropped"] += following - index - 1
                index = following
                if made is not None:
                    heapq.heappush(pending, (made[0], made[1].seq, made[1]))
            while pending and pending[0][0] <= clock():
                _, _, frame = heapq.heappop(pending)
                callback(frame.image, frame.t_capture_s)

    def __enter__(self) -> SimCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _corrupt(image: U8, rng: np.random.Generator) -> U8:
    """A frame as a broken capture delivers it: noise, a wrong shape, or a truncated frame."""
    kind = CORRUPT_KINDS[int(rng.integers(0, len(CORRUPT_KINDS)))]
    h, w = image.shape
    if kind == "garbage":
        return rng.integers(0, 256, (h, w), dtype=np.uint8)
    if kind == "wrong_size":
        choice = int(rng.integers(0, 3))
        if choice == 0:
            return np.ascontiguousarray(image[::2, ::2])
        if choice == 1:
            return np.repeat(image[:, :, None], 3, axis=2)
        return np.zeros((0, w), np.uint8)
    out = image.copy()
    row = int(rng.integers(h // 8, h - h // 8))
    out[row:] = 0 if rng.random() < 0.5 else 128  # the rest of the frame never arrived
    return out
