"""The queued sink under the flight log's MCAP writer and the live view: the loop never waits
(drop-oldest, counted), a lockstep caller waits instead (but not on a stalled worker), bad
items are noted and passed over, and close hands over everything queued."""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from cfvision.mission.sinks import Overlay, QueuedSink


class Gated(QueuedSink):
    """Handles rows only once `gate` is set, so the queue can be filled behind it."""

    def __init__(self, *, max_queue: int, block: bool = False, stall_s: float = 5.0) -> None:
        self.gate = threading.Event()
        self.delay_s = 0.0
        self.rows: list[int] = []
        self.frames = 0
        self.finished = self.released = False
        super().__init__("test-sink", max_queue=max_queue, block=block, stall_s=stall_s)

    def _row(self, row: Mapping[str, Any]) -> None:
        self.gate.wait()
        time.sleep(self.delay_s)
        if row["i"] < 0:
            raise ValueError("a bad row")
        self.rows.append(int(row["i"]))

    def _frame(self, image: npt.NDArray[np.uint8], overlay: Overlay) -> None:
        self.frames += 1

    def _finish(self) -> None:
        self.finished = True

    def _release(self) -> None:
        self.released = True


def test_a_late_worker_loses_the_oldest_items_and_counts_them() -> None:
    sink = Gated(max_queue=3)
    for i in range(10):
        sink.write({"i": i})
    sink.gate.set()
    assert sink.close(5.0)
    # The first item may already be with the worker when the queue fills; the newest are kept.
    assert sink.rows[-3:] == [7, 8, 9]
    assert sink.dropped == 10 - len(sink.rows)
    assert sink.dropped >= 6
    assert sink.finished and sink.released and not sink.error


def test_a_blocking_sink_loses_nothing() -> None:
    sink = Gated(max_queue=2, block=True)
    writer = threading.Thread(target=lambda: [sink.write({"i": i}) for i in range(20)])
    writer.start()
    writer.join(0.3)
    assert writer.is_alive(), "the caller should wait for room"
    sink.gate.set()
    writer.join(5.0)
    assert sink.close(5.0)
    assert sink.rows == list(range(20)) and sink.dropped == 0


def test_a_blocking_sink_waits_once_for_a_stalled_worker_then_drops_until_it_moves() -> None:
    sink = Gated(max_queue=2, block=True, stall_s=0.2)
    done = threading.Event()

    def write_all() -> None:
        for i in range(50):
            sink.write({"i": i})
        done.set()

    writer = threading.Thread(target=write_all)
    writer.start()
    # One wait of stall_s for the worker held on row 0, then no more: 47 rows are dropped at
    # once rather than each after its own wait (which would take ten seconds).
    assert done.wait(3.0), "a stalled worker held the caller up item after item"
    writer.join()
    assert sink.dropped == 47
    # Once the worker has moved again the caller waits for it once more and loses nothing.
    sink.gate.set()
    deadline = time.monotonic() + 5.0
    while len(sink.rows) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    sink.delay_s = 0.02  # slow, but moving: the queue of two fills and the caller waits
    for i in range(50, 70):
        sink.write({"i": i})
    assert sink.close(5.0)
    assert sink.dropped == 47
    assert sink.rows == [0, 48, 49, *range(50, 70)]


def test_a_bad_item_is_noted_and_the_rest_handled() -> None:
    sink = Gated(max_queue=10)
    sink.gate.set()
    sink.write({"i": -1})
    sink.write({"i": 1})
    sink.submit(np.zeros((2, 2), np.uint8), Overlay(state="x", t_s=0.0))
    assert sink.close(5.0)
    assert sink.rows == [1] and sink.frames == 1
    assert sink.error == "ValueError: a bad row"


def test_a_hung_worker_is_left_and_said_and_close_twice_is_harmless() -> None:
    sink = Gated(max_queue=10)
    sink.write({"i": 1})
    assert not sink.close(0.05)
    assert "still busy" in sink.error and not sink.finished
    sink.write({"i": 2})  # after close: ignored
    sink.gate.set()
    sink._thread.join(5.0)
    assert sink.close(1.0)
    assert sink.rows == [1] and sink.finished
