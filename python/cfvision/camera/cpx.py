"""The AI-deck's image stream on the wire: CPX packets over TCP, and the image header.

What the GAP8 streamer of bitcraze/aideck-gap8-examples (examples/other/wifi-img-streamer)
sends to a WiFi host, as its ESP32 forwards it (lib/cpx/src/cpx.c, lib/cpx/inc/cpx.h):

- every CPX packet is `uint16 length` (little-endian; counts the 2 route bytes and the data),
  then the route: byte 0 = destination (bits 0-2) | source (bits 3-5) | last packet (bit 6),
  byte 1 = function (bits 0-5) | version (bits 6-7), then `length - 2` data bytes, at most
  MTU - 2 = 1020 of them (the ESP32's WiFi transport has the same 1022-byte MTU:
  bitcraze/aideck-esp-firmware, main/wifi.h);
- an image starts with a packet holding only the 11-byte header `<BHHBBI`: magic 0xBC, width,
  height, depth (bytes per pixel), format (0 raw Bayer, 1 JPEG), size (bytes of image data);
- its `size` bytes follow in as many packets as it takes (full ones, then the rest).

Pure framing: no sockets, no OpenCV. The server's encoder (`image_packets`) and the client's
parser (`ImageAssembler`) share it, so a round trip checks both against one description.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

# cpx.h: targets and functions; version 0 is the only one there is.
TARGET_STM32 = 1
TARGET_ESP32 = 2
TARGET_WIFI_HOST = 3
TARGET_GAP8 = 4
FUNCTION_CONSOLE = 2
FUNCTION_APP = 5
CPX_VERSION = 0

ROUTE_BYTES = 2
LENGTH_BYTES = 2
MTU = 1022  # com.h (GAP8) and wifi.h (ESP32): a packet, route included
MAX_DATA = MTU - ROUTE_BYTES

IMAGE_MAGIC = 0xBC
IMAGE_HEADER = struct.Struct("<BHHBBI")
FORMAT_RAW = 0
FORMAT_JPEG = 1
FORMATS = {"raw": FORMAT_RAW, "jpeg": FORMAT_JPEG}

# Sanity caps for a header read off the wire: the deck's sensor is 324 x 244; anything far
# beyond is a corrupt header, not an image worth waiting megabytes for.
MAX_SIDE_PX = 4096
MAX_IMAGE_BYTES = 16 * 1024 * 1024


@dataclass(frozen=True)
class CpxRoute:
    destination: int
    source: int
    function: int
    last_packet: bool = True
    version: int = CPX_VERSION

    def pack(self) -> bytes:
        b0 = (self.destination & 0x7) | ((self.source & 0x7) << 3) | (int(self.last_packet) << 6)
        b1 = (self.function & 0x3F) | ((self.version & 0x3) << 6)
        return bytes((b0, b1))

    @classmethod
    def unpack(cls, two: bytes) -> CpxRoute:
        b0, b1 = two[0], two[1]
        return cls(
            destination=b0 & 0x7,
            source=(b0 >> 3) & 0x7,
            function=b1 & 0x3F,
            last_packet=bool(b0 & 0x40),
            version=(b1 >> 6) & 0x3,
        )


# What the streamer sends: GAP8 to the WiFi host, its application function.
STREAM_ROUTE = CpxRoute(TARGET_WIFI_HOST, TARGET_GAP8, FUNCTION_APP)


@dataclass(frozen=True)
class ImageHeader:
    width: int
    height: int
    depth: int
    format: int
    size: int

    def pack(self) -> bytes:
        return IMAGE_HEADER.pack(
            IMAGE_MAGIC, self.width, self.height, self.depth, self.format, self.size
        )

    def problem(self) -> str:
        """Why this header cannot be an image ("" if it can)."""
        if self.format not in (FORMAT_RAW, FORMAT_JPEG):
            return f"unknown image format {self.format}"
        if not (0 < self.width <= MAX_SIDE_PX and 0 < self.height <= MAX_SIDE_PX):
            return f"image size {self.width} x {self.height} out of range"
        if self.depth != 1:
            return f"depth {self.depth} (the deck sends 1 byte per pixel)"
        if not 0 < self.size <= MAX_IMAGE_BYTES:
            return f"image of {self.size} bytes"
        if self.format == FORMAT_RAW and self.size != self.width * self.height * self.depth:
            return f"raw image of {self.size} bytes for {self.width} x {self.height}"
        return ""


def packet(data: bytes, route: CpxRoute = STREAM_ROUTE) -> bytes:
    """One CPX packet as the ESP32 puts it on TCP: length, route, data."""
    if len(data) > MAX_DATA:
        raise ValueError(f"cpx: {len(data)} data bytes > {MAX_DATA} per packet")
    return struct.pack("<H", len(data) + ROUTE_BYTES) + route.pack() + data


def image_packets(header: ImageHeader, payload: bytes, chunk: int = MAX_DATA) -> Iterator[bytes]:
    """The packets of one image: its header, then the payload in `chunk`-byte pieces."""
    if not 0 < chunk <= MAX_DATA:
        raise ValueError(f"chunk: expected 1..{MAX_DATA}, got {chunk}")
    yield packet(header.pack())
    for offset in range(0, len(payload), chunk):
        yield packet(payload[offset : offset + chunk])


@dataclass(frozen=True)
class StreamImage:
    """One reassembled image: its header and `size` bytes of raw pixels or JPEG."""

    header: ImageHeader
    payload: bytes


@dataclass
class PacketCounts:
    """What the parser met besides whole images (each a packet or an image skipped)."""

    packets: int = 0
    images: int = 0
    bad_length: int = 0  # a length below the route's 2 bytes or above the MTU
    bad_header: int = 0  # an image header that cannot be (size, format, depth)
    not_image: int = 0  # application data where an image header was due (bad magic)
    other_function: int = 0  # console prints and the like, not the image stream
    truncated: int = 0  # an image cut short by the next header or the stream's end
    overrun: int = 0  # more data than the header announced
    problems: list[str] = field(default_factory=list)  # the first few, for the summary

    PROBLEMS_KEPT = 5

    def note(self, kind: str, detail: str) -> None:
        setattr(self, kind, getattr(self, kind) + 1)
        if len(self.problems) < self.PROBLEMS_KEPT:
            self.problems.append(detail)

    @property
    def skipped(self) -> int:
        return self.bad_length + self.bad_header + self.not_image + self.truncated + self.overrun

    def as_dict(self) -> dict[str, object]:
        return {
            "packets": self.packets,
            "images": self.images,
            "skipped": self.skipped,
            "bad_length": self.bad_length,
            "bad_header": self.bad_header,
            "not_image": self.not_image,
            "other_function": self.other_function,
            "truncated": self.truncated,
            "overrun": self.overrun,
            "problems": list(self.problems),
        }


class ImageAssembler:
    """Bytes off the TCP stream in (`feed`), whole images out (`images`); anything malformed
    is counted in `counts` and skipped, never raised. Keeps partial packets between feeds."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._header: ImageHeader | None = None
        self._data = bytearray()
        self._ready: list[StreamImage] = []
        self._skipping = False
        self._resyncing = False
        self.counts = PacketCounts()

    def feed(self, data: bytes) -> None:
        self._buf.extend(data)
        while len(self._buf) >= LENGTH_BYTES:
            (length,) = struct.unpack_from("<H", self._buf)
            if length < ROUTE_BYTES or length > MTU:
                # A length no deck sends: the framing is lost here. Slide on a byte at a time
                # to the next plausible length (one count per such run); garbage costs
                # counts, never an exception.
                if not self._resyncing:
                    self.counts.note("bad_length", f"packet length {length}")
                self._resyncing = True
                del self._buf[:1]
                continue
            end = LENGTH_BYTES + length
            if len(self._buf) < end:
                return
            route = CpxRoute.unpack(bytes(self._buf[LENGTH_BYTES : LENGTH_BYTES + ROUTE_BYTES]))
            body = bytes(self._buf[LENGTH_BYTES + ROUTE_BYTES : end])
            del self._buf[:end]
            self._resyncing = False
            self.counts.packets += 1
            self._packet(route, body)

    def _packet(self, route: CpxRoute, body: bytes) -> None:
        if route.function != FUNCTION_APP:
            self.counts.other_function += 1
            return
        # An 11-byte packet starting 0xBC is a header, unless it is exactly what the image in
        # progress still lacks (its last piece may look like one).
        completes = self._header is not None and len(self._data) + len(body) == self._header.size
        if len(body) == IMAGE_HEADER.size and body[0] == IMAGE_MAGIC and not completes:
            if self._header is not None:
                got, want = len(self._data), self._header.size
                self.counts.note("truncated", f"image cut short at {got} of {want} bytes")
            self._start(body)
            return
        if self._header is None:
            if self._skipping:  # the data of an image whose header was bad
                return
            self.counts.note("not_image", f"{len(body)}-byte packet where an image header was due")
            return
        self._data.extend(body)
        if len(self._data) > self._header.size:
            got, want = len(self._data), self._header.size
            self.counts.note("overrun", f"{got} bytes for an image of {want}")
            self._header = None
            self._data.clear()
        elif len(self._data) == self._header.size:
            self._ready.append(StreamImage(self._header, bytes(self._data)))
            self.counts.images += 1
            self._header = None
            self._data.clear()

    def _start(self, body: bytes) -> None:
        _, width, height, depth, fmt, size = IMAGE_HEADER.unpack(body)
        header = ImageHeader(width, height, depth, fmt, size)
        problem = header.problem()
        self._data.clear()
        # its data packets follow: skipped with it (one count), up to the next header
        self._skipping = bool(problem)
        self._header = None if problem else header
        if problem:
            self.counts.note("bad_header", f"image header: {problem}")

    def end(self) -> None:
        """The stream ended: an image or packet still incomplete is a truncated one."""
        if self._header is not None or self._buf:
            self.counts.note("truncated", "stream ended inside an image")
        self._header = None
        self._skipping = False
        self._data.clear()
        self._buf.clear()

    def images(self) -> list[StreamImage]:
        """The images completed since the last call, oldest first."""
        out, self._ready = self._ready, []
        return out
