"""The AI-deck's WiFi image stream: CPX packets parsed, images decoded, faults counted.

Packets are built two ways: by hand from the layout bitcraze's streamer documents (length,
two route bytes, an 11-byte header `<BHHBBI` with magic 0xBC, then the image in pieces), so a
mistake shared by the encoder and the parser cannot pass; and by the simulated deck's encoder,
round-tripped through a real TCP connection to `AideckSource`.
"""

from __future__ import annotations

import itertools
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

from cfvision.camera.aideck import DEFAULT_PORT, AideckSource, AideckUrl, stream_rate
from cfvision.camera.capture import CaptureThread, open_source
from cfvision.camera.cpx import MAX_DATA, CpxRoute, ImageAssembler
from cfvision.camera.slot import Frame, LatestFrameSlot
from cfvision.link.cflib_link import MonotonicClock
from cfvision.sim.camera.aideck_stream import AideckStreamServer, bayer_mosaic, encode_frame

# GAP8 (4) to the WiFi host (3), last packet set; function APP (5), version 0.
ROUTE_BYTES = bytes((3 | (4 << 3) | (1 << 6), 5))


def hand_packet(data: bytes, route: bytes = ROUTE_BYTES) -> bytes:
    return struct.pack("<H", len(data) + 2) + route + data


def hand_image(width: int, height: int, fmt: int, payload: bytes, chunk: int) -> bytes:
    header = struct.pack("<BHHBBI", 0xBC, width, height, 1, fmt, len(payload))
    out = hand_packet(header)
    for i in range(0, len(payload), chunk):
        out += hand_packet(payload[i : i + chunk])
    return out


def gradient(h: int = 48, w: int = 64) -> np.ndarray:
    """A smooth ramp: no edge for a demosaic to blur."""
    yy, xx = np.mgrid[0:h, 0:w]
    return (150.0 * xx / (w - 1) + 100.0 * yy / (h - 1)).astype(np.uint8)


class OneShotDeck:
    """A TCP server that sends `wire` to its one client, then closes (or holds) it."""

    def __init__(self, wire: bytes, hold: bool = False) -> None:
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = self.listener.getsockname()[1]
        self.wire = wire
        self.hold = hold
        self.release = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        conn, _ = self.listener.accept()
        with conn:
            conn.sendall(self.wire)
            if self.hold:
                self.release.wait(10.0)
        self.listener.close()

    @property
    def url(self) -> str:
        return f"aideck://127.0.0.1:{self.port}"


def read_all(source: AideckSource, limit: int = 50) -> Iterator[np.ndarray]:
    for _ in range(limit):
        image = source.read()
        if image is None:
            if source.finite:
                return
            continue
        yield image


# --- the wire layout ----------------------------------------------------------------------
def test_route_bytes_follow_the_firmware_bit_fields() -> None:
    route = CpxRoute(destination=3, source=4, function=5)
    assert route.pack() == ROUTE_BYTES
    back = CpxRoute.unpack(bytes((0b1_010_001 | 0x80, 0b01_000010)))
    assert (back.destination, back.source, back.last_packet) == (1, 2, True)
    assert (back.function, back.version) == (2, 1)


def test_a_hand_built_raw_image_is_reassembled_from_any_split() -> None:
    image = gradient(6, 10)
    wire = hand_image(10, 6, 0, image.tobytes(), chunk=16)
    asm = ImageAssembler()
    for i in range(len(wire)):  # one byte at a time: packets span reads
        asm.feed(wire[i : i + 1])
    (got,) = asm.images()
    assert (got.header.width, got.header.height, got.header.format) == (10, 6, 0)
    assert got.payload == image.tobytes()
    assert asm.counts.packets == 1 + 4 and asm.counts.skipped == 0


def test_a_hand_built_jpeg_stream_decodes_through_the_source() -> None:
    image = gradient()
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    wire = hand_image(64, 48, 1, jpeg.tobytes(), chunk=MAX_DATA) * 3
    deck = OneShotDeck(wire)
    source = AideckSource(deck.url)
    frames = list(read_all(source))
    source.release()
    assert len(frames) >= 1  # three sent at once: the newest is read, older ones superseded
    stats = source.stream_stats()
    assert stats["frames"] == 3 and stats["returned"] + stats["superseded"] == 3
    assert stats["formats"] == ["jpeg"] and stats["size"] == [64, 48]
    assert frames[-1].shape == (48, 64)
    assert np.abs(frames[-1].astype(int) - image).mean() < 3.0
    assert stats["ended"] == "connection closed by the deck"


@pytest.mark.parametrize("image_format", ["raw", "jpeg"])
def test_round_trip_through_the_simulated_deck(image_format: str) -> None:
    image = gradient(120, 160)
    server = AideckStreamServer(image_format=image_format)
    server.start()
    try:
        source = AideckSource(server.url)
        assert server.wait_for_client(5.0)
        server.publish(image)
        got = source.read()
        while got is None and not source.finite:
            got = source.read()
        assert got is not None and got.shape == image.shape
        # raw: a gray scene's mosaic debayers back to itself (to rounding of the weights)
        error = np.abs(got.astype(int) - image)
        assert error[2:-2, 2:-2].max() <= (1 if image_format == "raw" else 6)
        assert error.max() <= 8  # the demosaic's border
        assert source.stream_stats()["packets"]["skipped"] == 0
        source.release()
    finally:
        server.stop()


def test_a_colour_mosaic_debayers_to_the_scene_colours() -> None:
    bgr = np.zeros((32, 32, 3), np.uint8)
    bgr[:, :16] = (200, 60, 20)
    bgr[:, 16:] = (10, 180, 240)
    wire = encode_frame(bgr, "raw", "BG")
    asm = ImageAssembler()
    asm.feed(wire)
    (got,) = asm.images()
    mosaic = np.frombuffer(got.payload, np.uint8).reshape(32, 32)
    assert np.array_equal(mosaic, bayer_mosaic(bgr, "BG"))
    back = cv2.cvtColor(mosaic, cv2.COLOR_BayerBG2BGR)
    # away from the colour edge and the border, the demosaic gives the colours back
    assert np.abs(back[4:28, 3:12].astype(int) - bgr[4:28, 3:12]).max() <= 2
    assert np.abs(back[4:28, 20:29].astype(int) - bgr[4:28, 20:29]).max() <= 2


# --- malformed input ----------------------------------------------------------------------
def test_bad_packets_are_skipped_and_counted() -> None:
    good = gradient(4, 8).tobytes()
    console = bytes((3 | (2 << 3) | 0x40, 2))  # ESP32 to host, CONSOLE
    wire = b"".join(
        [
            hand_packet(b"\x00" * 30),  # data where a header is due
            hand_packet(b"hello", route=console),  # a console print
            struct.pack("<H", 1) + b"\x63",  # a length without its route: framing lost here
            hand_packet(struct.pack("<BHHBBI", 0xBC, 8, 4, 1, 0, 10**9)),  # absurd size
            hand_packet(b"\x01" * 32),  # that image's data: skipped with it
            hand_packet(struct.pack("<BHHBBI", 0xBC, 8, 4, 1, 7, 32)),  # unknown format
            hand_packet(struct.pack("<BHHBBI", 0xBC, 8, 4, 1, 0, 32)),
            hand_packet(good[:20]),  # cut short by the next header
            hand_image(8, 4, 0, good, chunk=12),  # a good one
            hand_packet(struct.pack("<BHHBBI", 0xBC, 8, 4, 1, 0, 32)),
            hand_packet(good + b"xxxx"),  # more than announced
            hand_image(8, 4, 0, good, chunk=32),  # and another good one
            hand_packet(struct.pack("<BHHBBI", 0xBC, 8, 4, 1, 0, 32)),
            hand_packet(good[:5]),  # the stream ends inside this one
        ]
    )
    deck = OneShotDeck(wire)
    source = AideckSource(deck.url + "?bayer=gray")
    frames = list(read_all(source))
    source.release()
    counts = source.stream_stats()["packets"]
    assert counts["images"] == 2 and len(frames) >= 1
    assert all(np.array_equal(f, gradient(4, 8)) for f in frames)
    assert counts["not_image"] == 1
    assert counts["other_function"] == 1
    assert counts["bad_header"] == 2
    assert counts["truncated"] == 2  # cut by a header, cut by the end
    assert counts["overrun"] == 1
    assert counts["bad_length"] == 1  # one run, then back in step
    assert counts["problems"] and all(isinstance(p, str) for p in counts["problems"])


def test_garbage_never_raises() -> None:
    rng = np.random.default_rng(7)
    asm = ImageAssembler()
    for _ in range(200):
        asm.feed(rng.integers(0, 256, int(rng.integers(1, 3000)), dtype=np.uint8).tobytes())
    asm.end()
    assert asm.counts.images == 0 or asm.counts.images < asm.counts.packets
    assert asm.counts.skipped + asm.counts.other_function > 0


def test_an_undecodable_jpeg_is_counted_not_returned() -> None:
    junk = b"\xff\xd8 not a jpeg at all \xff\xd9"
    deck = OneShotDeck(hand_image(64, 48, 1, junk, chunk=MAX_DATA))
    source = AideckSource(deck.url)
    assert list(read_all(source)) == []
    source.release()
    assert source.stream_stats()["undecodable"] == 1


# --- the connection -----------------------------------------------------------------------
def test_a_dropped_connection_returns_none_and_is_reported() -> None:
    server = AideckStreamServer(image_format="raw")
    server.start()
    try:
        source = AideckSource(server.url)
        assert server.wait_for_client(5.0)
        server.publish(gradient())
        assert source.read() is not None
        assert not source.finite and source.ended == ""
        server.drop_clients()
        t0 = time.monotonic()
        assert source.read() is None
        assert time.monotonic() - t0 < 1.0  # noticed at once, not after timeouts
        assert source.finite  # the capture thread stops on it
        assert source.read() is None
        stats = source.stream_stats()
        assert stats["ended"] == "connection closed by the deck" and stats["frames"] == 1
        source.release()
    finally:
        server.stop()


def test_a_dropped_connection_closes_the_capture_slot() -> None:
    deck = OneShotDeck(hand_image(8, 4, 0, gradient(4, 8).tobytes(), chunk=32), hold=True)
    slot = LatestFrameSlot()
    source = AideckSource(deck.url)
    capture = CaptureThread(source, slot, MonotonicClock(), video_latency_s=0.1).start()
    frame = slot.wait(5.0)
    assert frame is not None and frame.image.shape == (4, 8)
    assert frame.latency_s == pytest.approx(0.1)
    deck.release.set()  # the deck goes away
    deadline = time.monotonic() + 5.0
    while not slot.closed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert slot.closed and capture.error == ""
    capture.stop()
    assert source.stream_stats()["ended"] == "connection closed by the deck"


def test_frames_are_stamped_when_they_arrived_not_when_read() -> None:
    class Stamped:
        description = "stub"
        finite = True

        def __init__(self) -> None:
            self.sent = False

        def read(self) -> np.ndarray | None:
            if self.sent:
                return None
            self.sent = True
            return gradient(4, 8)

        def last_arrival_monotonic_s(self) -> float:
            return time.monotonic() - 0.25  # whole a quarter second before read returned

        def frame_period_s(self) -> float:
            return 0.0

        def release(self) -> None:
            pass

    slot = LatestFrameSlot()
    clock = MonotonicClock()
    t_before = clock.now_s()
    capture = CaptureThread(Stamped(), slot, clock).start()
    frame = slot.wait(5.0)
    capture.stop()
    assert frame is not None
    assert frame.t_arrival_s == pytest.approx(t_before - 0.25, abs=0.05)


def test_connection_refused_names_the_url() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free, and nobody listens once closed
    with pytest.raises(ValueError, match=rf"aideck://127\.0\.0\.1:{port}.*refused"):
        open_source(f"aideck://127.0.0.1:{port}")


def test_fly_with_a_deck_that_is_not_there_is_one_line(tmp_path: object) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.run(
        [
            sys.executable, "-m", "cfvision.cli", "fly", "--uri", "udp://127.0.0.1:9",
            "--camera", f"aideck://127.0.0.1:{port}", "--log-dir", str(tmp_path) + "/log",
        ],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f"aideck://127.0.0.1:{port}" in lines[0] and "refused" in lines[0]
    assert "Traceback" not in proc.stderr


# --- the URL and the rate -----------------------------------------------------------------
def test_the_url_defaults_to_the_decks_port() -> None:
    url = AideckUrl.parse("aideck://192.168.4.1")
    assert (url.host, url.port, url.bayer, url.fps) == ("192.168.4.1", DEFAULT_PORT, "BG", 0.0)
    url = AideckUrl.parse("aideck://deck.local:5001?bayer=gray&fps=15")
    assert (url.host, url.port, url.bayer, url.fps) == ("deck.local", 5001, "gray", 15.0)


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("aideck://", "no host"),
        ("aideck://h:99999", "port"),
        ("aideck://h:0", "port"),
        ("aideck://h?bayer=XY", "bayer"),
        ("aideck://h?fps=-3", "fps"),
        ("aideck://h?colour=1", "unknown option 'colour'"),
    ],
)
def test_a_bad_url_says_what_is_wrong(spec: str, words: str) -> None:
    with pytest.raises(ValueError, match=words) as info:
        AideckUrl.parse(spec)
    assert spec in str(info.value)


def test_gaps_are_intervals_longer_than_two_periods() -> None:
    arrivals = [i / 10.0 for i in range(20)]
    arrivals = arrivals[:8] + [a + 0.35 for a in arrivals[8:]]  # one 0.45 s hole
    rate = stream_rate(arrivals)
    assert rate["frames"] == 20 and rate["gaps"] == 1
    assert rate["period_s"] == pytest.approx(0.1)
    assert rate["longest_gap_s"] == pytest.approx(0.45)
    assert rate["fps_measured"] == pytest.approx(19 / (1.9 + 0.35))
    # against a nominal 30 fps every 0.1 s interval is a gap
    assert stream_rate(arrivals, 1.0 / 30.0)["gaps"] == 19


def test_stamps_increase_on_a_clock_slower_than_wall_time() -> None:
    class SlowClock:
        """The simulator's clock, held back while its world catches up: slower than wall."""

        def __init__(self) -> None:
            self.t = 10.0

        def now_s(self) -> float:
            self.t += 0.001
            return self.t

    class Source:
        description = "stub"
        finite = True

        def __init__(self) -> None:
            self.read_count = 0

        def read(self) -> np.ndarray | None:
            if self.read_count == 5:
                return None
            self.read_count += 1
            return gradient(4, 8)

        def last_arrival_monotonic_s(self) -> float:
            # ages that grow by 10 ms a frame while the clock moves 1 ms: uncorrected, each
            # stamp would precede the one before
            return time.monotonic() - 0.01 * self.read_count

        def frame_period_s(self) -> float:
            return 0.0

        def release(self) -> None:
            pass

    class RecordingSlot(LatestFrameSlot):
        def __init__(self) -> None:
            super().__init__()
            self.stamps: list[float] = []

        def put(self, frame: Frame) -> None:
            self.stamps.append(frame.t_arrival_s)
            super().put(frame)

    slot = RecordingSlot()
    capture = CaptureThread(Source(), slot, SlowClock()).start()  # type: ignore[arg-type]
    deadline = time.monotonic() + 5.0
    while not slot.closed and time.monotonic() < deadline:
        time.sleep(0.01)
    capture.stop()
    stamps = slot.stamps
    assert len(stamps) == 5
    assert all(b > a for a, b in itertools.pairwise(stamps)), stamps
    assert stamps[0] == pytest.approx(10.001 - 0.01, abs=0.002)  # the first is corrected


def test_the_human_summary_says_how_the_stream_ended() -> None:
    from cfvision.commands.fly import _stream_line

    stats = {
        "source": "aideck://192.168.4.1:5000",
        "frames": 120,
        "fps_measured": 9.84,
        "gaps": 2,
        "longest_gap_s": 0.61,
        "packets": {"skipped": 3},
        "ended": "connection closed by the deck",
    }
    line = _stream_line(stats)
    assert line == (
        "camera stream aideck://192.168.4.1:5000: 120 frames at 9.8 fps, 2 gaps (longest"
        " 0.61 s), 3 bad packets skipped; ended: connection closed by the deck"
    )
    assert "ended" not in _stream_line({**stats, "ended": None})
