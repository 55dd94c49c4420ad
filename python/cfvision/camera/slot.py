"""The latest-frame slot: capture writes, the control loop takes, nobody waits on a backlog.

A capture thread (or the simulator's camera callback) `put`s every frame it gets; the slot
keeps only the newest. The control loop `take`s a frame at most once: a frame overwritten
before it was taken counts as dropped, so `received == taken + dropped (+ 1 if one is
waiting)`. Times are on the slot's clock (the mission's clock).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Frame:
    """One camera image. `t_capture_s`: exposure time; `t_arrival_s`: when cfvision got it
    (both on the mission clock; their difference is the video link's latency)."""

    image: U8
    t_capture_s: float
    t_arrival_s: float
    seq: int
    corrupt: str = ""  # non-empty when the source already knows the frame is bad, and why

    @property
    def latency_s(self) -> float:
        return self.t_arrival_s - self.t_capture_s


@dataclass(frozen=True)
class FrameCounts:
    received: int
    taken: int
    dropped: int


class LatestFrameSlot:
    """A one-frame mailbox with counters, safe between one producer and one consumer."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._fresh = False
        self._closed = False
        self._received = 0
        self._taken = 0
        self._dropped = 0
        self._last_put_s: float | None = None

    def put(self, frame: Frame) -> None:
        with self._cond:
            if self._fresh:
                self._dropped += 1
            self._frame = frame
            self._fresh = True
            self._received += 1
            self._last_put_s = frame.t_arrival_s
            self._cond.notify_all()

    def take(self) -> Frame | None:
        """The newest untaken frame, or None. Never blocks."""
        with self._cond:
            return self._take_locked()

    def _take_locked(self) -> Frame | None:
        if not self._fresh:
            return None
        self._fresh = False
        self._taken += 1
        return self._frame

    def wait(self, timeout_s: float) -> Frame | None:
        """The newest untaken frame, waiting at most `timeout_s` for one (real-time loops)."""
        with self._cond:
            if not self._fresh and timeout_s > 0.0 and not self._closed:
                self._cond.wait_for(lambda: self._fresh or self._closed, timeout=timeout_s)
            return self._take_locked()

    def close(self) -> None:
        """Wakes a waiting consumer for good (the source ended)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def last_arrival_s(self) -> float | None:
        with self._cond:
            return self._last_put_s

    def counts(self) -> FrameCounts:
        with self._cond:
            return FrameCounts(self._received, self._taken, self._dropped)
