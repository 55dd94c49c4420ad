"""CRTP framing as the Crazyflie firmware and cflib's UDP driver use it.

One CRTP packet travels in one UDP datagram: byte 0 is the header, then up to 30 payload
bytes. The header is `port << 4 | 0x0C | channel`; the two bits 0x0C are link-layer bits that
cflib always sets and nobody reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

MAX_PAYLOAD_BYTES = 30
# cflib's scan probe: a lone 0xFF byte ("null packet"); any reply means "present".
SCAN_PROBE = b"\xff"
_LINK_BITS = 0x0C


class Port(IntEnum):
    CONSOLE = 0x0
    PARAM = 0x2
    COMMANDER = 0x3  # legacy roll/pitch/yawrate/thrust setpoint
    MEM = 0x4
    LOG = 0x5
    LOCALIZATION = 0x6
    COMMANDER_GENERIC = 0x7
    SETPOINT_HL = 0x8
    SUPERVISOR = 0x9
    PLATFORM = 0xD
    LINK = 0xF


# Channels, by port.
class LinkChannel(IntEnum):
    ECHO = 0
    SOURCE = 1
    SINK = 2


class PlatformChannel(IntEnum):
    COMMAND = 0
    VERSION = 1
    APP = 2


class LogChannel(IntEnum):
    TOC = 0
    CONTROL = 1
    DATA = 2


class ParamChannel(IntEnum):
    TOC = 0
    READ = 1
    WRITE = 2
    MISC = 3


class GenericChannel(IntEnum):
    SETPOINT = 0
    META = 1


class SupervisorChannel(IntEnum):
    INFO = 0
    COMMAND = 1


@dataclass(frozen=True)
class CrtpPacket:
    port: int
    channel: int
    data: bytes = b""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 0xF:
            raise ValueError(f"port: must be 0..15, got {self.port}")
        if not 0 <= self.channel <= 3:
            raise ValueError(f"channel: must be 0..3, got {self.channel}")
        if len(self.data) > MAX_PAYLOAD_BYTES:
            raise ValueError(
                f"data: at most {MAX_PAYLOAD_BYTES} bytes in a CRTP packet, got {len(self.data)}"
            )

    @property
    def header(self) -> int:
        return (self.port << 4) | _LINK_BITS | self.channel

    def to_datagram(self) -> bytes:
        return bytes((self.header,)) + self.data

    @classmethod
    def from_datagram(cls, datagram: bytes) -> CrtpPacket:
        if not datagram:
            raise ValueError("datagram: empty, a CRTP packet needs at least its header byte")
        header = datagram[0]
        return cls(port=header >> 4, channel=header & 0x03, data=bytes(datagram[1:]))
