"""The simulated camera served as an AI-deck WiFi stream on TCP (loopback by default).

What the deck's GAP8 streamer does with each frame (bitcraze/aideck-gap8-examples,
examples/other/wifi-img-streamer): an image-header packet, then the image in MTU-sized CPX
packets (`camera.cpx`), raw Bayer or JPEG. The simulator's renders are gray; a raw frame is
the Bayer mosaic a colour sensor of that pattern would read from the scene (for a gray scene
every photosite reads its pixel's gray, so the mosaic is the render itself; a BGR image is
sampled channel by channel). `publish` is called from the simulated camera's delivery
thread, so frames go out at the camera's rate and latency. `drop_clients` is the deck's WiFi
going away, for the tests of a dropped stream.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.camera.cpx import FORMAT_JPEG, FORMATS, MAX_DATA, ImageHeader, image_packets

log = logging.getLogger(__name__)

U8 = npt.NDArray[np.uint8]

JPEG_QUALITY = 90
# A client that cannot take a frame in this long is dropped (the deck's ESP32 would stall).
SEND_TIMEOUT_S = 1.0
ACCEPT_POLL_S = 0.2

# The top-left 2x2 of each pattern (OpenCV's names, see camera.aideck.BAYER_CODES), as BGR
# channel indices in row order.
BAYER_LAYOUTS = {
    "BG": (2, 1, 1, 0),
    "GB": (1, 2, 0, 1),
    "RG": (0, 1, 1, 2),
    "GR": (1, 0, 2, 1),
}


def bayer_mosaic(image: U8, pattern: str = "BG") -> U8:
    """The raw frame a `pattern` sensor reads from `image` (gray (H, W) or BGR (H, W, 3))."""
    if pattern not in BAYER_LAYOUTS:
        raise ValueError(f"bayer: expected one of {sorted(BAYER_LAYOUTS)}, got {pattern!r}")
    if image.ndim == 2:
        return np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image: expected (H, W) or (H, W, 3), got {image.shape}")
    c00, c01, c10, c11 = BAYER_LAYOUTS[pattern]
    out = np.empty(image.shape[:2], np.uint8)
    out[0::2, 0::2] = image[0::2, 0::2, c00]
    out[0::2, 1::2] = image[0::2, 1::2, c01]
    out[1::2, 0::2] = image[1::2, 0::2, c10]
    out[1::2, 1::2] = image[1::2, 1::2, c11]
    return out


def encode_frame(
    image: U8,
    image_format: str = "raw",
    bayer: str = "BG",
    chunk: int = MAX_DATA,
    jpeg_quality: int = JPEG_QUALITY,
) -> bytes:
    """One frame as the deck puts it on the wire: header packet, then data packets."""
    if image_format not in FORMATS:
        raise ValueError(f"format: expected 'raw' or 'jpeg', got {image_format!r}")
    fmt = FORMATS[image_format]
    if fmt == FORMAT_JPEG:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        ok, buf = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError("image: JPEG encoding failed")
        payload = buf.tobytes()
    else:
        payload = bayer_mosaic(image, bayer).tobytes()
    h, w = image.shape[:2]
    header = ImageHeader(width=w, height=h, depth=1, format=fmt, size=len(payload))
    return b"".join(image_packets(header, payload, chunk))


class AideckStreamServer:
    """Serves published frames to every connected client as the AI-deck's stream."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        image_format: str = "raw",
        bayer: str = "BG",
        chunk: int = MAX_DATA,
    ) -> None:
        if image_format not in FORMATS:
            raise ValueError(f"format: expected 'raw' or 'jpeg', got {image_format!r}")
        if bayer not in BAYER_LAYOUTS:
            raise ValueError(f"bayer: expected one of {sorted(BAYER_LAYOUTS)}, got {bayer!r}")
        self.host = host
        self.image_format = image_format
        self.bayer = bayer
        self.chunk = chunk
        self._requested_port = port
        self._listener: socket.socket | None = None
        self._port: int | None = None
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_published = 0
        self.frames_sent = 0
        self.clients_accepted = 0
        self.clients_dropped = 0

    @property
    def port(self) -> int:
        if self._port is None:
            raise RuntimeError("AideckStreamServer: not started")
        return self._port

    @property
    def url(self) -> str:
        return f"aideck://{self.host}:{self.port}"

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def start(self) -> int:
        """Binds and accepts in the background; returns the port (OSError if it cannot)."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self._requested_port))
            listener.listen(2)
        except OSError:
            listener.close()
            raise
        listener.settimeout(ACCEPT_POLL_S)
        self._listener = listener
        self._port = int(listener.getsockname()[1])
        self._stop.clear()
        self._thread = threading.Thread(target=self._accept, name="sim-aideck", daemon=True)
        self._thread.start()
        return self.port

    def _accept(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # closed by stop()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(SEND_TIMEOUT_S)
            with self._lock:
                self._clients.append(conn)
                self.clients_accepted += 1

    def wait_for_client(self, timeout_s: float) -> bool:
        """Until a client is connected (True) or `timeout_s` passed (False)."""
        deadline = time.monotonic() + timeout_s
        while not self.clients and time.monotonic() < deadline:
            time.sleep(0.01)
        return bool(self.clients)

    def publish(self, image: U8) -> None:
        """Sends one frame to every client (none connected: the frame is gone, as on the
        deck); a client that fails or stalls is dropped."""
        self.frames_published += 1
        with self._lock:
            clients = list(self._clients)
        if not clients:
            return
        wire = encode_frame(image, self.image_format, self.bayer, self.chunk)
        for conn in clients:
            try:
                conn.sendall(wire)
                self.frames_sent += 1
            except OSError as exc:
                log.info("aideck stream: dropping a client: %s", exc)
                self._drop(conn)

    def publish_frame(self, image: U8, t_capture_s: float) -> None:
        """`publish`, in the shape of SimCamera.start's callback."""
        del t_capture_s  # the deck's header has no time: the receiver stamps arrival
        self.publish(image)

    def _drop(self, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients:
                self._clients.remove(conn)
                self.clients_dropped += 1
        with contextlib.suppress(OSError):
            conn.shutdown(socket.SHUT_RDWR)
        conn.close()

    def drop_clients(self) -> None:
        """Closes every connection (the deck's WiFi went away); new ones are still taken."""
        with self._lock:
            clients = list(self._clients)
        for conn in clients:
            self._drop(conn)

    def stop(self) -> None:
        self._stop.set()
        if self._listener is not None:
            self._listener.close()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
        self.drop_clients()

    def status(self) -> dict[str, object]:
        return {
            "url": self.url if self._port is not None else None,
            "format": self.image_format,
            "frames_published": self.frames_published,
            "frames_sent": self.frames_sent,
            "clients_accepted": self.clients_accepted,
            "clients_dropped": self.clients_dropped,
        }
