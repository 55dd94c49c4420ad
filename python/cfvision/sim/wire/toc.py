"""Tables of contents (TOC) of the simulated firmware: which log variables and parameters exist,
their types, and the TOC v2 replies cflib downloads (and caches by CRC).

The TOCs are the firmware's own (`firmware_toc`, generated from its sources), so a cflib
program finds every name it would find on a Crazyflie 2.1; the simulator computes the values
of `SIMULATED_LOG` and acts on `SIMULATED_PARAMS`, the rest hold their defaults.

The values live elsewhere (`params.ParamStore` holds the params, `protocol` reads the log
variables from a telemetry snapshot); this module only names and types them.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from cfvision.sim.wire import firmware_toc

# Firmware limits the log TOC info reply announces (log.c: LOG_MAX_BLOCKS, LOG_MAX_OPS).
LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
# A TOC item reply is [cmd, id u16, type, group\0, name\0]: group + name + 2 must fit 26 bytes.
_MAX_NAME_BYTES = 26
TOC_CMD_ITEM_V2 = 2
TOC_CMD_INFO_V2 = 3
PARAM_READ_ONLY_FLAG = 0x40
PARAM_EXTENDED_FLAG = 0x10  # param.h PARAM_EXTENDED


@dataclass(frozen=True)
class VarType:
    """A wire type: its TOC code, struct format (little-endian) and byte size."""

    code: int
    fmt: str
    c_name: str

    @property
    def size(self) -> int:
        return struct.calcsize(self.fmt)

    @property
    def is_float(self) -> bool:
        return self.fmt in ("<e", "<f", "<d")

    def pack(self, value: float) -> bytes:
        """Packs `value` as this type, saturating as a careful C cast would."""
        if self.is_float:
            v = float(value)
            if self.fmt == "<e":
                # FP16 overflows above 65504: clamp rather than raise.
                v = max(-65504.0, min(65504.0, v)) if math.isfinite(v) else v
            return struct.pack(self.fmt, v)
        ivalue = math.trunc(value) if math.isfinite(float(value)) else 0
        bits = self.size * 8
        if self.fmt[1].isupper():  # unsigned
            lo, hi = 0, (1 << bits) - 1
        else:
            lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        return struct.pack(self.fmt, max(lo, min(hi, ivalue)))

    def unpack(self, data: bytes) -> float:
        return float(struct.unpack(self.fmt, data[: self.size])[0])


LOG_TYPES: dict[int, VarType] = {
    t.code: t
    for t in (
        VarType(1, "<B", "uint8_t"),
        VarType(2, "<H", "uint16_t"),
        VarType(3, "<I", "uint32_t"),
        VarType(4, "<b", "int8_t"),
        VarType(5, "<h", "int16_t"),
        VarType(6, "<i", "int32_t"),
        VarType(7, "<f", "float"),
        VarType(8, "<e", "FP16"),
    )
}
LOG_TYPE_BY_NAME = {t.c_name: t for t in LOG_TYPES.values()}

PARAM_TYPES: dict[int, VarType] = {
    t.code: t
    for t in (
        VarType(0x08, "<B", "uint8_t"),
        VarType(0x09, "<H", "uint16_t"),
        VarType(0x0A, "<I", "uint32_t"),
        VarType(0x0B, "<Q", "uint64_t"),
        VarType(0x00, "<b", "int8_t"),
        VarType(0x01, "<h", "int16_t"),
        VarType(0x02, "<i", "int32_t"),
        VarType(0x03, "<q", "int64_t"),
        VarType(0x05, "<e", "FP16"),
        VarType(0x06, "<f", "float"),
        VarType(0x07, "<d", "double"),
    )
}
PARAM_TYPE_BY_NAME = {t.c_name: t for t in PARAM_TYPES.values()}


@dataclass(frozen=True)
class TocEntry:
    group: str
    name: str
    var_type: VarType
    read_only: bool = False
    persistent: bool = False  # params: storable in EEPROM (the firmware's PARAM_PERSISTENT)

    @property
    def flags(self) -> int:
        """The TOC item's flag bits: read-only, and "extended" for a persistent param (cflib
        then asks for its extended type)."""
        return (PARAM_READ_ONLY_FLAG if self.read_only else 0) | (
            PARAM_EXTENDED_FLAG if self.persistent else 0
        )

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


class Toc:
    """An ordered TOC; the index of an entry is its TOC id."""

    def __init__(self, entries: Iterable[TocEntry], *, port: int, extra_info: bytes = b"") -> None:
        self.entries: tuple[TocEntry, ...] = tuple(entries)
        self._port = port
        self._extra_info = extra_info
        self._ids: dict[str, int] = {}
        for ident, entry in enumerate(self.entries):
            if entry.full_name in self._ids:
                raise ValueError(f"toc: {entry.full_name!r} appears twice")
            if len(entry.group) + len(entry.name) + 2 > _MAX_NAME_BYTES:
                raise ValueError(f"toc: {entry.full_name!r} is too long for a TOC item packet")
            self._ids[entry.full_name] = ident
        self.crc = self._compute_crc()

    def _compute_crc(self) -> int:
        # A cache key, as the firmware's: it must change whenever the TOC changes, and the log
        # and param TOCs must differ because cflib keeps both in one cache directory.
        crc = zlib.crc32(bytes((self._port,)))
        for entry in self.entries:
            item = (
                bytes((entry.var_type.code | entry.flags,))
                + f"{entry.group}\0{entry.name}".encode()
            )
            crc = zlib.crc32(item, crc)
        return crc & 0xFFFFFFFF

    def __len__(self) -> int:
        return len(self.entries)

    def id_of(self, full_name: str) -> int:
        try:
            return self._ids[full_name]
        except KeyError:
            raise KeyError(f"{full_name!r} is not in the TOC") from None

    def info_reply(self) -> bytes:
        """[CMD_INFO_V2, count u16, crc u32, extra (log: max blocks, max ops)]."""
        return struct.pack("<BHI", TOC_CMD_INFO_V2, len(self.entries), self.crc) + self._extra_info

    def item_reply(self, ident: int) -> bytes:
        """[CMD_ITEM_V2, id u16, type|flags, group\\0, name\\0]; a bare command if out of range."""
        if not 0 <= ident < len(self.entries):
            return bytes((TOC_CMD_ITEM_V2,))
        entry = self.entries[ident]
        names = f"{entry.group}\0{entry.name}\0".encode("ascii")
        return (
            struct.pack("<BHB", TOC_CMD_ITEM_V2, ident, entry.var_type.code | entry.flags) + names
        )


@dataclass(frozen=True)
class ParamSpec:
    group: str
    name: str
    type_name: str
    default: float
    read_only: bool = False
    doc: str = ""
    persistent: bool = False

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


def _log(group: str, names: Sequence[str], type_name: str) -> list[TocEntry]:
    return [TocEntry(group, name, LOG_TYPE_BY_NAME[type_name]) for name in names]


# The log variables the simulator computes (world.World.telemetry), with the firmware's names and
# types. Angles in degrees and stabilizer.pitch positive nose-up, as the firmware logs them.
SIMULATED_LOG: tuple[TocEntry, ...] = tuple(
    _log("stabilizer", ("roll", "pitch", "yaw", "thrust"), "float")
    + _log(
        "stateEstimate",
        ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "roll", "pitch", "yaw"),
        "float",
    )
    + _log("kalman", ("stateX", "stateY", "stateZ", "statePX", "statePY", "statePZ"), "float")
    + _log("ctrltarget", ("x", "y", "z", "vx", "vy", "vz", "yaw"), "float")
    + _log("range", ("zrange",), "uint16_t")
    + _log("acc", ("x", "y", "z"), "float")
    + _log("gyro", ("x", "y", "z"), "float")
    + _log("pm", ("vbat",), "float")
    + _log("pm", ("vbatMV",), "uint16_t")
    + _log("pm", ("batteryLevel",), "uint8_t")
    + _log("pm", ("state",), "int8_t")
    + _log("supervisor", ("info",), "uint16_t")
    + _log("sys", ("canfly", "isFlying", "isTumbled"), "uint8_t")
)

# The params the simulator acts on, with the defaults it flies with (where the firmware's
# default comes from a config it cannot see, e.g. the estimator a flow deck selects).
SIMULATED_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("deck", "bcFlow2", "uint8_t", 1, read_only=True, doc="Flow deck v2 present"),
    ParamSpec("deck", "bcZRanger2", "uint8_t", 0, read_only=True),
    ParamSpec("kalman", "resetEstimation", "uint8_t", 0, doc="1 resets the estimator"),
    ParamSpec("kalman", "initialX", "float", 0.0),
    ParamSpec("kalman", "initialY", "float", 0.0),
    ParamSpec("kalman", "initialZ", "float", 0.0),
    ParamSpec("kalman", "initialYaw", "float", 0.0, doc="radians, as the firmware documents"),
    ParamSpec("commander", "enHighLevel", "uint8_t", 0, doc="deprecated, no effect"),
    ParamSpec("stabilizer", "estimator", "uint8_t", 2, doc="2 = Kalman"),
    ParamSpec("stabilizer", "controller", "uint8_t", 1, doc="1 = PID"),
    ParamSpec("stabilizer", "stop", "uint8_t", 0, doc="nonzero: emergency stop"),
    ParamSpec("pm", "lowVoltage", "float", 3.2, persistent=True),
    ParamSpec("pm", "criticalLowVoltage", "float", 3.0, persistent=True),
    ParamSpec("hlCommander", "vtoff", "float", 0.5),
    ParamSpec("hlCommander", "vland", "float", 0.5),
    ParamSpec("supervisor", "tmblChckEn", "uint8_t", 1),
)


def _merged_log() -> tuple[TocEntry, ...]:
    """The firmware's log TOC; the variables the simulator does not compute read as 0."""
    entries = tuple(TocEntry(g, n, LOG_TYPE_BY_NAME[t]) for g, n, t in firmware_toc.LOG)
    _all_in("SIMULATED_LOG", {e.full_name for e in SIMULATED_LOG}, entries)
    return entries


def _merged_params() -> tuple[ParamSpec, ...]:
    """The firmware's params with their flags and source defaults, the simulated ones' defaults
    and docs taking precedence."""
    simulated = {s.full_name: s for s in SIMULATED_PARAMS}
    specs = []
    for group, name, type_name, read_only, persistent, default in firmware_toc.PARAM:
        spec = ParamSpec(
            group, name, type_name, default if default is not None else 0.0, read_only,
            persistent=persistent,
        )  # fmt: skip
        own = simulated.get(spec.full_name)
        if own is not None:
            spec = dataclasses.replace(spec, default=own.default, doc=own.doc)
        specs.append(spec)
    _all_in("SIMULATED_PARAMS", set(simulated), specs)
    return tuple(specs)


def _all_in(what: str, names: set[str], entries: Iterable[TocEntry | ParamSpec]) -> None:
    # A simulated name the firmware does not define is a typo or a firmware rename: say so.
    missing = names - {e.full_name for e in entries}
    if missing:
        raise ValueError(f"{what}: not in the firmware's TOC: {sorted(missing)}")


# Every log variable and param, in TOC order.
LOG_ENTRIES: tuple[TocEntry, ...] = _merged_log()
PARAM_SPECS: tuple[ParamSpec, ...] = _merged_params()

PARAM_ENTRIES: tuple[TocEntry, ...] = tuple(
    TocEntry(s.group, s.name, PARAM_TYPE_BY_NAME[s.type_name], s.read_only, s.persistent)
    for s in PARAM_SPECS
)


def log_toc(port: int = 5) -> Toc:
    return Toc(LOG_ENTRIES, port=port, extra_info=bytes((LOG_MAX_BLOCKS, LOG_MAX_OPS)))


def param_toc(port: int = 2) -> Toc:
    return Toc(PARAM_ENTRIES, port=port)
