"""The latest-frame slot and the capture thread: newest frame only, each taken once, counted."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.camera.capture import CaptureThread, open_source, to_gray
from cfvision.camera.slot import Frame, LatestFrameSlot


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now_s(self) -> float:
        return self.t


def frame(seq: int) -> Frame:
    return Frame(np.zeros((2, 2), np.uint8), seq * 0.1, seq * 0.1 + 0.05, seq)


def test_only_the_newest_frame_is_kept_and_each_is_taken_once() -> None:
    slot = LatestFrameSlot()
    assert slot.take() is None
    slot.put(frame(0))
    slot.put(frame(1))
    slot.put(frame(2))
    got = slot.take()
    assert got is not None and got.seq == 2
    assert slot.take() is None
    c = slot.counts()
    assert (c.received, c.taken, c.dropped) == (3, 1, 2)


def test_wait_returns_a_frame_put_by_another_thread() -> None:
    slot = LatestFrameSlot()
    timer = threading.Timer(0.05, slot.put, args=(frame(7),))
    timer.start()
    got = slot.wait(5.0)
    timer.join()
    assert got is not None and got.seq == 7
    assert slot.wait(0.0) is None


def test_close_wakes_a_waiting_consumer() -> None:
    slot = LatestFrameSlot()
    threading.Timer(0.05, slot.close).start()
    assert slot.wait(5.0) is None
    assert slot.closed


def test_concurrent_producer_counts_add_up() -> None:
    slot = LatestFrameSlot()
    n = 2000
    seen: list[int] = []

    def produce() -> None:
        for i in range(n):
            slot.put(frame(i))
        slot.close()

    t = threading.Thread(target=produce)
    t.start()
    while True:
        f = slot.wait(1.0)
        if f is None and slot.closed:
            break
        if f is not None:
            seen.append(f.seq)
    t.join()
    last = slot.take()
    if last is not None:
        seen.append(last.seq)
    c = slot.counts()
    assert c.received == n
    assert c.taken == len(seen) and c.taken + c.dropped == n
    assert seen == sorted(set(seen))  # increasing: never an old frame, never twice


def test_capture_thread_reads_a_video_file_into_the_slot(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 200.0, (64, 48))
    for i in range(20):
        w.write(np.full((48, 64, 3), 10 * i, np.uint8))
    w.release()
    slot = LatestFrameSlot()
    clock = Clock()
    clock.t = 5.0
    cap = CaptureThread(open_source(str(path)), slot, clock, video_latency_s=0.1).start()
    frames = []
    while True:
        f = slot.wait(2.0)
        if f is None and slot.closed:
            break
        if f is not None:
            frames.append(f)
    cap.stop()
    c = slot.counts()
    assert c.received == 20 and c.taken + c.dropped == 20
    assert all(f.image.shape == (48, 64) and f.image.dtype == np.uint8 for f in frames)
    assert all(f.t_capture_s == pytest.approx(4.9) and f.latency_s == pytest.approx(0.1)
               for f in frames)  # fmt: skip
    assert [f.seq for f in frames] == sorted({f.seq for f in frames})


def test_sources_are_checked() -> None:
    with pytest.raises(ValueError, match="no such video file"):
        open_source("/nonexistent/clip.avi")
    with pytest.raises(ValueError, match=r"image: expected"):
        to_gray(np.zeros((2, 2, 2), np.uint8))
