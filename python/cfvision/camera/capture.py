"""Capture sources and the capture thread.

`open_source` turns a `--camera` argument into a source: an integer is a device index,
`aideck://HOST[:PORT]` the AI-deck's WiFi stream (`camera.aideck`), another string with `://`
a stream URL, anything else a video file; all but the AI-deck go through cv2.VideoCapture.
`CaptureThread` reads on its own thread (the blocking `read` never touches the control loop),
converts to gray there, stamps arrival on the mission clock (a source that knows when its
frame arrived, as the AI-deck's does, is stamped then, not after its decode), and puts each
frame into a `LatestFrameSlot`. A real camera cannot say when it exposed a frame, so capture
time is arrival minus the configured video latency (the thesis's analog receiver: about 0.1 s).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.camera.aideck import AideckSource, is_aideck_spec
from cfvision.camera.slot import Frame, LatestFrameSlot
from cfvision.link.base import Clock

log = logging.getLogger(__name__)

U8 = npt.NDArray[np.uint8]
# A device that keeps failing to deliver is given up on after this many reads in a row.
MAX_FAILED_READS = 50
FAILED_READ_BACKOFF_S = 0.01
# A stamp the arrival-age correction would put before the previous frame's goes this much
# after it (the core requires capture times that increase).
STAMP_STEP_S = 1e-6


class FrameSource(Protocol):
    """Something that blocks until the next image is ready."""

    description: str

    def read(self) -> U8 | None:
        """The next image (gray or BGR), or None at the end / on a failed read."""

    def frame_period_s(self) -> float:
        """Nominal time between frames (0 if unknown)."""

    def release(self) -> None: ...

    @property
    def finite(self) -> bool:
        """True for files, which end; False for devices and streams."""


@runtime_checkable
class StampedSource(Protocol):
    """A source that knows when its last frame arrived whole (time.monotonic seconds)."""

    def last_arrival_monotonic_s(self) -> float: ...


@runtime_checkable
class StreamSource(Protocol):
    """A source that reports what its stream did (frames, gaps, rate) for the summary."""

    def stream_stats(self) -> dict[str, Any]: ...


class StampedFrameSource(FrameSource, Protocol):
    """A source that knows when its last frame was exposed, on the mission clock (the
    simulator's video ring): `CaptureThread(..., source_stamps=True)` takes that time."""

    last_capture_s: float | None


class VideoCaptureSource:
    """A camera index, a video file or a stream URL through cv2.VideoCapture."""

    def __init__(self, spec: int | str, paced: bool = True) -> None:
        self._spec = spec
        if isinstance(spec, int):
            self.description = f"camera {spec}"
            self._finite = False
        elif "://" in spec:
            self.description = f"stream {spec}"
            self._finite = False
        else:
            if not Path(spec).is_file():
                raise ValueError(f"camera: no such video file {spec!r}")
            self.description = f"file {spec}"
            self._finite = True
        self._cap = cv2.VideoCapture(spec)
        if not self._cap.isOpened():
            raise ValueError(f"camera: cannot open {self.description}")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self._period_s = 1.0 / fps if math.isfinite(fps) and fps > 0.0 else 0.0
        # A file reads as fast as the disk allows; pace it to its frame rate so the mission
        # sees it as a camera would deliver it.
        self._paced = paced and self._finite and self._period_s > 0.0
        self._next_s: float | None = None

    @property
    def finite(self) -> bool:
        return self._finite

    def frame_period_s(self) -> float:
        return self._period_s

    def read(self) -> U8 | None:
        if self._paced:
            now = time.monotonic()
            if self._next_s is not None and self._next_s > now:
                time.sleep(self._next_s - now)
            self._next_s = max(now, self._next_s or now) + self._period_s
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        return np.asarray(image, dtype=np.uint8)

    def release(self) -> None:
        self._cap.release()


def open_source(spec: str | int) -> FrameSource:
    """`--camera N|PATH|URL|aideck://HOST[:PORT]` -> a source (ValueError if it cannot open)."""
    if isinstance(spec, str) and is_aideck_spec(spec):
        return AideckSource(spec)
    if isinstance(spec, str) and spec.strip().lstrip("-").isdigit():
        return VideoCaptureSource(int(spec))
    return VideoCaptureSource(spec)


def to_gray(image: U8) -> U8:
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        return np.asarray(cv2.cvtColor(image, code), dtype=np.uint8)
    raise ValueError(f"image: expected (H, W), (H, W, 3) or (H, W, 4), got {image.shape}")


class CaptureThread:
    """Reads `source` on a daemon thread into `slot` until stopped or the source ends."""

    def __init__(
        self,
        source: FrameSource,
        slot: LatestFrameSlot,
        clock: Clock,
        video_latency_s: float = 0.0,
        source_stamps: bool = False,
    ) -> None:
        """Frames are stamped captured at arrival less `video_latency_s`, or, with
        `source_stamps`, at the source's own `last_capture_s` (a `StampedFrameSource`)."""
        if not (math.isfinite(video_latency_s) and video_latency_s >= 0.0):
            raise ValueError(f"video_latency_s: must be >= 0, got {video_latency_s}")
        self._source = source
        self._slot = slot
        self._clock = clock
        self._latency_s = float(video_latency_s)
        self._source_stamps = source_stamps
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cfvision-capture", daemon=True)
        self.failed_reads = 0
        self.error = ""

    def start(self) -> CaptureThread:
        self._thread.start()
        return self

    def _run(self) -> None:
        seq = 0
        failures = 0
        t_last = -math.inf
        try:
            while not self._stop.is_set():
                image = self._source.read()
                t_now = self._clock.now_s()
                t_arrival = t_now - self._age_s()
                if seq and t_arrival <= t_last:
                    # The age is wall time: on a mission clock that paused (the simulator's,
                    # when its world lags) it could put this frame before the last one. Just
                    # after that one instead, never later than now.
                    t_arrival = min(t_now, t_last + STAMP_STEP_S)
                if image is None:
                    self.failed_reads += 1
                    failures += 1
                    if self._source.finite or failures >= MAX_FAILED_READS:
                        break
                    time.sleep(FAILED_READ_BACKOFF_S)
                    continue
                failures = 0
                corrupt = ""
                try:
                    gray = to_gray(image)
                except ValueError as exc:
                    gray, corrupt = np.zeros((1, 1), np.uint8), str(exc)
                t_capture = t_arrival - self._latency_s
                if self._source_stamps:
                    stamped = getattr(self._source, "last_capture_s", None)
                    t_capture = t_capture if stamped is None else float(stamped)
                self._slot.put(Frame(gray, t_capture, t_arrival, seq, corrupt))
                t_last = t_arrival
                seq += 1
        except Exception as exc:  # a dying camera must end the stream, not hang the loop
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("capture: %s", self.error)
        finally:
            self._slot.close()

    def _age_s(self) -> float:
        """How long ago the frame just read had arrived (0 unless the source says)."""
        if not isinstance(self._source, StampedSource):
            return 0.0
        age = time.monotonic() - self._source.last_arrival_monotonic_s()
        return age if math.isfinite(age) and age > 0.0 else 0.0

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        self._source.release()
