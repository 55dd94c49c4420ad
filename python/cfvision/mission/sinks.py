"""Where the runner hands what each tick did: a log row, and a camera frame with what to draw.

The runner knows only these shapes; the flight log (`flightlog.writer.FlightLogWriter`, a
`TickSink`; `VideoRecorder`, a `FrameSink`) and the live view (`view.live.ViewSink`, both)
implement them, and the layer that wires a flight plugs them in, joined when there are
several. Neither call may block the loop: a sink queues and writes on its own thread.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class Overlay:
    """What to draw on one video frame."""

    state: str
    t_s: float
    corners_px: npt.NDArray[np.float64] | None = None
    distance_m: float = math.nan
    yaw_deg: float = math.nan
    lateral_m: float = math.nan
    battery_v: float = math.nan


class TickSink(Protocol):
    """Takes one row per tick (the columns of `flightlog.writer.COLUMNS`)."""

    def write(self, row: Mapping[str, Any]) -> None: ...


class FrameSink(Protocol):
    """Takes a camera frame and what to draw on it; skips it rather than wait."""

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None: ...


class TickSinks:
    """Several tick sinks as one (the flight log and a live view), each handed every row."""

    def __init__(self, *sinks: TickSink) -> None:
        self.sinks = sinks

    def write(self, row: Mapping[str, Any]) -> None:
        for sink in self.sinks:
            sink.write(row)


class FrameSinks:
    """Several frame sinks as one (the video recorder and a live view)."""

    def __init__(self, *sinks: FrameSink) -> None:
        self.sinks = sinks

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        for sink in self.sinks:
            sink.submit(image, overlay)


def joined_ticks(*sinks: TickSink | None) -> TickSink | None:
    """The sinks given (None left out) as one; None if there are none."""
    present = [s for s in sinks if s is not None]
    return None if not present else present[0] if len(present) == 1 else TickSinks(*present)


def joined_frames(*sinks: FrameSink | None) -> FrameSink | None:
    """The sinks given (None left out) as one; None if there are none."""
    present = [s for s in sinks if s is not None]
    return None if not present else present[0] if len(present) == 1 else FrameSinks(*present)


# How long a blocking sink's caller waits for a worker that takes no item before dropping.
# One item (a row, or a frame to encode) takes milliseconds even on a loaded machine.
STALL_S = 5.0


class QueuedSink:
    """A tick and frame sink that never makes the loop wait: `write` and `submit` append to a
    bounded queue, and a worker thread hands each item to `_row` or `_frame`. When the worker
    falls behind the oldest item waiting is dropped (counted). With `block` (a lockstep flight,
    which has no deadline, so that what it keeps does not depend on the machine's load) the
    caller waits for room instead, for as long as the worker keeps taking items: a worker that
    takes none for `stall_s` is stalled, and from then until it takes one again items are
    dropped as without `block`, so that a hung worker cannot hang the flight. A subclass says
    what an item does; `close` drains the queue, then `_finish` runs on the worker."""

    # Exceptions of one item that are noted and passed over; others end the worker.
    ITEM_ERRORS: tuple[type[BaseException], ...] = (Exception,)

    def __init__(
        self, name: str, *, max_queue: int, block: bool = False, stall_s: float = STALL_S
    ) -> None:
        self._items: deque[tuple[str, Any, Any]] = deque()
        self._max = max_queue
        self._block = block
        self._stall_s = stall_s
        self._taken = 0  # items the worker has taken off the queue
        self._stalled_at: int | None = None  # `_taken` when the worker was last found stalled
        self._cond = threading.Condition()
        self._closing = False
        self._worker_name = name
        self.queued = 0
        self.dropped = 0
        self.error = ""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # --- the control thread ---------------------------------------------------------------
    def write(self, row: Mapping[str, Any]) -> None:
        self._put(("row", dict(row), None))

    def submit(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        self._put(("frame", image, overlay))

    def _put(self, item: tuple[str, Any, Any]) -> None:
        with self._cond:
            if self._closing:
                return
            full = len(self._items) >= self._max
            waits = self._block and full and self._taken != self._stalled_at
            if waits and not self._cond.wait_for(self._has_room, self._stall_s):
                self._stalled_at = self._taken
            if len(self._items) >= self._max:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self.queued += 1
            self._cond.notify_all()

    def _has_room(self) -> bool:
        return len(self._items) < self._max or not self._thread.is_alive()

    def close(self, timeout_s: float) -> bool:
        """Hands over what is queued and finishes; False (and said in `error`) if the worker
        is still busy after `timeout_s`, in which case it is left."""
        with self._cond:
            if self._closing:  # closed before: the worker is done or was left
                return not self._thread.is_alive()
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.note(f"{self._worker_name} worker still busy after {timeout_s:g} s")
            return False
        return True

    def note(self, error: str) -> None:
        """Keeps the first error for the summary."""
        self.error = self.error or error

    # --- the worker -----------------------------------------------------------------------
    def _row(self, row: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def _frame(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        """After the last item, on the worker."""

    def _release(self) -> None:
        """At the worker's end, however it ends (after `_finish` or an error)."""

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    while not self._items and not self._closing:
                        self._cond.wait()
                    if not self._items:
                        break  # closing, and everything queued is handed over
                    kind, a, b = self._items.popleft()
                    self._taken += 1
                    self._cond.notify_all()
                try:
                    if kind == "row":
                        self._row(a)
                    else:
                        self._frame(a, b)
                except self.ITEM_ERRORS as exc:  # one bad item: note it, go on
                    self.note(f"{type(exc).__name__}: {exc}")
            self._finish()
        except Exception as exc:  # the sink is not the flight: the summary says it
            self.note(f"{type(exc).__name__}: {exc}")
        finally:
            self._release()
