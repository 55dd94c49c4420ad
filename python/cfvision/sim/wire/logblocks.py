"""Log blocks as the firmware's log.c keeps them: create/append (v2), start/stop, delete, reset,
and the periodic data packets, scheduled by simulated time.
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from cfvision.sim.wire.toc import LOG_MAX_BLOCKS, LOG_MAX_OPS, LOG_TYPES, Toc, VarType

# Data packet: [block id, timestamp 24-bit ms, values]: 26 bytes are left for values.
LOG_MAX_VALUE_BYTES = 26
_MEMORY_VARIABLE_ID = 0xFFFF
_TIMESTAMP_MASK = 0xFFFFFF


@dataclass(frozen=True)
class LogOp:
    """One variable of a block: which TOC entry, fetched as which wire type."""

    full_name: str
    fetch_as: VarType


@dataclass
class LogBlock:
    block_id: int
    ops: list[LogOp] = field(default_factory=list)
    period_s: float = 0.0
    running: bool = False
    next_due_s: float = math.inf

    @property
    def length(self) -> int:
        return sum(op.fetch_as.size for op in self.ops)


class LogBlockTable:
    """All blocks of the current client. Methods return the errno the firmware replies with."""

    def __init__(self, toc: Toc) -> None:
        self._toc = toc
        self._blocks: dict[int, LogBlock] = {}

    @property
    def blocks(self) -> Mapping[int, LogBlock]:
        return self._blocks

    def _total_ops(self) -> int:
        return sum(len(b.ops) for b in self._blocks.values())

    def _parse_ops(self, settings: bytes) -> tuple[int, list[LogOp]]:
        ops: list[LogOp] = []
        for offset in range(0, len(settings) - 2, 3):
            type_byte, var_id = struct.unpack_from("<BH", settings, offset)
            # The low nibble is the type to fetch as; the high nibble only matters for raw
            # memory variables, which the simulator has none of.
            fetch = LOG_TYPES.get(type_byte & 0x0F)
            if var_id == _MEMORY_VARIABLE_ID or var_id >= len(self._toc) or fetch is None:
                return errno.ENOENT, []
            ops.append(LogOp(self._toc.entries[var_id].full_name, fetch))
        return 0, ops

    def create(self, block_id: int, settings: bytes) -> int:
        if block_id in self._blocks:
            return errno.EEXIST
        if len(self._blocks) >= LOG_MAX_BLOCKS:
            return errno.ENOMEM
        self._blocks[block_id] = LogBlock(block_id)
        return self.append(block_id, settings)

    def append(self, block_id: int, settings: bytes) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        err, ops = self._parse_ops(settings)
        if err:
            return err
        if block.length + sum(op.fetch_as.size for op in ops) > LOG_MAX_VALUE_BYTES:
            return errno.E2BIG
        if self._total_ops() + len(ops) > LOG_MAX_OPS:
            return errno.ENOMEM
        block.ops.extend(ops)
        return 0

    def start(self, block_id: int, period_ms: int, now_s: float) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        if period_ms <= 0:
            # The firmware runs a block started with period 0 once.
            block.running = False
            block.period_s = 0.0
            block.next_due_s = now_s
            return 0
        block.period_s = period_ms / 1000.0
        block.running = True
        block.next_due_s = now_s + block.period_s
        return 0

    def stop(self, block_id: int) -> int:
        block = self._blocks.get(block_id)
        if block is None:
            return errno.ENOENT
        block.running = False
        block.next_due_s = math.inf
        return 0

    def delete(self, block_id: int) -> int:
        if self._blocks.pop(block_id, None) is None:
            return errno.ENOENT
        return 0

    def reset(self) -> None:
        self._blocks.clear()

    def next_due_s(self) -> float:
        return min((b.next_due_s for b in self._blocks.values()), default=math.inf)

    def collect_due(
        self, now_s: float, read: Callable[[float], Mapping[str, float]]
    ) -> list[tuple[float, bytes]]:
        """Data payloads of every block due at or before `now_s`, oldest first.

        `read(t_s)` gives the variables at the time a block fell due, so a late poll still
        stamps and fills each packet as the firmware would have at that moment.
        """
        out: list[tuple[float, bytes]] = []
        while True:
            due = [b for b in self._blocks.values() if b.next_due_s <= now_s]
            if not due:
                return out
            block = min(due, key=lambda b: (b.next_due_s, b.block_id))
            t_s = block.next_due_s
            out.append((t_s, self.pack(block, t_s, read(t_s))))
            if block.running and block.period_s > 0.0:
                block.next_due_s += block.period_s
            else:
                block.next_due_s = math.inf

    @staticmethod
    def pack(block: LogBlock, t_s: float, values: Mapping[str, float]) -> bytes:
        stamp = round(t_s * 1000.0) & _TIMESTAMP_MASK
        head = bytes((block.block_id, stamp & 0xFF, (stamp >> 8) & 0xFF, (stamp >> 16) & 0xFF))
        return head + b"".join(op.fetch_as.pack(values.get(op.full_name, 0.0)) for op in block.ops)
