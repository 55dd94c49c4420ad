"""The shared-memory video ring between the simulator's process and the flight's: frames in
order with their sequence numbers and times, drops counted when the reader is late, the
simulated clock read the same on both sides, and a reader that blocks without polling."""

from __future__ import annotations

import os
import struct
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from cfvision.camera import ring as ring_module
from cfvision.camera.capture import CaptureThread
from cfvision.camera.ring import (
    CLOCK_STALE_S,
    FrameRing,
    RingClock,
    RingReader,
    RingSource,
    notify,
    notify_pair,
)
from cfvision.camera.slot import LatestFrameSlot

SHAPE = (8, 12)


def image(value: int) -> np.ndarray:
    return np.full(SHAPE, value % 256, dtype=np.uint8)


@pytest.fixture
def ring() -> Iterator[FrameRing]:
    r = FrameRing.create(4, 3 * SHAPE[0] * SHAPE[1])
    yield r
    r.close()


def test_frames_come_in_order_with_their_sequence_numbers_and_times(ring: FrameRing) -> None:
    # the reading side maps the memory by its descriptor, as the other process does
    other = FrameRing.attach(os.dup(ring.fd))
    reader = RingReader(other)
    assert reader.next_frame() is None  # nothing written yet
    for k in range(1, 4):
        assert ring.write(image(k), t_capture_s=0.1 * k, t_delivery_s=0.1 * k + 0.1) == k
    got = [reader.next_frame() for _ in range(3)]
    assert [f.seq for f in got if f is not None] == [1, 2, 3]
    for k, frame in enumerate(got, start=1):
        assert frame is not None
        assert (frame.image == k).all() and frame.image.shape == SHAPE
        assert frame.t_capture_s == pytest.approx(0.1 * k)
        assert frame.t_delivery_s - frame.t_capture_s == pytest.approx(0.1)
        # written on this machine's monotonic clock, the one both processes share
        assert 0.0 <= time.monotonic() - frame.t_write_mono_s < 5.0
    assert reader.next_frame() is None
    assert reader.counts().written == 3 and reader.counts().read == 3
    assert reader.counts().dropped == 0
    other.close()


def test_a_late_reader_sees_the_gap_and_counts_the_overwritten_frames(ring: FrameRing) -> None:
    reader = RingReader(ring)
    ring.write(image(1), 0.0, 0.1)
    assert reader.next_frame() is not None
    for k in range(2, 12):  # ten more into four slots: the six oldest are overwritten
        ring.write(image(k), 0.1 * k, 0.1 * k + 0.1)
    got = []
    while (frame := reader.next_frame()) is not None:
        got.append(frame.seq)
    assert got == [8, 9, 10, 11]  # the four the ring still holds, oldest first
    counts = reader.counts()
    assert counts.dropped == 6 and counts.read == 5 and counts.written == 11
    assert counts.written == counts.read + counts.dropped


def test_a_slot_the_writer_has_started_on_is_a_drop_not_a_torn_frame(ring: FrameRing) -> None:
    ring.write(image(1), 0.0, 0.1)
    # the writer's first step on this slot again (frame 1 + slots): its number before the
    # pixels, the old frame's number still after them
    struct.pack_into("<Q", ring._buf, ring._slot_offset(1), 1 + ring.slots)
    assert ring.read_slot(1) is None
    reader = RingReader(ring)
    assert reader.next_frame() is None
    assert reader.counts().dropped == 1 and reader.counts().read == 0


def test_a_frame_larger_than_a_slot_is_refused_and_odd_shapes_come_through(
    ring: FrameRing,
) -> None:
    with pytest.raises(ValueError, match=r"image: .* bytes, a slot holds"):
        ring.write(np.zeros((100, 100), np.uint8), 0.0, 0.0)
    reader = RingReader(ring)
    color = np.arange(SHAPE[0] * SHAPE[1] * 3, dtype=np.uint8).reshape(*SHAPE, 3)
    ring.write(color, 0.0, 0.0)
    ring.write(np.zeros((0, SHAPE[1]), np.uint8), 0.0, 0.0)  # a frame that never arrived
    first, second = reader.next_frame(), reader.next_frame()
    assert first is not None and second is not None
    assert (first.image == color).all()
    assert second.image.shape == (0, SHAPE[1])


def test_the_ring_refuses_a_bad_size() -> None:
    with pytest.raises(ValueError, match="slots: must be 2"):
        FrameRing.create(1, 100)
    with pytest.raises(ValueError, match="capacity: must be positive"):
        FrameRing.create(4, 0)


def test_the_clock_reads_the_writer_s_simulated_time(ring: FrameRing) -> None:
    clock = RingClock(ring)
    assert clock.now_s() == 0.0  # not started
    origin = time.monotonic() - 10.0
    ring.publish_clock(origin, 2.0, 100.0, 0.02)  # 10 s since start, 2 s slower
    assert clock.now_s() == pytest.approx(8.0, abs=0.05)
    ring.publish_clock(origin, 2.0, 5.0, 0.02)  # the world is behind: no further than it
    assert clock.now_s() == pytest.approx(8.0, abs=0.05)  # and never backwards
    ring.publish_clock(origin - 1.0, 2.0, 100.0, 0.02)
    assert clock.now_s() == pytest.approx(9.0, abs=0.05)


def test_the_clock_runs_on_when_the_writer_stops_publishing(
    ring: FrameRing, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A simulator that died holds no clock back: the flight's timeouts still run out."""
    clock = RingClock(ring)
    origin = time.monotonic() - 10.0
    ring.publish_clock(origin, 0.0, 5.0, 0.02)  # the world at 5 s, and then no more
    assert clock.now_s() == pytest.approx(5.02, abs=1e-6)
    later = time.monotonic() + CLOCK_STALE_S + 0.1
    monkeypatch.setattr(ring_module.time, "monotonic", lambda: later)
    assert clock.now_s() == pytest.approx(later - origin, abs=1e-6)


def test_no_frame_arrives_before_it_was_delivered(ring: FrameRing) -> None:
    """A publication of the clock that came late holds the reader's clock back; a frame's
    delivery time moves it on (the writer had reached that time)."""
    writer_end, reader_end = notify_pair()
    clock = RingClock(ring)
    origin = time.monotonic() - 10.0
    ring.publish_clock(origin, 0.0, 5.0, 0.02)  # the world at 5 s, as last published
    ring.write(image(1), t_capture_s=5.0, t_delivery_s=5.1)
    source = RingSource(ring, reader_end, 1 / 30, clock=clock)
    assert source.read() is not None
    assert clock.now_s() >= 5.1
    writer_end.close()
    reader_end.close()


def test_the_source_blocks_until_a_frame_and_stamps_its_exposure(ring: FrameRing) -> None:
    writer_end, reader_end = notify_pair()
    alive = threading.Event()
    alive.set()
    source = RingSource(ring, reader_end, 1 / 30, alive=alive.is_set)
    origin = time.monotonic()
    ring.publish_clock(origin, 0.0, 1e9, 0.02)
    slot = LatestFrameSlot()
    capture = CaptureThread(source, slot, RingClock(ring), source_stamps=True).start()

    def write_later() -> None:
        for k in range(1, 4):
            time.sleep(0.05)
            ring.write(image(k), t_capture_s=time.monotonic() - origin - 0.1, t_delivery_s=0.0)
            notify(writer_end)

    writer = threading.Thread(target=write_later)
    writer.start()
    frames = []
    deadline = time.monotonic() + 5.0
    while len(frames) < 3 and time.monotonic() < deadline:
        frame = slot.wait(0.5)
        if frame is not None:
            frames.append(frame)
    writer.join()
    assert [int(f.image[0, 0]) for f in frames] == [1, 2, 3]
    for f in frames:
        # exposure as the writer stamped it; arrival on the same clock, after it
        assert f.latency_s == pytest.approx(0.1, abs=0.05)
    alive.clear()  # the writer's process is gone: the stream ends, the slot closes
    deadline = time.monotonic() + 5.0
    while not slot.closed and time.monotonic() < deadline:
        time.sleep(0.02)
    assert slot.closed
    capture.stop()
    assert source.counts().read == 3 and source.counts().dropped == 0
    writer_end.close()
    reader_end.close()


def test_interrupt_ends_a_blocked_read(ring: FrameRing) -> None:
    writer_end, reader_end = notify_pair()
    source = RingSource(ring, reader_end, 1 / 30)
    got: list[object] = []
    reading = threading.Thread(target=lambda: got.append(source.read()))
    reading.start()
    time.sleep(0.15)
    assert reading.is_alive()  # nothing written: it waits
    source.interrupt()
    reading.join(2.0)
    assert not reading.is_alive() and got == [None]
    writer_end.close()
    reader_end.close()
