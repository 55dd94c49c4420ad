"""CRTP over UDP, the way cflib's `udp://` driver talks: one packet per datagram, answered from
the bound socket to the address the latest request came from.

This layer only moves bytes and applies the link faults; what the packets mean is
`protocol.CrazyflieProtocol`'s business. It never blocks longer than the timeout it is given,
so one driver thread can interleave it with the physics.
"""

from __future__ import annotations

import contextlib
import random
import select
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from cfvision.sim.crtp import SCAN_PROBE, CrtpPacket

_MAX_DATAGRAM_BYTES = 64
# A reply to the scan probe: any valid packet will do; an empty link-echo packet is harmless.
_SCAN_REPLY = CrtpPacket(0xF, 0).to_datagram()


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
    ) -> None:
        self._on_packet = on_packet
        self._on_new_client = on_new_client
        self._host = host
        self._port = port
        self._rng = rng if rng is not None else random.Random(0)
        self._sock: socket.socket | None = None
        self._client: Address | None = None
        self.packets_in = 0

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
                # e.g. ICMP "port unreachable" from a client that went away: not our problem.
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
            return
        self.packets_in += 1
        if address != self._client:
            self._client = address
            self._on_new_client()
        self.send(self._on_packet(packet), link)

    def send(self, packets: Iterable[CrtpPacket], link: LinkCondition) -> None:
        sock = self._sock
        if sock is None or self._client is None or link.silent or link.dropped:
            return
        for packet in packets:
            if not self._lost(link):
                self._send_to(sock, packet.to_datagram(), self._client)

    def _lost(self, link: LinkCondition) -> bool:
        return link.loss_probability > 0.0 and self._rng.random() < link.loss_probability

    def _send_to(self, sock: socket.socket, datagram: bytes, address: Address) -> None:
        with contextlib.suppress(OSError):  # the client is gone; cflib will notice on its side
            sock.sendto(datagram, address)
