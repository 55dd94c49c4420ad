"""A video link between processes: a ring of frame slots in shared memory, written by the
simulator's process as its camera delivers, read by the ground station as a receiver's frames.

The memory is an anonymous file (Linux `memfd_create`; elsewhere an unlinked temporary file)
that the writer's process is handed by descriptor: nothing has a name to leak when either
side is killed, and the kernel frees it when the last mapping goes.

Layout: a header (the count of frames written, the simulated clock's origin) and `slots`
slots, each a small header (its frame's sequence number, written before and after the
pixels as a seqlock, the capture and delivery times, the image's shape) and the pixels. The
writer never waits: frame `seq` goes to slot `(seq - 1) % slots`, over whatever was there. The
reader takes frames in order; one overwritten before it got to it is a gap in the sequence,
counted as dropped, as a receiver's buffer loses frames an application does not read in
time.

Times: the writer stamps each frame with its exposure and delivery times on the simulated
clock, and publishes that clock as an origin on `time.monotonic()` less the time simulated
time has slowed down by, and the world's own time (`RingClock`). `time.monotonic()` is
CLOCK_MONOTONIC on Linux, one clock for every process of the machine, so both sides read the
same simulated time.

A datagram socket pair carries one byte per frame written, to wake the reader without
polling; a full socket drops the byte, not the frame (the header says what was written).
"""

from __future__ import annotations

import contextlib
import mmap
import os
import select
import socket
import struct
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]

MAGIC = 0xCF51DE0
# magic, slots, capacity (bytes of pixels per slot), pad, frames written, clock generation,
# clock origin (monotonic s), slowdown (s), world time (s), max lag (s), published (monotonic s)
_HEADER = struct.Struct("<IIIIQQddddd")
HEADER_BYTES = 128
_OFF_WRITTEN = 16
_OFF_CLOCK = 24
_CLOCK = struct.Struct("<Qddddd")
# A world time published longer ago than this no longer holds the clock back: the writer's
# process is gone or stopped, and the reader's time must go on (its timeouts, its link's
# staleness) as a real vehicle's would.
CLOCK_STALE_S = 0.5
# seq before the pixels, seq after, t_capture, t_delivery (simulated s), t_write (monotonic s),
# ndim, three dimensions, corrupt flag
_SLOT = struct.Struct("<QQdddIIIII")
SLOT_HEADER_BYTES = 64
MAX_SLOTS = 64


@dataclass(frozen=True)
class RingFrame:
    """One frame as read from the ring: its sequence number (1, 2, ... as written), its
    exposure and delivery times (simulated s) and when it was written (monotonic s)."""

    image: U8
    seq: int
    t_capture_s: float
    t_delivery_s: float
    t_write_mono_s: float


@dataclass(frozen=True)
class RingCounts:
    written: int  # frames the writer put in the ring
    read: int  # frames the reader got
    dropped: int  # overwritten before the reader got to them


def _anonymous_file(size: int) -> int:
    """A descriptor of `size` bytes of shared memory with no name."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("cfvision-video", 0)
    else:  # not Linux: an unlinked temporary file, the same once mapped
        fd, path = tempfile.mkstemp(prefix="cfvision-video-")
        os.unlink(path)
    os.ftruncate(fd, size)
    return fd


def ring_bytes(slots: int, capacity: int) -> int:
    return HEADER_BYTES + slots * (SLOT_HEADER_BYTES + capacity)


class FrameRing:
    """The shared memory of the ring, either side. `create` makes it (its `fd` is what the
    other process is handed); `attach(fd)` maps one made elsewhere."""

    def __init__(self, fd: int, *, owner: bool, size: int = 0) -> None:
        """`fd` -1: memory of this process alone (`size` bytes, `create(..., private=True)`)."""
        self.fd = fd
        if fd >= 0:
            size = os.fstat(fd).st_size
        if size < HEADER_BYTES:
            raise ValueError(f"ring: {size} bytes is too small for a ring")
        self._mm = mmap.mmap(fd, size)
        self._buf = memoryview(self._mm)
        if not owner:
            magic, slots, capacity, *_ = _HEADER.unpack_from(self._buf, 0)
            if magic != MAGIC:
                raise ValueError("ring: not a frame ring")
            if size < ring_bytes(slots, capacity):
                raise ValueError(f"ring: {size} bytes is too small for {slots} slots")
        else:
            slots, capacity = self._read_layout()
        self.slots = int(slots)
        self.capacity = int(capacity)
        self._closed = False
        self._written_at_close = 0

    def _read_layout(self) -> tuple[int, int]:
        _, slots, capacity, *_ = _HEADER.unpack_from(self._buf, 0)
        return int(slots), int(capacity)

    @classmethod
    def create(cls, slots: int, capacity: int, *, private: bool = False) -> FrameRing:
        """A new ring of `slots` slots of `capacity` bytes of pixels each; `private`: in
        this process's memory alone (no file, so no file size limit applies to it)."""
        if not 2 <= slots <= MAX_SLOTS:
            raise ValueError(f"slots: must be 2..{MAX_SLOTS}, got {slots}")
        if capacity <= 0:
            raise ValueError(f"capacity: must be positive, got {capacity}")
        size = ring_bytes(slots, capacity)
        if private:
            ring = cls(-1, owner=True, size=size)
            ring._init_header(slots, capacity)
            return ring
        fd = _anonymous_file(size)
        mm = mmap.mmap(fd, size)
        _HEADER.pack_into(mm, 0, MAGIC, slots, capacity, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
        mm.close()
        return cls(fd, owner=True)

    def _init_header(self, slots: int, capacity: int) -> None:
        _HEADER.pack_into(self._buf, 0, MAGIC, slots, capacity, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.slots, self.capacity = slots, capacity

    @classmethod
    def attach(cls, fd: int) -> FrameRing:
        return cls(fd, owner=False)

    def _slot_offset(self, seq: int) -> int:
        return HEADER_BYTES + ((seq - 1) % self.slots) * (SLOT_HEADER_BYTES + self.capacity)

    @property
    def written(self) -> int:
        """Frames written so far (the count at `close` once closed)."""
        if self._closed:
            return self._written_at_close
        (n,) = struct.unpack_from("<Q", self._buf, _OFF_WRITTEN)
        return int(n)

    # --- the writer -------------------------------------------------------------------------
    def write(self, image: U8, t_capture_s: float, t_delivery_s: float) -> int:
        """Puts `image` in the next slot, over what was there; returns its sequence number.
        An image larger than a slot is refused (ValueError): the ring is sized for the
        camera's largest frame."""
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.nbytes > self.capacity:
            raise ValueError(f"image: {image.nbytes} bytes, a slot holds {self.capacity}")
        if image.ndim > 3:
            raise ValueError(f"image: at most 3 dimensions, got {image.shape}")
        seq = self.written + 1
        off = self._slot_offset(seq)
        shape = (*image.shape, 0, 0, 0)[:3]
        # seqlock: `seq` first (a reader of the old frame sees it changed), pixels, then `seq`
        # again (the frame is whole)
        struct.pack_into("<Q", self._buf, off, seq)
        data = off + SLOT_HEADER_BYTES
        self._buf[data : data + image.nbytes] = image.reshape(-1).data
        struct.pack_into(
            "<dddIIIII",
            self._buf,
            off + 16,
            t_capture_s,
            t_delivery_s,
            time.monotonic(),
            image.ndim,
            *shape,
            0,
        )
        struct.pack_into("<Q", self._buf, off + 8, seq)
        struct.pack_into("<Q", self._buf, _OFF_WRITTEN, seq)
        return seq

    def publish_clock(
        self, origin_mono_s: float, slowdown_s: float, world_s: float, max_lag_s: float
    ) -> None:
        """The simulated clock, for the reader's `RingClock` (a seqlock of its own)."""
        (gen,) = struct.unpack_from("<Q", self._buf, _OFF_CLOCK)
        struct.pack_into("<Q", self._buf, _OFF_CLOCK, gen + 1)
        struct.pack_into(
            "<ddddd",
            self._buf,
            _OFF_CLOCK + 8,
            origin_mono_s,
            slowdown_s,
            world_s,
            max_lag_s,
            time.monotonic(),
        )
        struct.pack_into("<Q", self._buf, _OFF_CLOCK, gen + 2)

    # --- the reader -------------------------------------------------------------------------
    def clock(self) -> tuple[float, float, float, float, float]:
        """(origin on time.monotonic, slowdown, world time, max lag, when it was published on
        time.monotonic), as last published."""
        while True:
            gen, *values = _CLOCK.unpack_from(self._buf, _OFF_CLOCK)
            (again,) = struct.unpack_from("<Q", self._buf, _OFF_CLOCK)
            if gen == again and gen % 2 == 0:
                origin, slowdown, world, lag, published = values
                return origin, slowdown, world, lag, published

    def read_slot(self, seq: int) -> RingFrame | None:
        """Frame `seq` if its slot still holds it whole, else None (overwritten meanwhile)."""
        off = self._slot_offset(seq)
        _, end, t_cap, t_del, t_write, ndim, d0, d1, d2, _ = _SLOT.unpack_from(self._buf, off)
        if end != seq:
            return None
        shape = (d0, d1, d2)[:ndim]
        n = int(np.prod(shape)) if ndim else 0
        data = off + SLOT_HEADER_BYTES
        image = np.frombuffer(self._buf[data : data + n], dtype=np.uint8).reshape(shape).copy()
        (begin,) = struct.unpack_from("<Q", self._buf, off)
        if begin != seq:  # the writer started on this slot while it was copied
            return None
        return RingFrame(image, seq, t_cap, t_del, t_write)

    def close(self) -> None:
        if self._closed:
            return
        self._written_at_close = self.written
        self._closed = True
        with contextlib.suppress(BufferError):  # a frame view still alive: the GC frees it
            self._buf.release()
            self._mm.close()
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self.fd)


class RingReader:
    """Takes the ring's frames in order, counting those overwritten before it got to them."""

    def __init__(self, ring: FrameRing) -> None:
        self.ring = ring
        self._last = 0
        self.read_count = 0
        self.dropped = 0

    def next_frame(self) -> RingFrame | None:
        """The oldest frame not yet read that the ring still holds, or None if none is new."""
        while True:
            head = self.ring.written
            if head <= self._last:
                return None
            want = self._last + 1
            oldest = head - self.ring.slots + 1
            if want < oldest:
                self.dropped += oldest - want
                want = oldest
            frame = self.ring.read_slot(want)
            self._last = want
            if frame is None:  # lapped while it was read: lost like the others
                self.dropped += 1
                continue
            self.read_count += 1
            return frame

    def counts(self) -> RingCounts:
        return RingCounts(self.ring.written, self.read_count, self.dropped)


def notify_pair() -> tuple[socket.socket, socket.socket]:
    """(the writer's end, the reader's end) of the wake-up datagrams."""
    writer, reader = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    reader.setblocking(False)
    return writer, reader


def notify(sock: socket.socket) -> None:
    """One wake-up, never waiting: a reader that is behind has the header to go by."""
    with contextlib.suppress(BlockingIOError, InterruptedError, ConnectionRefusedError):
        sock.send(b"\x01", socket.MSG_DONTWAIT)


class RingClock:
    """The simulated clock as the writer publishes it: `time.monotonic()` less its origin and
    slowdown, never more than the max lag ahead of the world, never backwards (the same reading
    as the writer's own clock, `sim.drivers.simulator.SimClock`). Once the world time is
    CLOCK_STALE_S old it runs on with the wall clock (the simulator is gone: so is the
    vehicle, and the flight must notice)."""

    def __init__(self, ring: FrameRing) -> None:
        self._ring = ring
        self._last = 0.0
        self._lock = threading.Lock()

    def now_s(self) -> float:
        origin, slowdown, world, lag, published = self._ring.clock()
        if origin == 0.0:
            return 0.0
        now = time.monotonic()
        t = now - origin - slowdown
        if now - published < CLOCK_STALE_S:
            t = min(t, world + lag)
        with self._lock:
            t = max(t, self._last)
            self._last = t
            return t

    def observe(self, t_s: float) -> None:
        """A time the writer has reached (a frame's delivery): this clock is past it from now
        on, whatever the last publication said (one that came a little late holds it back)."""
        with self._lock:
            self._last = max(self._last, t_s)


class RingSource:
    """The ring as a `camera.capture.FrameSource`: `read` blocks until the next frame, and
    `last_capture_s` is that frame's exposure time on the simulated clock (what the camera
    knows). `read` gives None once `alive()` is false (the writer's process is gone) or after
    `interrupt`."""

    description = "simulator video ring"

    def __init__(
        self,
        ring: FrameRing,
        wake: socket.socket,
        frame_period_s: float,
        alive: Callable[[], bool] = lambda: True,
        clock: RingClock | None = None,
    ) -> None:
        """`clock`: the reader's clock, told each frame's delivery time so that no frame arrives
        before it was delivered."""
        self._reader = RingReader(ring)
        self._clock = clock
        self._wake = wake
        self._period_s = frame_period_s
        self._alive = alive
        self._interrupted = threading.Event()
        self.last_capture_s: float | None = None
        self.last_frame: RingFrame | None = None

    @property
    def finite(self) -> bool:
        return False

    def frame_period_s(self) -> float:
        return self._period_s

    def read(self) -> U8 | None:
        while not self._interrupted.is_set():
            frame = self._reader.next_frame()
            if frame is not None:
                if self._clock is not None:
                    self._clock.observe(frame.t_delivery_s)
                self.last_capture_s = frame.t_capture_s
                self.last_frame = frame
                return frame.image
            if not self._alive():
                return None
            # select releases the GIL: no polling of the header while nothing was written
            with contextlib.suppress(OSError, ValueError):
                ready, _, _ = select.select([self._wake], [], [], 0.1)
                if ready:
                    while True:
                        try:
                            self._wake.recv(4096)
                        except (BlockingIOError, InterruptedError):
                            break
        return None

    def interrupt(self) -> None:
        """Ends a blocked `read` (the flight is over)."""
        self._interrupted.set()

    def counts(self) -> RingCounts:
        return self._reader.counts()

    def release(self) -> None:
        self._interrupted.set()
