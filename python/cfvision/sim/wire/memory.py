"""The memory subsystem of the simulated firmware: the memories a Crazyflie 2.1 with a flow deck
v2 lists on CRTP port 4, in the firmware's registration order, each with the firmware's bounds
checks.

The firmware (crazyflie-firmware, src/modules/src/mem.c and crtp_mem.c) numbers memories in the
order their modules register at boot (system.c): the EEPROM (configblockInit), the trajectory
memory (commanderInit -> crtp_commander_high_level.c), the memory tester (memInit), one 1-wire
memory per deck found (deckInfoInit -> deck_backend_onewire.c), the deck memory
(deck_memory.c) and the DeckCtrl DFU memory (deckctrl_dfu_memory.c).

Channel 0 answers the number of memories and each one's type, size and serial; channel 1 reads
(`[id, addr u32, len]` -> `[id, addr, status, data...]`) and channel 2 writes
(`[id, addr, data...]` -> `[id, addr, status]`); status is 0 or EIO. Where the firmware asserts
or overruns a buffer (an unknown memory id, a read longer than a packet holds) the simulator
answers EIO instead. Contents live as long as the simulator does.
"""

from __future__ import annotations

import errno
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from cfvision.sim.wire.crtp import MAX_PAYLOAD_BYTES, CrtpPacket, Port


class MemoryType(IntEnum):
    """mem.h, MemoryType_t."""

    EEPROM = 0x00
    ONE_WIRE = 0x01
    TRAJECTORY = 0x12
    TESTER = 0x15
    DECK_MEMORY = 0x19
    DECKCTRL_DFU = 0x20


class MemChannel(IntEnum):
    INFO = 0
    READ = 1
    WRITE = 2


_CMD_GET_NBR = 1
_CMD_GET_INFO = 2
# The info reply carries at least 8 serial bytes (old clients expect them), at most 12.
_SERIAL_MIN = 8
_SERIAL_MAX = 12
_READ_HEADER = struct.Struct("<BIB")  # id, address, length
_WRITE_HEADER = struct.Struct("<BI")  # id, address
_STATUS_OK = 0
# A read reply is 6 header bytes and the data: 24 bytes at most in one packet.
MAX_READ_BYTES = MAX_PAYLOAD_BYTES - 6


class Memory:
    """One registered memory handler: its type, size, serial, read and write (MemoryHandlerDef_t).
    A handler without read or write refuses them, as the firmware's NULL function does."""

    type: MemoryType

    @property
    def size(self) -> int:
        raise NotImplementedError

    def serial(self) -> bytes:
        return b""

    def read(self, addr: int, length: int) -> bytes | None:
        return None

    def write(self, addr: int, data: bytes) -> bool:
        return False


def _in_bounds(addr: int, length: int, size: int) -> bool:
    return addr + length <= size


# -- EEPROM: the config block (configblockeeprom.c) -----------------------------------------------

EEPROM_SIZE = 0x1FFF  # eeprom.h
CONFIG_MAGIC = 0x43427830  # "0xBC" in ASCII, little-endian
CONFIG_VERSION = 1
# v1: magic, version, radio channel, radio speed, pitch trim, roll trim, address upper byte and
# lower word, then a modulo-256 checksum of everything before it.
_CONFIG_V1 = struct.Struct("<IBBBffBI")
CONFIG_BLOCK_BYTES = _CONFIG_V1.size + 1


@dataclass(frozen=True)
class ConfigBlock:
    """The radio settings and trims the firmware reads from the EEPROM at boot. Defaults are the
    firmware's (config.h): channel 80, 2 Mbit/s (RADIO_RATE_2M = 2), address 0xE7E7E7E7E7."""

    radio_channel: int = 80
    radio_speed: int = 2
    pitch_trim: float = 0.0
    roll_trim: float = 0.0
    radio_address: int = 0xE7E7E7E7E7

    def pack(self) -> bytes:
        body = _CONFIG_V1.pack(
            CONFIG_MAGIC,
            CONFIG_VERSION,
            self.radio_channel,
            self.radio_speed,
            self.pitch_trim,
            self.roll_trim,
            (self.radio_address >> 32) & 0xFF,
            self.radio_address & 0xFFFFFFFF,
        )
        return body + bytes((sum(body) & 0xFF,))

    @classmethod
    def unpack(cls, data: bytes) -> ConfigBlock | None:
        """The block at the start of `data`, or None when its magic, version or checksum is wrong
        (the firmware then falls back to the defaults)."""
        if len(data) < CONFIG_BLOCK_BYTES:
            return None
        body = data[: _CONFIG_V1.size]
        magic, version, channel, speed, pitch, roll, upper, lower = _CONFIG_V1.unpack(body)
        if magic != CONFIG_MAGIC or version != CONFIG_VERSION:
            return None
        if data[_CONFIG_V1.size] != sum(body) & 0xFF:
            return None
        return cls(channel, speed, pitch, roll, (upper << 32) | lower)


class EepromMemory(Memory):
    """The 8 KiB I2C EEPROM, mapped raw (MEM_TYPE_EEPROM): the config block at 0, the rest erased.
    The firmware's persistent-parameter store (storage.c) uses addresses 1024 onwards; the
    simulator keeps persistent parameters elsewhere, so that range reads erased here."""

    type = MemoryType.EEPROM

    def __init__(self, config: ConfigBlock | None = None) -> None:
        self.data = bytearray(b"\xff" * EEPROM_SIZE)
        block = (config if config is not None else ConfigBlock()).pack()
        self.data[: len(block)] = block

    @property
    def size(self) -> int:
        return EEPROM_SIZE

    def config_block(self) -> ConfigBlock | None:
        return ConfigBlock.unpack(bytes(self.data[:CONFIG_BLOCK_BYTES]))

    def read(self, addr: int, length: int) -> bytes | None:
        if not _in_bounds(addr, length, EEPROM_SIZE):
            return None
        return bytes(self.data[addr : addr + length])

    def write(self, addr: int, data: bytes) -> bool:
        if not _in_bounds(addr, len(data), EEPROM_SIZE):
            return False
        self.data[addr : addr + len(data)] = data
        return True


# -- 1-wire deck memory (deck_backend_onewire.c, docs/functional-areas/deck_memory_format.md) -----

OW_MAX_SIZE = 112  # ow.h
_DECK_INFO_HEADER_ID = 0xEB
_DECK_INFO_NAME = 1
_DECK_INFO_REVISION = 2
_DS28E05_FAMILY = 0x0D  # the 1-wire EEPROM on Bitcraze decks


def _crc8_low(data: bytes) -> int:
    """The deck format's checksums: the low byte of the CRC-32."""
    return zlib.crc32(data) & 0xFF


def _maxim_crc8(data: bytes) -> int:
    """The 1-wire ROM code's CRC (Dallas/Maxim, polynomial x^8 + x^5 + x^4 + 1, reflected)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8C if crc & 1 else crc >> 1
    return crc


@dataclass(frozen=True)
class DeckInfo:
    """What a deck's 1-wire memory says about it."""

    vid: int
    pid: int
    name: str
    revision: str
    used_pins: int = 0

    def image(self) -> bytes:
        """The memory's content: header (0xEB, used pins, VID, PID, CRC) and the key/value area
        (version 0, length, elements, CRC), the rest erased."""
        header = struct.pack("<BIBB", _DECK_INFO_HEADER_ID, self.used_pins, self.vid, self.pid)
        header += bytes((_crc8_low(header),))
        elements = b""
        for key, text in ((_DECK_INFO_NAME, self.name), (_DECK_INFO_REVISION, self.revision)):
            value = text.encode("latin-1")
            elements += bytes((key, len(value))) + value
        tlv = bytes((0, len(elements))) + elements
        tlv += bytes((_crc8_low(tlv),))
        content = header + tlv
        if len(content) > OW_MAX_SIZE:
            raise ValueError(
                f"deck info: {len(content)} bytes, a 1-wire memory holds {OW_MAX_SIZE}"
            )
        return content + b"\xff" * (OW_MAX_SIZE - len(content))


# The flow deck v2 as its driver knows it (flowdeck_v1v2.c: VID 0xBC, PID 0x0F, "bcFlow2"). The
# revision and used pins are plausible constants: the firmware does not check them.
FLOW_DECK_V2 = DeckInfo(vid=0xBC, pid=0x0F, name="bcFlow2", revision="A")


class OneWireMemory(Memory):
    """One deck's 1-wire EEPROM (MEM_TYPE_OW), 112 bytes, with its 8-byte ROM code as serial.
    Registered whatever its content, so a blank or erased memory can be written again."""

    type = MemoryType.ONE_WIRE

    def __init__(self, info: DeckInfo, rom_id: bytes = b"\x4f\x2a\x91\x13\x00\x00") -> None:
        if len(rom_id) != 6:
            raise ValueError(f"rom_id: 6 bytes, got {len(rom_id)}")
        self.data = bytearray(info.image())
        rom = bytes((_DS28E05_FAMILY,)) + rom_id
        self._serial = rom + bytes((_maxim_crc8(rom),))

    @property
    def size(self) -> int:
        return OW_MAX_SIZE

    def serial(self) -> bytes:
        return self._serial

    def read(self, addr: int, length: int) -> bytes | None:
        if not _in_bounds(addr, length, OW_MAX_SIZE):
            return None
        return bytes(self.data[addr : addr + length])

    def write(self, addr: int, data: bytes) -> bool:
        if not _in_bounds(addr, len(data), OW_MAX_SIZE):
            return False
        self.data[addr : addr + len(data)] = data
        return True


# -- trajectory memory (crtp_commander_high_level.c) ----------------------------------------------

TRAJECTORY_MEMORY_SIZE = 4096


class TrajectoryMemory(Memory):
    """The high-level commander's trajectory store (MEM_TYPE_TRAJ): 4 KiB of RAM, zeroed at boot,
    that define_trajectory points into."""

    type = MemoryType.TRAJECTORY

    def __init__(self) -> None:
        self.data = bytearray(TRAJECTORY_MEMORY_SIZE)

    @property
    def size(self) -> int:
        return TRAJECTORY_MEMORY_SIZE

    def read(self, addr: int, length: int) -> bytes | None:
        if not _in_bounds(addr, length, TRAJECTORY_MEMORY_SIZE):
            return None
        return bytes(self.data[addr : addr + length])

    def write(self, addr: int, data: bytes) -> bool:
        if not _in_bounds(addr, len(data), TRAJECTORY_MEMORY_SIZE):
            return False
        self.data[addr : addr + len(data)] = data
        return True


# -- memory tester (mem.c) ------------------------------------------------------------------------

MEM_TESTER_SIZE = 0x1000


class MemoryTester(Memory):
    """MEM_TYPE_TESTER: reads give the low byte of each address, writes are checked against the
    same pattern and mismatches counted (the firmware's memTst.errCntW; memTst.resetW clears)."""

    type = MemoryType.TESTER

    def __init__(self) -> None:
        self.write_error_count = 0

    @property
    def size(self) -> int:
        return MEM_TESTER_SIZE

    def read(self, addr: int, length: int) -> bytes | None:
        return bytes((addr + i) & 0xFF for i in range(length))

    def write(self, addr: int, data: bytes) -> bool:
        # One error per packet at most: the firmware stops checking at the first mismatch.
        if any(byte != (addr + i) & 0xFF for i, byte in enumerate(data)):
            self.write_error_count += 1
        return True


# -- deck memory (deck_memory.c, docs/functional-areas/memory-subsystem/MEM_TYPE_DECK_MEM.md) -----

DECK_MEM_MAX_SIZE = 0x10000000
DECK_MAX_COUNT = 4
DECK_MEMORY_VERSION = 3
_DECK_MEMORY_INFO_BYTES = 0x20


class DeckMemory(Memory):
    """MEM_TYPE_DECK_MEM: an info section at 0 (version 3, then a main and a secondary record of
    32 bytes per installed deck), a command section at 0x1000, and a window of 256 MiB per deck
    memory. Only decks whose driver maps memory (the AI deck, say) fill their records; the flow
    deck's driver maps none, so its records are zero and reads of its windows fail."""

    type = MemoryType.DECK_MEMORY

    def __init__(self, deck_count: int) -> None:
        if not 0 <= deck_count <= DECK_MAX_COUNT:
            raise ValueError(f"deck_count: 0..{DECK_MAX_COUNT}, got {deck_count}")
        self.deck_count = deck_count
        # No installed deck maps memory: every record stays zero ("is valid" clear).
        self._info = bytes((DECK_MEMORY_VERSION,)) + bytes(2 * _DECK_MEMORY_INFO_BYTES * deck_count)

    @property
    def size(self) -> int:
        return DECK_MEM_MAX_SIZE * (DECK_MAX_COUNT + 1)

    def read(self, addr: int, length: int) -> bytes | None:
        # The firmware assumes a read stays within one section, and so does this.
        if addr // DECK_MEM_MAX_SIZE == 0:
            chunk = self._info[addr : addr + length]
            return chunk + bytes(length - len(chunk))
        return None  # a deck window: no deck here maps memory

    def write(self, addr: int, data: bytes) -> bool:
        # Command-section bytes for decks without mapped memory have nothing to act on (the
        # firmware would dereference a null definition); writes to deck windows fail.
        return addr // DECK_MEM_MAX_SIZE == 0


# -- DeckCtrl DFU memory (deckctrl_dfu_memory.c) --------------------------------------------------

_DECKCTRL_MEM_OFFSET = 0x10000
_DECKCTRL_MEM_SIZE = 0x8000
_DECKCTRL_VERSION = 1
_DECKCTRL_STATUS_CAN_ENABLE_DFU = 1 << 1
_DECKCTRL_CMD_BYTE = 3


class DeckCtrlDfuMemory(Memory):
    """MEM_TYPE_DECKCTRL_DFU, registered whatever decks are present: a status area (version, the
    number of DeckCtrl decks, status, command) and the DFU window of a DeckCtrl deck's MCU. With
    no DeckCtrl deck (a flow deck v2 is a 1-wire deck) the count is 0, DFU could be enabled, no
    DFU device answers so the window fails, and a mode command, which on a real Crazyflie cuts
    the deck power and so reboots it, is refused: the simulator does not power-cycle."""

    type = MemoryType.DECKCTRL_DFU

    @property
    def size(self) -> int:
        return _DECKCTRL_MEM_OFFSET + _DECKCTRL_MEM_SIZE

    def read(self, addr: int, length: int) -> bytes | None:
        if addr >= _DECKCTRL_MEM_OFFSET:
            return None
        status = {0: _DECKCTRL_VERSION, 1: 0, 2: _DECKCTRL_STATUS_CAN_ENABLE_DFU}
        return bytes(status.get(addr + i, 0) for i in range(length))

    def write(self, addr: int, data: bytes) -> bool:
        if addr >= _DECKCTRL_MEM_OFFSET:
            return False
        index = _DECKCTRL_CMD_BYTE - addr
        return not (0 <= index < len(data) and data[index] & 0x03)


# -- the subsystem --------------------------------------------------------------------------------


class MemorySubsystem:
    """The registered memories and the CRTP memory port's three channels."""

    def __init__(self, memories: Sequence[Memory]) -> None:
        self.memories = list(memories)

    @classmethod
    def crazyflie_21(cls, decks: Sequence[DeckInfo] = (FLOW_DECK_V2,)) -> MemorySubsystem:
        """The memories of a Crazyflie 2.1 with these 1-wire decks, in registration order."""
        trajectory = TrajectoryMemory()
        memories: list[Memory] = [EepromMemory(), trajectory, MemoryTester()]
        for i, deck in enumerate(decks):
            memories.append(OneWireMemory(deck, rom_id=bytes((0x4F + i, 0x2A, 0x91, 0x13, 0, 0))))
        memories += [DeckMemory(len(decks)), DeckCtrlDfuMemory()]
        return cls(memories)

    def first(self, memory_type: MemoryType) -> Memory:
        """The first memory of a type (KeyError if none)."""
        for memory in self.memories:
            if memory.type == memory_type:
                return memory
        raise KeyError(f"no memory of type {memory_type.name}")

    @property
    def trajectory(self) -> TrajectoryMemory:
        memory = self.first(MemoryType.TRAJECTORY)
        assert isinstance(memory, TrajectoryMemory)
        return memory

    @property
    def eeprom(self) -> EepromMemory:
        memory = self.first(MemoryType.EEPROM)
        assert isinstance(memory, EepromMemory)
        return memory

    def _get(self, mem_id: int) -> Memory | None:
        return self.memories[mem_id] if mem_id < len(self.memories) else None

    def handle(self, packet: CrtpPacket) -> list[CrtpPacket]:
        """The replies to one memory-port packet; malformed ones get none."""
        if packet.channel == MemChannel.INFO:
            return self._info(packet.data)
        if packet.channel == MemChannel.READ:
            return self._read(packet.data)
        if packet.channel == MemChannel.WRITE:
            return self._write(packet.data)
        return []

    def _info(self, data: bytes) -> list[CrtpPacket]:
        if data[:1] == bytes((_CMD_GET_NBR,)):
            payload = bytes((_CMD_GET_NBR, len(self.memories)))
        elif data[:1] == bytes((_CMD_GET_INFO,)) and len(data) >= 2:
            mem_id = data[1]
            memory = self._get(mem_id)
            if memory is None:
                payload = data[:2]  # crtp_mem.md: an unknown id is answered with itself
            else:
                serial = memory.serial()[:_SERIAL_MAX].ljust(_SERIAL_MIN, b"\0")
                payload = struct.pack("<BBBI", _CMD_GET_INFO, mem_id, memory.type, memory.size)
                payload += serial
        else:
            return []
        return [CrtpPacket(Port.MEM, MemChannel.INFO, payload)]

    def _read(self, data: bytes) -> list[CrtpPacket]:
        if len(data) < _READ_HEADER.size:
            return []
        mem_id, addr, length = _READ_HEADER.unpack_from(data)
        memory = self._get(mem_id)
        result = None
        if memory is not None and length <= MAX_READ_BYTES:
            result = memory.read(addr, length)
        head = data[:5]
        if result is None or len(result) != length:
            return [CrtpPacket(Port.MEM, MemChannel.READ, head + bytes((errno.EIO,)))]
        return [CrtpPacket(Port.MEM, MemChannel.READ, head + bytes((_STATUS_OK,)) + result)]

    def _write(self, data: bytes) -> list[CrtpPacket]:
        if len(data) < _WRITE_HEADER.size:
            return []
        mem_id, addr = _WRITE_HEADER.unpack_from(data)
        memory = self._get(mem_id)
        ok = memory is not None and memory.write(addr, bytes(data[_WRITE_HEADER.size :]))
        status = _STATUS_OK if ok else errno.EIO
        return [CrtpPacket(Port.MEM, MemChannel.WRITE, data[:5] + bytes((status,)))]
