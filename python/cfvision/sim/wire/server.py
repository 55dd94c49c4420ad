"""CRTP over UDP, the way cflib's `udp://` driver talks: one packet per datagram, answered from
the bound socket to the one client the link belongs to.

A radio link has one ground station at a time, so the server has one client: the first address
that sends a CRTP packet. Packets from any other address are counted and ignored while that
client is alive. The client is gone when the kernel reports its port closed (an ICMP "port
unreachable" for something sent to it, seen through IP_RECVERR on Linux), when it has been
silent for `CLIENT_TIMEOUT_S`, or when the owner calls `release_client`. cflib's UDP driver sends
no goodbye, so a new sender makes the server probe the current client with a null packet: on
loopback the kernel answers a closed port before `sendto` returns, and a program that
reconnects at once is served from its first packet.

There is no authentication: anyone who can reach the port and speaks first owns the link.
Hence the loopback default (`is_loopback`).

This layer only moves bytes and applies the link faults; what the packets mean is
`protocol.CrazyflieProtocol`'s business. It never blocks longer than the timeout it is given,
so one driver thread can interleave it with the physics, and no datagram, however malformed,
raises out of it.
"""

from __future__ import annotations

import ipaddress
import random
import select
import socket
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from cfvision.sim.wire.crtp import SCAN_PROBE, CrtpPacket

# Larger than any CRTP datagram (31 bytes), so an oversized one is seen whole and refused.
_MAX_DATAGRAM_BYTES = 64
# A reply to the scan probe: any valid packet will do; an empty link-echo packet is harmless.
_SCAN_REPLY = CrtpPacket(0xF, 0).to_datagram()
# The null packet (port 15, channel 3): a real Crazyflie sends it as an empty acknowledgement,
# and no cflib callback listens on that channel, so a live client ignores the probe.
_PROBE = b"\xff"
# cflib's link statistics ping every 0.1 s (cflib/crazyflie/link_statistics.py): a connected
# cflib is never silent this long, a crashed one without a closed port is replaced after it.
CLIENT_TIMEOUT_S = 1.0
# One probe of the current client per this interval, however fast another sender floods.
_PROBE_INTERVAL_S = 0.05
# Linux's IP_RECVERR and MSG_ERRQUEUE (<linux/in.h>, <bits/socket.h>); Python names neither.
_IP_RECVERR = 11
_MSG_ERRQUEUE = 0x2000
# Packets the protocol failed on are each a bug: say so on stderr for the first few only.
_FAILURES_REPORTED = 3


def is_loopback(host: str) -> bool:
    """Whether binding `host` keeps the link on this machine (names other than localhost count
    as not)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LinkCondition:
    """The link faults in force: closed socket, alive but silent, or lossy."""

    dropped: bool = False
    silent: bool = False
    loss_probability: float = 0.0


Address = tuple[str, int]


class UdpCrtpServer:
    def __init__(
        self,
        on_packet: Callable[[CrtpPacket], list[CrtpPacket]],
        on_new_client: Callable[[], None],
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        rng: random.Random | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """`clock` (seconds, monotonic) times the client's silence; tests pass their own."""
        self._on_packet = on_packet
        self._on_new_client = on_new_client
        self._host = host
        self._port = port
        self._rng = rng if rng is not None else random.Random(0)
        self._clock = clock
        self._sock: socket.socket | None = None
        self._client: Address | None = None
        self._client_heard_s = 0.0
        self._last_probe_s = -float("inf")
        self._errqueue = False
        self.packets_in = 0
        # What the link refused, for tests and the sim's status line.
        self.packets_malformed = 0
        self.packets_foreign = 0
        self.packets_failed = 0
        self.clients_served = 0
        self.last_failure: str | None = None

    @property
    def client(self) -> Address | None:
        """The address the link belongs to, if any."""
        return self._client

    def release_client(self) -> None:
        """The explicit reset: the next sender becomes the client."""
        self._client = None

    @property
    def port(self) -> int:
        return self._port

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    def open(self) -> int:
        """Binds the socket (port 0 picks a free one); returns the bound port."""
        if self._sock is not None:
            return self._port
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self._host, self._port))
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        self._errqueue = _enable_error_queue(sock)
        self._port = sock.getsockname()[1]
        self._sock = sock
        return self._port

    def close(self) -> None:
        """Closes the socket: the client's next send is refused and cflib reports the loss."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._client = None

    def poll(self, timeout_s: float, link: LinkCondition) -> None:
        """Waits up to `timeout_s` for datagrams, then answers every one that is waiting."""
        self._apply_drop(link)
        sock = self._sock
        if sock is None:
            # Closed by a link_drop: wait as select would. Returning at once would spin the
            # simulator thread and starve cflib's threads of the GIL; its receive thread then
            # misses the refused-connection error, and cflib's ping thread takes it instead and
            # dies holding the send lock (cflib 0.1.34), so connection_lost never fires.
            time.sleep(max(0.0, timeout_s))
            return
        readable, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
        if not readable:
            return
        while True:
            try:
                datagram, address = sock.recvfrom(_MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # ICMP "port unreachable" from a client that went away: find out which.
                self._drain_errors(sock)
                continue
            self._receive(sock, datagram, (address[0], address[1]), link)

    def _apply_drop(self, link: LinkCondition) -> None:
        if link.dropped and self._sock is not None:
            self.close()
        elif not link.dropped and self._sock is None:
            self.open()

    def _receive(
        self, sock: socket.socket, datagram: bytes, address: Address, link: LinkCondition
    ) -> None:
        if link.silent or self._lost(link):
            return
        if datagram == SCAN_PROBE:
            self._send_to(sock, _SCAN_REPLY, address)
            return
        try:
            packet = CrtpPacket.from_datagram(datagram)
        except ValueError:
            self.packets_malformed += 1
            return
        now = self._clock()
        if address != self._client and not self._accept(sock, address, now):
            self.packets_foreign += 1
            return
        self._client_heard_s = now
        self.packets_in += 1
        try:
            replies = self._on_packet(packet)
        except Exception as exc:  # a packet the protocol could not take: ignore it, keep serving
            self.packets_failed += 1
            self.last_failure = f"{packet}: {type(exc).__name__}: {exc}"
            if self.packets_failed <= _FAILURES_REPORTED:
                print(f"cfvision sim: ignored a packet: {self.last_failure}", file=sys.stderr)
            return
        self.send(replies, link)

    def _accept(self, sock: socket.socket, address: Address, now: float) -> bool:
        """Whether `address` may take the link: there is no client, or the current one is gone."""
        client = self._client  # read once: release_client may clear it from another thread
        if client is not None:
            alive = now - self._client_heard_s <= CLIENT_TIMEOUT_S
            if alive and self._errqueue and now - self._last_probe_s >= _PROBE_INTERVAL_S:
                self._last_probe_s = now
                self._send_to(sock, _PROBE, client)
                self._drain_errors(sock)
                alive = self._client is not None
            if alive:
                return False
        self._client = address
        self._client_heard_s = now
        self.clients_served += 1
        self._on_new_client()
        return True

    def _drain_errors(self, sock: socket.socket) -> None:
        """Reads the queued ICMP errors; one about the client means its port is closed."""
        if not self._errqueue:
            return
        for _ in range(64):
            try:
                _, _, _, address = sock.recvmsg(_MAX_DATAGRAM_BYTES, 1024, _MSG_ERRQUEUE)
            except OSError:  # BlockingIOError: the queue is empty
                return
            if address is not None and (address[0], address[1]) == self._client:
                self._client = None

    def send(self, packets: Iterable[CrtpPacket], link: LinkCondition) -> None:
        sock = self._sock
        if sock is None or self._client is None or link.silent or link.dropped:
            return
        for packet in packets:
            client = self._client
            if client is None:
                return  # a send error on the way dropped the client (it went away)
            if not self._lost(link):
                self._send_to(sock, packet.to_datagram(), client)

    def _lost(self, link: LinkCondition) -> bool:
        return link.loss_probability > 0.0 and self._rng.random() < link.loss_probability

    def _send_to(self, sock: socket.socket, datagram: bytes, address: Address) -> None:
        try:
            sock.sendto(datagram, address)
        except OSError:  # an earlier ICMP error surfaced here: the client may be gone
            self._drain_errors(sock)


def _enable_error_queue(sock: socket.socket) -> bool:
    """Asks the kernel to queue ICMP errors for this unconnected socket (Linux only)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.IPPROTO_IP, _IP_RECVERR, 1)
    except OSError:
        return False
    return True
