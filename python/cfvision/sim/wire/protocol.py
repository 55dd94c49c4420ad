"""The CRTP services of the simulated firmware: link, platform, log and param, answered as
crtpservice.c, platformservice.c, log.c and param_logic.c answer them. Commander, high-level
commander, supervisor and memory packets go on to the on-board side (`Onboard`).

Nothing here knows about sockets or wall time: `handle` takes a packet and the simulated time,
and returns the replies; `poll` returns the log data that fell due.
"""

from __future__ import annotations

import errno
import struct
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Protocol

from cfvision.sim.wire.crtp import (
    MAX_PAYLOAD_BYTES,
    CrtpPacket,
    LinkChannel,
    LogChannel,
    ParamChannel,
    PlatformChannel,
    Port,
)
from cfvision.sim.wire.logblocks import LogBlockTable
from cfvision.sim.wire.params import ParamStore
from cfvision.sim.wire.toc import PARAM_SPECS, TOC_CMD_INFO_V2, TOC_CMD_ITEM_V2, Toc, log_toc

# CRTP protocol version announced: >= 4 TOC v2, >= 9 modern generic setpoints, >= 12 supervisor
# port (crtp.h, CRTP_PROTOCOL_VERSION).
PROTOCOL_VERSION = 12
FIRMWARE_VERSION = "cfvision-sim"
DEVICE_TYPE_NAME = "Crazyflie 2.1 (simulated)"
_LINK_SOURCE_TEXT = b"Bitcraze Crazyflie"

_VERSION_GET_PROTOCOL = 0
_VERSION_GET_FIRMWARE = 1
_VERSION_GET_DEVICE_TYPE = 2

_LOG_DELETE = 2
_LOG_START = 3
_LOG_STOP = 4
_LOG_RESET = 5
_LOG_CREATE_V2 = 6
_LOG_APPEND_V2 = 7
_LOG_START_V2 = 8


# param.h MISC_* commands.
_PARAM_MISC_SET_BY_NAME = 0
_PARAM_MISC_GET_EXTENDED_TYPE = 2
_PARAM_MISC_PERSISTENT_STORE = 3
_PARAM_MISC_PERSISTENT_GET_STATE = 4
_PARAM_MISC_PERSISTENT_CLEAR = 5
_PARAM_MISC_GET_DEFAULT = 6
_PARAM_MISC_GET_EXTENDED_TYPE_V2 = 7
_PARAM_MISC_GET_DEFAULT_V2 = 8
_EXTENDED_PERSISTENT = 1  # PARAM_PERSISTENT >> 8


class Onboard(Protocol):
    """The rest of the firmware, as the link layer sees it."""

    params: ParamStore

    def handle_command(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        """Commander, high-level commander, supervisor and platform commands."""
        ...

    def telemetry(self) -> Mapping[str, float]:
        """Current values of every log variable, by full name."""
        ...


class CrazyflieProtocol:
    """Answers one client's CRTP packets for an `Onboard`."""

    def __init__(self, onboard: Onboard, log_toc_: Toc | None = None) -> None:
        self._onboard = onboard
        self.log_toc = log_toc_ if log_toc_ is not None else log_toc()
        self.log_blocks = LogBlockTable(self.log_toc)
        self._defaults = {f"{s.group}.{s.name}": float(s.default) for s in PARAM_SPECS}
        # How often each (port, TOC command) was asked, so tests can see the TOC cache work.
        self.toc_requests: Counter[tuple[int, int]] = Counter()
        self._handlers: dict[int, Callable[[CrtpPacket, float], list[CrtpPacket]]] = {
            Port.LINK: self._link,
            Port.PLATFORM: self._platform,
            Port.LOG: self._log,
            Port.PARAM: self._param,
            Port.MEM: self._mem,
        }

    def new_client(self) -> None:
        """A new connection: the old client's log blocks stop streaming."""
        self.log_blocks.reset()

    def handle(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        handler = self._handlers.get(packet.port)
        if handler is not None:
            return handler(packet, now_s)
        return self._onboard.handle_command(packet, now_s)

    def poll(self, now_s: float) -> list[CrtpPacket]:
        """Log data packets due at or before `now_s`."""
        if self.log_blocks.next_due_s() > now_s:
            return []
        snapshot = self._onboard.telemetry()
        return [
            CrtpPacket(Port.LOG, LogChannel.DATA, payload)
            for _, payload in self.log_blocks.collect_due(now_s, lambda _t: snapshot)
        ]

    # -- link and platform -------------------------------------------------------------------

    def _link(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        if packet.channel == LinkChannel.ECHO:
            return [packet]
        if packet.channel == LinkChannel.SOURCE:
            text = _LINK_SOURCE_TEXT.ljust(MAX_PAYLOAD_BYTES, b"\0")
            return [CrtpPacket(Port.LINK, LinkChannel.SOURCE, text)]
        return []

    def _platform(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        if packet.channel != PlatformChannel.VERSION or not packet.data:
            return self._onboard.handle_command(packet, now_s)
        cmd = packet.data[0]
        if cmd == _VERSION_GET_PROTOCOL:
            payload = struct.pack("<Bi", cmd, PROTOCOL_VERSION)
        elif cmd == _VERSION_GET_FIRMWARE:
            payload = bytes((cmd,)) + FIRMWARE_VERSION.encode()[: MAX_PAYLOAD_BYTES - 1]
        elif cmd == _VERSION_GET_DEVICE_TYPE:
            payload = bytes((cmd,)) + DEVICE_TYPE_NAME.encode()[: MAX_PAYLOAD_BYTES - 1]
        else:
            return []
        return [CrtpPacket(Port.PLATFORM, PlatformChannel.VERSION, payload)]

    def _mem(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        # The memory subsystem is the firmware's (sim/wire/memory.py): the trajectory memory belongs
        # to the high-level commander, so memory packets go on board with the commands.
        return self._onboard.handle_command(packet, now_s)

    # -- TOCs --------------------------------------------------------------------------------

    def _toc(self, packet: CrtpPacket, toc: Toc) -> list[CrtpPacket]:
        if not packet.data:
            return []
        cmd = packet.data[0]
        self.toc_requests[(packet.port, cmd)] += 1
        if cmd == TOC_CMD_INFO_V2:
            return [CrtpPacket(packet.port, 0, toc.info_reply())]
        if cmd == TOC_CMD_ITEM_V2 and len(packet.data) >= 3:
            (ident,) = struct.unpack_from("<H", packet.data, 1)
            return [CrtpPacket(packet.port, 0, toc.item_reply(ident))]
        return []

    # -- log ---------------------------------------------------------------------------------

    def _log(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        if packet.channel == LogChannel.TOC:
            return self._toc(packet, self.log_toc)
        if packet.channel != LogChannel.CONTROL or not packet.data:
            return []
        data = packet.data
        cmd = data[0]
        block_id = data[1] if len(data) > 1 else 0
        blocks = self.log_blocks
        if cmd == _LOG_CREATE_V2:
            err = blocks.create(block_id, data[2:])
        elif cmd == _LOG_APPEND_V2:
            err = blocks.append(block_id, data[2:])
        elif cmd == _LOG_DELETE:
            err = blocks.delete(block_id)
        elif cmd == _LOG_START:
            period_10ms = data[2] if len(data) > 2 else 0
            err = blocks.start(block_id, period_10ms * 10, now_s)
        elif cmd == _LOG_START_V2:
            (period_ms,) = struct.unpack_from("<H", data, 2) if len(data) >= 4 else (0,)
            err = blocks.start(block_id, period_ms, now_s)
        elif cmd == _LOG_STOP:
            err = blocks.stop(block_id)
        elif cmd == _LOG_RESET:
            blocks.reset()
            err = 0
        else:
            err = errno.ENOEXEC
        # Every control reply is [cmd, block, errno], even for reset.
        return [CrtpPacket(Port.LOG, LogChannel.CONTROL, bytes((cmd, block_id, err)))]

    # -- param -------------------------------------------------------------------------------

    def _param(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        params = self._onboard.params
        data = packet.data
        if packet.channel == ParamChannel.TOC:
            return self._toc(packet, params.toc)
        if packet.channel == ParamChannel.MISC:
            return self._param_misc(packet)
        if len(data) < 2:
            return []
        (ident,) = struct.unpack_from("<H", data, 0)
        known = 0 <= ident < len(params.toc)
        if packet.channel == ParamChannel.READ:
            if not known:
                return [
                    CrtpPacket(Port.PARAM, ParamChannel.READ, data[:2] + bytes((errno.ENOENT,)))
                ]
            value = params.get_by_id(ident)
            return [CrtpPacket(Port.PARAM, ParamChannel.READ, data[:2] + b"\0" + value)]
        if packet.channel == ParamChannel.WRITE:
            if not known:
                return [
                    CrtpPacket(Port.PARAM, ParamChannel.WRITE, data[:2] + bytes((errno.ENOENT,)))
                ]
            if params.toc.entries[ident].read_only:
                return []  # the firmware stays silent
            if not params.set_from_wire(ident, data[2:]):
                # Refused (short or non-finite): answered with the value it still holds, so
                # cflib's one-at-a-time param writer is not left waiting for a reply.
                return [
                    CrtpPacket(Port.PARAM, ParamChannel.WRITE, data[:2] + params.get_by_id(ident))
                ]
            return [packet]  # acknowledged by echoing the write
        return []

    def _param_misc(self, packet: CrtpPacket) -> list[CrtpPacket]:
        params = self._onboard.params
        data = packet.data
        if not data:
            return []
        if data[0] == _PARAM_MISC_SET_BY_NAME:
            parts = data[1:].split(b"\0", 2)
            if len(parts) < 3 or not parts[2]:
                return []
            group, name, rest = parts[0].decode("latin-1"), parts[1].decode("latin-1"), parts[2]
            full_name = f"{group}.{name}"
            err = errno.ENOENT
            try:
                entry = params.toc.entries[params.toc.id_of(full_name)]
            except KeyError:
                entry = None
            if entry is not None:
                if entry.read_only:
                    err = errno.EACCES
                elif rest[0] != entry.var_type.code:
                    err = errno.EINVAL
                elif params.set_from_wire(params.toc.id_of(full_name), rest[1:]):
                    err = 0
                else:
                    err = errno.EINVAL  # short or non-finite
            head = data[: 1 + len(parts[0]) + 1 + len(parts[1]) + 1]
            return [CrtpPacket(Port.PARAM, ParamChannel.MISC, head + bytes((err,)))]
        if len(data) < 3:
            return []
        cmd = data[0]
        (ident,) = struct.unpack_from("<H", data, 1)
        head = data[:3]

        def reply(*body: bytes) -> list[CrtpPacket]:
            return [CrtpPacket(Port.PARAM, ParamChannel.MISC, head + b"".join(body))]

        if not 0 <= ident < len(params.toc):
            return reply(bytes((errno.ENOENT,)))  # PARAM_NOT_FOUND is ENOENT's value, 2
        entry = params.toc.entries[ident]
        default = entry.var_type.pack(self._defaults.get(entry.full_name, 0.0))
        if cmd in (_PARAM_MISC_GET_EXTENDED_TYPE, _PARAM_MISC_GET_EXTENDED_TYPE_V2):
            if not entry.persistent:
                return reply(bytes((errno.ENOENT,)))
            if cmd == _PARAM_MISC_GET_EXTENDED_TYPE:
                return reply(bytes((_EXTENDED_PERSISTENT,)))
            return reply(b"\0", bytes((_EXTENDED_PERSISTENT,)))
        if cmd in (_PARAM_MISC_GET_DEFAULT, _PARAM_MISC_GET_DEFAULT_V2):
            if entry.read_only:  # read-only params have no default (param_logic.c)
                return reply(bytes((errno.ENOENT,)))
            return reply(default) if cmd == _PARAM_MISC_GET_DEFAULT else reply(b"\0", default)
        if cmd == _PARAM_MISC_PERSISTENT_STORE:
            return reply(bytes((0 if params.store(ident) else errno.ENOENT,)))
        if cmd == _PARAM_MISC_PERSISTENT_CLEAR:
            return reply(bytes((0 if params.clear_stored(ident) else errno.ENOENT,)))
        if cmd == _PARAM_MISC_PERSISTENT_GET_STATE:
            stored = params.stored(ident)
            if stored is None:
                return reply(b"\0", default)
            return reply(b"\1", default, stored)
        return []
