"""The CRTP services packet by packet (no sockets): log block errors and every log type,
param writes by id and by name, TOC replies decoded by cflib's own TOC element classes."""

from __future__ import annotations

import errno
import struct

import pytest
from cflib.crazyflie.log import LogTocElement
from cflib.crazyflie.param import ParamTocElement

from cfvision.sim.wire.crtp import CrtpPacket, LogChannel, ParamChannel, Port
from cfvision.sim.wire.protocol import CrazyflieProtocol
from cfvision.sim.wire.toc import LOG_TYPES, log_toc, param_toc
from cfvision.sim.world.world import World


@pytest.fixture
def proto() -> CrazyflieProtocol:
    return CrazyflieProtocol(World(seed=0))


def control(proto: CrazyflieProtocol, *payload: int, extra: bytes = b"") -> int:
    (reply,) = proto.handle(CrtpPacket(Port.LOG, LogChannel.CONTROL, bytes(payload) + extra), 0.0)
    assert reply.data[0] == payload[0] and len(reply.data) == 3
    return reply.data[2]


def op(type_code: int, name: str) -> bytes:
    return struct.pack("<BH", type_code, log_toc().id_of(name))


def test_every_toc_item_decodes_with_cflib() -> None:
    for toc, element in ((log_toc(), LogTocElement), (param_toc(), ParamTocElement)):
        for ident, entry in enumerate(toc.entries):
            reply = toc.item_reply(ident)
            decoded = element(ident, reply[3:])  # cflib strips [cmd, id u16]
            assert (decoded.group, decoded.name) == (entry.group, entry.name)
    assert log_toc().crc != param_toc().crc


def test_log_block_errors(proto: CrazyflieProtocol) -> None:
    vbat = op(7, "pm.vbat")
    assert control(proto, 6, 1, extra=vbat) == 0
    assert control(proto, 6, 1, extra=vbat) == errno.EEXIST
    assert control(proto, 7, 9, extra=vbat) == errno.ENOENT  # append to a missing block
    assert control(proto, 6, 2, extra=struct.pack("<BH", 7, 9999)) == errno.ENOENT
    seven_floats = b"".join(op(7, f"stateEstimate.{n}") for n in ("x", "y", "z", "vx", "vy", "vz"))
    assert control(proto, 6, 3, extra=seven_floats) == 0  # 24 bytes
    assert control(proto, 7, 3, extra=vbat) == errno.E2BIG  # 28 > 26
    for block in range(4, 18):
        control(proto, 6, block, extra=vbat)
    assert control(proto, 6, 40, extra=vbat) == errno.ENOMEM  # 16 blocks at most
    assert control(proto, 3, 77, 1) == errno.ENOENT
    assert control(proto, 2, 1) == 0 and control(proto, 2, 1) == errno.ENOENT
    assert control(proto, 5) == 0 and not proto.log_blocks.blocks


@pytest.mark.parametrize("type_code", sorted(LOG_TYPES))
def test_every_log_type_is_packed_as_cflib_unpacks_it(
    proto: CrazyflieProtocol, type_code: int
) -> None:
    assert control(proto, 6, 1, extra=op(type_code, "pm.vbat")) == 0
    assert control(proto, 3, 1, 1) == 0  # every 10 ms
    packets = proto.poll(0.0105)
    assert len(packets) == 1
    data = packets[0].data
    assert data[0] == 1 and int.from_bytes(data[1:4], "little") == 10  # timestamp in ms
    value = struct.unpack(LogTocElement.get_unpack_string_from_id(type_code), data[4:])[0]
    vbat = proto._onboard.telemetry()["pm.vbat"]
    if type_code in (7, 8):
        assert value == pytest.approx(vbat, abs=0.01)
    else:
        assert value == int(vbat)  # integers take the value as a C cast would


def test_period_zero_runs_a_block_once(proto: CrazyflieProtocol) -> None:
    control(proto, 6, 1, extra=op(7, "pm.vbat"))
    control(proto, 3, 1, 0)
    assert len(proto.poll(0.0)) == 1
    assert proto.poll(5.0) == []


def test_param_write_echo_read_and_set_by_name(proto: CrazyflieProtocol) -> None:
    world = proto._onboard
    assert isinstance(world, World)
    toc = world.params.toc
    ident = toc.id_of("pm.lowVoltage")
    write = CrtpPacket(Port.PARAM, ParamChannel.WRITE, struct.pack("<Hf", ident, 3.4))
    assert proto.handle(write, 0.0) == [write]
    (read,) = proto.handle(CrtpPacket(Port.PARAM, ParamChannel.READ, struct.pack("<H", ident)), 0.0)
    assert read.data[2] == 0 and struct.unpack("<f", read.data[3:])[0] == pytest.approx(3.4)
    ro = toc.id_of("deck.bcFlow2")
    assert (
        proto.handle(CrtpPacket(Port.PARAM, ParamChannel.WRITE, struct.pack("<HB", ro, 0)), 0.0)
        == []
    )
    assert world.params.get("deck.bcFlow2") == 1.0
    # cflib's set_value_raw: [0, group\0name\0, type, value] on the misc channel.
    by_name = b"\x00stabilizer\x00stop\x00" + struct.pack("<BB", 0x08, 1)
    (reply,) = proto.handle(CrtpPacket(Port.PARAM, ParamChannel.MISC, by_name), 0.0)
    assert reply.data[-1] == 0 and world.params.get("stabilizer.stop") == 1.0
