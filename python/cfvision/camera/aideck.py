"""The AI-deck's camera over WiFi as a capture source: `--camera aideck://HOST[:PORT]`.

The deck's GAP8 streams CPX image packets over TCP (`camera.cpx`); `AideckSource` reassembles
them, debayers a raw frame or decodes a JPEG one to gray, and stamps when each image's last
byte arrived (time.monotonic) so that `CaptureThread` can put the frame's arrival on the
mission clock at that instant, not after the decode. It also keeps what the stream did (frames,
gaps, measured rate, packets skipped) for the flight's summary (`stream_stats`).

A dropped connection is a camera that ended: `read` returns None from then on and `finite`
turns true, so the capture thread stops at once and the mission lands for want of frames, as it
does when any camera ends; `stream_stats()["ended"]` says why.

The URL: `aideck://HOST[:PORT][?bayer=BG|GB|RG|GR|gray&fps=N]`. PORT defaults to 5000 (the
port of the deck's streamer examples); `bayer` names the raw frames' pattern in OpenCV's terms
(BG, what bitcraze's viewer uses for the colour deck; gray: a monochrome sensor, pixels used as
they come); `fps` the nominal rate, against which gaps are counted (default: the median
interval measured).
"""

from __future__ import annotations

import itertools
import logging
import math
import socket
import statistics
import time
import urllib.parse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.camera.cpx import FORMAT_JPEG, FORMAT_RAW, ImageAssembler, StreamImage

log = logging.getLogger(__name__)

U8 = npt.NDArray[np.uint8]

SCHEME = "aideck"
DEFAULT_PORT = 5000
CONNECT_TIMEOUT_S = 3.0
# A read gives up after this long without a whole image (the capture thread reads again):
# long enough for a slow WiFi frame, short enough that a stall never hangs the thread.
READ_TIMEOUT_S = 0.5
RECV_BYTES = 65536
# A gap is an interval between images longer than this many nominal periods.
GAP_PERIODS = 2.0

# OpenCV names a Bayer pattern by the second row's second and third pixels, so its "BG" is a
# sensor whose top-left 2x2 is R G / G B.
BAYER_CODES = {
    "BG": cv2.COLOR_BayerBG2GRAY,
    "GB": cv2.COLOR_BayerGB2GRAY,
    "RG": cv2.COLOR_BayerRG2GRAY,
    "GR": cv2.COLOR_BayerGR2GRAY,
}
GRAY = "gray"


@dataclass(frozen=True)
class AideckUrl:
    host: str
    port: int = DEFAULT_PORT
    bayer: str = "BG"
    fps: float = 0.0  # 0: not given

    def __str__(self) -> str:
        return f"{SCHEME}://{self.host}:{self.port}"

    @classmethod
    def parse(cls, spec: str) -> AideckUrl:
        """`aideck://HOST[:PORT][?bayer=..&fps=..]`; ValueError naming the URL otherwise."""
        text = spec.strip()
        parts = urllib.parse.urlsplit(text)
        if parts.scheme != SCHEME:
            raise ValueError(f"camera: {spec!r} is not an {SCHEME}:// URL")
        try:
            port = parts.port
        except ValueError:
            raise ValueError(f"camera: {spec!r}: the port must be 1..65535") from None
        host = parts.hostname or ""
        if not host:
            raise ValueError(f"camera: {spec!r}: no host (aideck://HOST[:PORT])")
        if parts.path not in ("", "/"):
            raise ValueError(f"camera: {spec!r}: unexpected path {parts.path!r}")
        if port == 0:
            raise ValueError(f"camera: {spec!r}: the port must be 1..65535")
        query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
        unknown = sorted(set(query) - {"bayer", "fps"})
        if unknown:
            raise ValueError(f"camera: {spec!r}: unknown option {unknown[0]!r} (bayer, fps)")
        bayer = query.get("bayer", ["BG"])[-1]
        bayer = GRAY if bayer.lower() == GRAY else bayer.upper()
        if bayer != GRAY and bayer not in BAYER_CODES:
            raise ValueError(
                f"camera: {spec!r}: bayer must be one of BG, GB, RG, GR or gray, got {bayer!r}"
            )
        fps = 0.0
        if "fps" in query:
            try:
                fps = float(query["fps"][-1])
            except ValueError:
                fps = math.nan
            if not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
                raise ValueError(f"camera: {spec!r}: fps must be a number in (0, 1000]")
        return cls(host, DEFAULT_PORT if port is None else port, bayer, fps)


def is_aideck_spec(spec: object) -> bool:
    return isinstance(spec, str) and spec.strip().lower().startswith(f"{SCHEME}://")


def stream_rate(arrivals_s: Sequence[float], nominal_period_s: float = 0.0) -> dict[str, Any]:
    """Frames, measured fps and gaps (intervals > GAP_PERIODS periods; the period is the
    nominal one if given, else the median interval) of a stream's arrival times."""
    n = len(arrivals_s)
    out: dict[str, Any] = {
        "frames": n,
        "fps_measured": None,
        "period_s": nominal_period_s or None,
        "gaps": 0,
        "longest_gap_s": None,
    }
    if n < 2:
        return out
    intervals = [b - a for a, b in itertools.pairwise(arrivals_s)]
    span = arrivals_s[-1] - arrivals_s[0]
    period = nominal_period_s if nominal_period_s > 0.0 else statistics.median(intervals)
    out["fps_measured"] = (n - 1) / span if span > 0.0 else None
    out["period_s"] = period
    out["gaps"] = sum(1 for dt in intervals if dt > GAP_PERIODS * period)
    out["longest_gap_s"] = max(intervals)
    return out


class AideckSource:
    """The AI-deck's WiFi image stream as a `FrameSource` (gray frames)."""

    def __init__(
        self,
        spec: str | AideckUrl,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        read_timeout_s: float = READ_TIMEOUT_S,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = spec if isinstance(spec, AideckUrl) else AideckUrl.parse(spec)
        self.description = f"AI-deck {self.url}"
        self._now = now
        try:
            self._sock = socket.create_connection(
                (self.url.host, self.url.port), timeout=connect_timeout_s
            )
        except TimeoutError:
            raise ValueError(
                f"camera: cannot connect to {self.url}: no answer in {connect_timeout_s:g} s"
                " (is the AI-deck on this WiFi and its streamer running?)"
            ) from None
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise ValueError(
                f"camera: cannot connect to {self.url}: {reason}"
                " (is the AI-deck on this WiFi and its streamer running?)"
            ) from None
        self._sock.settimeout(read_timeout_s)
        self._assembler = ImageAssembler()
        self._pending: list[tuple[StreamImage, float]] = []
        self._arrivals: list[float] = []
        self._last_arrival_s = math.nan
        self._ended = ""
        self._released = False
        self._bytes = 0
        self._undecodable = 0
        self._superseded = 0
        self._returned = 0
        self._formats: set[str] = set()
        self._size: tuple[int, int] | None = None

    # --- FrameSource ----------------------------------------------------------------------
    @property
    def finite(self) -> bool:
        # A live stream does not end; one whose connection dropped has, for good.
        return bool(self._ended)

    def frame_period_s(self) -> float:
        if self.url.fps > 0.0:
            return 1.0 / self.url.fps
        rate = stream_rate(self._arrivals)
        period = rate["period_s"]
        return float(period) if period else 0.0

    def read(self) -> U8 | None:
        """The newest whole image as gray, or None: the stream stalled for a read timeout,
        or it ended (then always None)."""
        while True:
            if self._pending:
                # a backlog: the newest is what matters, the older ones are already late
                image, t_arrival = self._pending[-1]
                self._superseded += len(self._pending) - 1
                self._pending.clear()
                gray = self._decode(image)
                if gray is None:
                    continue
                self._last_arrival_s = t_arrival
                self._returned += 1
                return gray
            if self._ended or self._released:
                return None
            try:
                data = self._sock.recv(RECV_BYTES)
            except TimeoutError:
                return None
            except OSError as exc:
                if self._released:  # closed by us, from another thread
                    return None
                self._end(f"connection lost: {exc.strerror or type(exc).__name__}")
                continue
            if not data:
                self._end("connection closed by the deck")
                continue
            t = self._now()
            self._bytes += len(data)
            self._assembler.feed(data)
            for image in self._assembler.images():
                self._arrivals.append(t)
                self._pending.append((image, t))

    def release(self) -> None:
        if not self._released:
            self._released = True
            self._sock.close()

    # --- for CaptureThread and the summary -----------------------------------------------
    def last_arrival_monotonic_s(self) -> float:
        """When the last image `read` returned had arrived whole (time.monotonic)."""
        return self._last_arrival_s

    def stream_stats(self) -> dict[str, Any]:
        nominal = 1.0 / self.url.fps if self.url.fps > 0.0 else 0.0
        out: dict[str, Any] = {
            "source": str(self.url),
            "formats": sorted(self._formats),
            "size": list(self._size) if self._size is not None else None,
            **stream_rate(self._arrivals, nominal),
            "returned": self._returned,
            "superseded": self._superseded,
            "undecodable": self._undecodable,
            "bytes": self._bytes,
            "packets": self._assembler.counts.as_dict(),
            "ended": self._ended or None,
        }
        return out

    @property
    def ended(self) -> str:
        """Why the stream ended ("" while it runs)."""
        return self._ended

    # --- inside ---------------------------------------------------------------------------
    def _end(self, reason: str) -> None:
        self._assembler.end()
        self._ended = reason
        log.warning("camera: %s: %s", self.url, reason)

    def _decode(self, image: StreamImage) -> U8 | None:
        h = image.header
        if h.format == FORMAT_RAW:
            self._formats.add("raw")
            mosaic = np.frombuffer(image.payload, np.uint8).reshape(h.height, h.width)
            if self.url.bayer == GRAY:
                gray = mosaic.copy()
            else:
                gray = np.asarray(cv2.cvtColor(mosaic, BAYER_CODES[self.url.bayer]), np.uint8)
        elif h.format == FORMAT_JPEG:
            self._formats.add("jpeg")
            buf = np.frombuffer(image.payload, np.uint8)
            decoded = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            if decoded is None or decoded.ndim != 2:
                self._undecodable += 1
                return None
            gray = np.asarray(decoded, np.uint8)
        else:  # the assembler lets only the two through
            self._undecodable += 1
            return None
        self._size = (int(gray.shape[1]), int(gray.shape[0]))
        return gray
