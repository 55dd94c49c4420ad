"""The simulated firmware's memory subsystem and uploaded trajectories.

Over UDP, unmodified cflib lists the memories, reads and writes the EEPROM config block and the
flow deck's 1-wire memory, queries the deck memory, uploads a trajectory and flies it with the
high-level commander; the flight is checked against the simulator's ground truth. In simulated
time (no sockets), the commanded setpoints are checked against the uploaded polynomials,
evaluated here independently of the simulator's planner, for time scale, reversal, relative
position and yaw, and the compressed format.
"""

from __future__ import annotations

import errno
import math
import random
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.mem import CompressedSegment, CompressedStart, MemoryElement, Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.firmware.planner import PlanState
from cfvision.sim.physics.vehicle import TruePose
from cfvision.sim.wire.crtp import CrtpPacket, Port
from cfvision.sim.wire.memory import (
    EEPROM_SIZE,
    OW_MAX_SIZE,
    TRAJECTORY_MEMORY_SIZE,
    ConfigBlock,
    MemoryType,
)
from cfvision.sim.wire.protocol import CrazyflieProtocol
from cfvision.sim.world.world import World
from tests.sim.test_sim_firmware import Radio

# The figure eight of cflib's examples/autonomy/autonomous_sequence_high_level.py (bitcraze/
# crazyflie-lib-python, MIT licence): duration, then 8 coefficients each of x, y, z, yaw.
# fmt: off
FIGURE8 = [
    [1.050000, 0.000000, -0.000000, 0.000000, -0.000000, 0.830443, -0.276140, -0.384219, 0.180493, -0.000000, 0.000000, -0.000000, 0.000000, -1.356107, 0.688430, 0.587426, -0.329106] + [0.0] * 16,  # noqa: E501
    [0.710000, 0.396058, 0.918033, 0.128965, -0.773546, 0.339704, 0.034310, -0.026417, -0.030049, -0.445604, -0.684403, 0.888433, 1.493630, -1.361618, -0.139316, 0.158875, 0.095799] + [0.0] * 16,  # noqa: E501
    [0.620000, 0.922409, 0.405715, -0.582968, -0.092188, -0.114670, 0.101046, 0.075834, -0.037926, -0.291165, 0.967514, 0.421451, -1.086348, 0.545211, 0.030109, -0.050046, -0.068177] + [0.0] * 16,  # noqa: E501
    [0.700000, 0.923174, -0.431533, -0.682975, 0.177173, 0.319468, -0.043852, -0.111269, 0.023166, 0.289869, 0.724722, -0.512011, -0.209623, -0.218710, 0.108797, 0.128756, -0.055461] + [0.0] * 16,  # noqa: E501
    [0.560000, 0.405364, -0.834716, 0.158939, 0.288175, -0.373738, -0.054995, 0.036090, 0.078627, 0.450742, -0.385534, -0.954089, 0.128288, 0.442620, 0.055630, -0.060142, -0.076163] + [0.0] * 16,  # noqa: E501
    [0.560000, 0.001062, -0.646270, -0.012560, -0.324065, 0.125327, 0.119738, 0.034567, -0.063130, 0.001593, -1.031457, 0.015159, 0.820816, -0.152665, -0.130729, -0.045679, 0.080444] + [0.0] * 16,  # noqa: E501
    [0.700000, -0.402804, -0.820508, -0.132914, 0.236278, 0.235164, -0.053551, -0.088687, 0.031253, -0.449354, -0.411507, 0.902946, 0.185335, -0.239125, -0.041696, 0.016857, 0.016709] + [0.0] * 16,  # noqa: E501
    [0.620000, -0.921641, -0.464596, 0.661875, 0.286582, -0.228921, -0.051987, 0.004669, 0.038463, -0.292459, 0.777682, 0.565788, -0.432472, -0.060568, -0.082048, -0.009439, 0.041158] + [0.0] * 16,  # noqa: E501
    [0.710000, -0.923935, 0.447832, 0.627381, -0.259808, -0.042325, -0.032258, 0.001420, 0.005294, 0.288570, 0.873350, -0.515586, -0.730207, -0.026023, 0.288755, 0.215678, -0.148061] + [0.0] * 16,  # noqa: E501
    [1.053185, -0.398611, 0.850510, -0.144007, -0.485368, -0.079781, 0.176330, 0.234482, -0.153567, 0.447039, -0.532729, -0.855023, 0.878509, 0.775168, -0.391051, -0.713519, 0.391628] + [0.0] * 16,  # noqa: E501
]
# fmt: on
FIGURE8_DURATION_S = sum(row[0] for row in FIGURE8)
# The compressed square-ish loop of cflib's autonomous_sequence_high_level_compressed.py.
_A, _B, _C = 0.9, 0.5, 0.5
COMPRESSED = [
    CompressedStart(0.0, 0.0, 0.0, 0.0),
    CompressedSegment(2.0, [0.0, 1.0, 1.0], [0.0, _A, 0.0], [], []),
    CompressedSegment(2.0, [1.0, _B, 0.0], [-_A, -_C, 0.0], [], []),
    CompressedSegment(2.0, [-_B, -1.0, -1.0], [_C, _A, 0.0], [], []),
    CompressedSegment(2.0, [-1.0, 0.0, 0.0], [-_A, 0.0, 0.0], [], []),
]


def figure8_pieces() -> list[Poly4D]:
    return [
        Poly4D(
            row[0],
            Poly4D.Poly(row[1:9]),
            Poly4D.Poly(row[9:17]),
            Poly4D.Poly(row[17:25]),
            Poly4D.Poly(row[25:33]),
        )
        for row in FIGURE8
    ]


def figure8_at(t_s: float) -> np.ndarray:
    """x, y, z, yaw of the figure eight `t_s` after its start (held at the end), from the
    coefficient table."""
    t = min(max(t_s, 0.0), FIGURE8_DURATION_S)
    for row in FIGURE8:
        if t <= row[0] or row is FIGURE8[-1]:
            tau = min(t, row[0])
            return np.array(
                [
                    np.polynomial.polynomial.polyval(tau, row[1 + 8 * a : 9 + 8 * a])
                    for a in range(4)
                ]
            )
        t -= row[0]
    raise AssertionError("unreachable")


def bezier_at(points: list[float], u: float) -> float:
    """A Bezier curve in Bernstein form, u in [0, 1]."""
    n = len(points) - 1
    return sum(math.comb(n, i) * (1 - u) ** (n - i) * u**i * p for i, p in enumerate(points))


def compressed_at(t_s: float) -> tuple[float, float]:
    """x, y of the compressed example loop `t_s` after its start (held at the end)."""
    t = min(max(t_s, 0.0), 8.0)
    x0 = y0 = 0.0
    for segment in COMPRESSED[1:]:
        assert isinstance(segment, CompressedSegment)
        if t <= segment.duration or segment is COMPRESSED[-1]:
            u = min(t / segment.duration, 1.0)
            return bezier_at([x0, *segment.x], u), bezier_at([y0, *segment.y], u)
        t -= segment.duration
        x0, y0 = segment.x[-1], segment.y[-1]
    raise AssertionError("unreachable")


# -- in simulated time ------------------------------------------------------------------------


@pytest.fixture
def world() -> World:
    w = World(seed=7)
    w.run_for(0.1)
    return w


def mem_packet(world: World, channel: int, payload: bytes) -> bytes:
    """One memory-port packet through the protocol layer, as the link delivers it; the reply."""
    protocol = CrazyflieProtocol(world)
    replies = protocol.handle(CrtpPacket(Port.MEM, channel, payload), world.t_s)
    assert len(replies) == 1 and replies[0].port == Port.MEM and replies[0].channel == channel
    return replies[0].data


def upload(world: World, data: bytes, addr: int = 0) -> None:
    """Writes `data` to the trajectory memory (id 1) in cflib-sized chunks over the protocol."""
    for offset in range(0, len(data), 24):
        reply = mem_packet(
            world, 2, struct.pack("<BI", 1, addr + offset) + data[offset : offset + 24]
        )
        assert reply[5] == 0


def figure8_bytes() -> bytes:
    return b"".join(bytes(p.pack()) for p in figure8_pieces())


def fly_and_record(
    world: World, radio: Radio, start: Callable[[], None], duration_s: float
) -> tuple[np.ndarray, list[TruePose], list[tuple[float, float, float, float]], float]:
    """Takes off to 1 m, starts the trajectory, records setpoints and truth every 10 ms."""
    radio.hl.takeoff(1.0, 2.0)
    world.run_for(3.0)
    hover = np.array(
        [world.firmware._hl_pos[0], world.firmware._hl_pos[1], 1.0, world.firmware._hl_yaw]
    )
    t0 = world.t_s
    start()
    setpoints: list[tuple[float, float, float, float]] = []
    truths: list[TruePose] = []
    while world.t_s < t0 + duration_s:
        world.run_for(0.01)
        sp = world.firmware.active_setpoint
        setpoints.append((world.t_s - t0, sp.x_m, sp.y_m, sp.z_m))
        truths.append(world.truth())
    return hover, truths, setpoints, t0


def test_figure8_setpoints_follow_the_uploaded_polynomials(world: World) -> None:
    radio = Radio(world)
    upload(world, figure8_bytes())
    radio.hl.define_trajectory(3, 0, len(FIGURE8))
    hover, _, setpoints, _ = fly_and_record(
        world,
        radio,
        lambda: radio.hl.start_trajectory(3, 1.0, relative_position=True),
        FIGURE8_DURATION_S + 1.0,
    )
    assert world.firmware.planner.state == PlanState.FLYING
    worst = 0.0
    for t, x, y, z in setpoints:
        expected = figure8_at(t)[:3] + hover[:3]
        worst = max(worst, math.dist((x, y, z), expected))
    assert worst < 1e-5
    # The figure spans about 1.85 m x 0.9 m: the setpoints did travel it, then held the end.
    xs = [sp[1] for sp in setpoints]
    assert max(xs) - min(xs) > 1.8
    assert world.firmware.planner.is_finished(world.t_s)


@pytest.mark.parametrize(("time_scale", "backwards"), [(2.0, False), (2.0, True), (0.8, True)])
def test_time_scale_and_reversal(world: World, time_scale: float, backwards: bool) -> None:
    radio = Radio(world)
    upload(world, figure8_bytes())
    radio.hl.define_trajectory(0, 0, len(FIGURE8))
    duration = FIGURE8_DURATION_S * time_scale
    hover, _, setpoints, _ = fly_and_record(
        world,
        radio,
        lambda: radio.hl.start_trajectory(
            0, time_scale, relative_position=True, reversed=backwards
        ),
        duration + 0.5,
    )
    # Reversed: from the figure's end back to its start. Either way shifted so that it begins
    # at the hover point.
    begin = FIGURE8_DURATION_S if backwards else 0.0
    shift = hover[:3] - figure8_at(begin)[:3]
    worst = 0.0
    for t, x, y, z in setpoints:
        along = FIGURE8_DURATION_S - t / time_scale if backwards else t / time_scale
        expected = figure8_at(along)[:3] + shift
        worst = max(worst, math.dist((x, y, z), expected))
    assert worst < 1e-5
    plan = world.firmware.planner.trajectory
    assert plan is not None and plan.duration_s == pytest.approx(duration)


def test_relative_yaw_turns_the_figure(world: World) -> None:
    radio = Radio(world)
    upload(world, figure8_bytes())
    radio.hl.define_trajectory(1, 0, len(FIGURE8))
    radio.hl.takeoff(1.0, 2.0, yaw=math.pi / 2)
    world.run_for(3.0)
    x0, y0 = world.firmware._hl_pos[0], world.firmware._hl_pos[1]
    t0 = world.t_s
    radio.hl.start_trajectory(1, 1.0, relative_position=True, relative_yaw=True)
    worst = 0.0
    while world.t_s < t0 + FIGURE8_DURATION_S:
        world.run_for(0.05)
        sp = world.firmware.active_setpoint
        fx, fy, _, _ = figure8_at(world.t_s - t0)
        # Turned a quarter left about the figure's origin, then moved to the hover point.
        worst = max(worst, math.dist((sp.x_m, sp.y_m), (x0 - fy, y0 + fx)))
        assert sp.yaw_deg == pytest.approx(90.0, abs=1e-3)
    assert worst < 1e-5


def test_compressed_trajectory(world: World) -> None:
    radio = Radio(world)
    upload(world, b"".join(bytes(e.pack()) for e in COMPRESSED), addr=512)
    radio.hl.define_trajectory(
        2, 512, len(COMPRESSED), type=HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED
    )
    hover, _, setpoints, _ = fly_and_record(
        world, radio, lambda: radio.hl.start_trajectory(2, 1.0, relative_position=True), 9.0
    )
    worst = 0.0
    for t, x, y, z in setpoints:
        ex, ey = compressed_at(t)
        worst = max(worst, math.dist((x, y, z), (ex + hover[0], ey + hover[1], 1.0)))
    # Control points are stored in whole millimetres: exact for this loop's values.
    assert worst < 1e-5
    assert max(sp[1] for sp in setpoints) - hover[0] == pytest.approx(1.0, abs=0.01)


def test_compressed_refuses_time_scale_and_reversal(world: World) -> None:
    radio = Radio(world)
    upload(world, b"".join(bytes(e.pack()) for e in COMPRESSED))
    radio.hl.define_trajectory(
        2, 0, len(COMPRESSED), type=HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED
    )
    radio.hl.takeoff(1.0, 2.0)
    world.run_for(3.0)
    radio.hl.start_trajectory(2, 2.0, relative_position=True)  # ENOEXEC in the firmware
    radio.hl.start_trajectory(2, 1.0, relative_position=True, reversed=True)
    world.run_for(1.0)
    assert world.firmware.planner.trajectory is None


def test_bad_definitions_are_not_flown(world: World) -> None:
    radio = Radio(world)
    data = bytearray(figure8_bytes())
    upload(world, bytes(data))
    radio.hl.define_trajectory(0, 4000, 2)  # runs past the 4 KiB memory
    radio.hl.define_trajectory(1, 0, 0)  # no pieces
    radio.hl.define_trajectory(40, 0, 3)  # id out of range: ENOEXEC
    struct.pack_into("<f", data, 4, math.nan)
    upload(world, bytes(data), addr=2048)
    radio.hl.define_trajectory(2, 2048, len(FIGURE8))  # a NaN coefficient
    radio.hl.takeoff(1.0, 2.0)
    world.run_for(3.0)
    before = world.firmware.setpoints_dropped
    for trajectory_id in (0, 1, 2):
        radio.hl.start_trajectory(trajectory_id, 1.0, relative_position=True)
    radio.hl.start_trajectory(3, 1.0, relative_position=True)  # never defined: ignored
    radio.hl.start_trajectory(40, 1.0, relative_position=True)
    world.run_for(1.0)
    assert world.firmware.planner.trajectory is None
    assert world.firmware.setpoints_dropped == before + 3
    # Still hovering where the take-off left it.
    assert world.truth().z_m == pytest.approx(1.0, abs=0.1)


def test_figure8_flown_within_tracking_error(world: World) -> None:
    """The true path against the figure, mapped into the world through the start pose (the
    estimator's frame starts at the vehicle's first pose): at half the example's speed the
    vehicle stays within 12 cm of it (the position loop's lag; the setpoint itself is exact)."""
    radio = Radio(world)
    start_pose = world.truth()
    upload(world, figure8_bytes())
    radio.hl.define_trajectory(1, 0, len(FIGURE8))
    scale = 2.0
    hover, truths, _, t0 = fly_and_record(
        world,
        radio,
        lambda: radio.hl.start_trajectory(1, scale, relative_position=True),
        FIGURE8_DURATION_S * scale + 1.0,
    )
    c, s = math.cos(start_pose.yaw_rad), math.sin(start_pose.yaw_rad)
    errors = []
    for pose in truths:
        ex, ey, ez = figure8_at((pose.t_s - t0) / scale)[:3] + hover[:3]
        wx, wy = start_pose.x_m + c * ex - s * ey, start_pose.y_m + s * ex + c * ey
        errors.append(math.dist((pose.x_m, pose.y_m, pose.z_m), (wx, wy, ez)))
    assert max(errors) < 0.12
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.07
    assert not world.crashed


def test_malformed_memory_packets_answer_eio_or_nothing(world: World) -> None:
    protocol = CrazyflieProtocol(world)

    def handle(channel: int, payload: bytes) -> list[CrtpPacket]:
        return protocol.handle(CrtpPacket(Port.MEM, channel, payload), world.t_s)

    assert handle(0, b"") == [] and handle(1, b"\x00\x00") == [] and handle(2, b"\x00") == []
    assert handle(3, b"\x01") == []
    assert handle(0, b"\x02\x09")[0].data == b"\x02\x09"  # unknown id: echoed, no info
    # Unknown id, a read longer than a packet holds, reads and writes past the end.
    assert mem_packet(world, 1, struct.pack("<BIB", 9, 0, 4))[5] == errno.EIO
    assert mem_packet(world, 1, struct.pack("<BIB", 0, 0, 25))[5] == errno.EIO
    assert mem_packet(world, 1, struct.pack("<BIB", 0, EEPROM_SIZE - 2, 3))[5] == errno.EIO
    assert mem_packet(world, 1, struct.pack("<BIB", 3, OW_MAX_SIZE - 1, 2))[5] == errno.EIO
    write = struct.pack("<BI", 1, TRAJECTORY_MEMORY_SIZE - 4) + bytes(5)
    assert mem_packet(world, 2, write) == write[:5] + bytes((errno.EIO,))
    assert mem_packet(world, 2, struct.pack("<BI", 9, 0) + b"x")[5] == errno.EIO
    # The last bytes are there: in bounds reads and writes succeed, and read back.
    reply = mem_packet(world, 2, struct.pack("<BI", 1, TRAJECTORY_MEMORY_SIZE - 4) + b"abcd")
    assert reply[5] == 0
    reply = mem_packet(world, 1, struct.pack("<BIB", 1, TRAJECTORY_MEMORY_SIZE - 4, 4))
    assert reply[5] == 0 and reply[6:] == b"abcd"


def test_fuzzed_memory_packets_and_trajectories(world: World) -> None:
    """Random memory-port packets are answered on the memory port or ignored; random trajectory
    definitions and starts over random memory never make a non-finite setpoint."""
    rng = random.Random(13)
    protocol = CrazyflieProtocol(world)
    replies = 0
    for _ in range(3000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(31)))
        if data and rng.random() < 0.5:
            data = bytes((rng.randrange(6),)) + data[1:]
        for reply in protocol.handle(CrtpPacket(Port.MEM, rng.randrange(4), data), world.t_s):
            assert reply.port == Port.MEM
            replies += 1
    assert replies > 1000
    world.firmware.memory.trajectory.data[:] = bytes(rng.randrange(256) for _ in range(4096))
    radio = Radio(world)
    radio.hl.takeoff(1.0, 2.0)
    world.run_for(2.5)
    for _ in range(300):
        cmd = rng.choice((5, 6, 13))
        if cmd == 6:
            body = struct.pack(
                "<BBBIB",
                rng.randrange(31),
                1,
                rng.randrange(2),
                rng.randrange(4096),
                rng.randrange(40),
            )
        else:
            scale = rng.choice((1.0, 0.5, 2.0, 0.0, -1.0, math.nan, 1e30))
            body = struct.pack(
                "<BBBBBf", 0, *(rng.randrange(2) for _ in range(3)), rng.randrange(31), scale
            )
        body = body[: rng.randrange(len(body) + 1)] if rng.random() < 0.2 else body
        world.handle_command(CrtpPacket(Port.SETPOINT_HL, 0, bytes((cmd,)) + body), world.t_s)
        world.run_for(0.01)
        sp = world.firmware.active_setpoint
        assert all(math.isfinite(v) for v in (sp.x_m, sp.y_m, sp.z_m, sp.vx_mps, sp.yaw_deg))


# -- unmodified cflib over UDP ----------------------------------------------------------------


def _connect(sim: Simulator) -> SyncCrazyflie:
    return SyncCrazyflie(sim.uri, cf=Crazyflie())


class _Wait:
    """A cflib callback that records its arguments and wakes the test."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.args: tuple[Any, ...] = ()

    def __call__(self, *args: Any) -> None:
        self.args = args
        self.event.set()

    def wait(self, timeout_s: float = 5.0) -> tuple[Any, ...]:
        assert self.event.wait(timeout_s), "no callback from cflib"
        return self.args


@pytest.mark.sim(seed=11)
def test_cflib_lists_the_memories(sim: Simulator) -> None:
    with _connect(sim) as scf:
        mems = scf.cf.mem.mems
        listed = [(m.id, m.type, m.size) for m in mems]
    assert listed == [
        (0, MemoryElement.TYPE_I2C, 0x1FFF),
        (1, MemoryElement.TYPE_TRAJ, 4096),
        (2, MemoryElement.TYPE_MEMORY_TESTER, 4096),
        (3, MemoryElement.TYPE_1W, 112),
        (4, MemoryElement.TYPE_DECK_MEMORY, 0x50000000),
        (5, MemoryElement.TYPE_DECKCTRL_DFU, 0x18000),
    ]
    assert [m.type for m in sim.world.firmware.memory.memories] == [t for _, t, _ in listed]


@pytest.mark.sim(seed=11)
def test_cflib_reads_and_writes_the_eeprom(sim: Simulator) -> None:
    with _connect(sim) as scf:
        eeprom = scf.cf.mem.get_mems(MemoryElement.TYPE_I2C)[0]
        done = _Wait()
        eeprom.update(done)
        done.wait()
        assert eeprom.valid
        assert eeprom.elements == {
            "version": 1,
            "radio_channel": 80,
            "radio_speed": 2,
            "pitch_trim": 0.0,
            "roll_trim": 0.0,
            "radio_address": 0xE7E7E7E7E7,
        }
        eeprom.elements.update(radio_channel=42, radio_speed=1, radio_address=0xE7E7E7E701)
        eeprom.elements.update(pitch_trim=0.5, roll_trim=-0.25)
        written = _Wait()
        eeprom.write_data(written)
        written.wait()
    # Kept for the simulator's lifetime: a new connection reads the new block back.
    with _connect(sim) as scf:
        eeprom = scf.cf.mem.get_mems(MemoryElement.TYPE_I2C)[0]
        done = _Wait()
        eeprom.update(done)
        done.wait()
        assert eeprom.valid
        assert eeprom.elements["radio_channel"] == 42
        assert eeprom.elements["radio_speed"] == 1
        assert eeprom.elements["radio_address"] == 0xE7E7E7E701
        assert eeprom.elements["pitch_trim"] == 0.5
        # Past the end of the EEPROM: the read fails.
        failed = _Wait()
        scf.cf.mem.mem_read_failed_cb.add_callback(failed)
        scf.cf.mem.read(eeprom, EEPROM_SIZE - 4, 8)
        assert failed.wait()[1] == EEPROM_SIZE - 4
    assert sim.world.firmware.memory.eeprom.config_block() == ConfigBlock(
        42, 1, 0.5, -0.25, 0xE7E7E7E701
    )


@pytest.mark.sim(seed=11)
def test_cflib_reads_the_flow_deck_one_wire_memory(sim: Simulator) -> None:
    serial = sim.world.firmware.memory.first(MemoryType.ONE_WIRE).serial()
    with _connect(sim) as scf:
        (ow,) = scf.cf.mem.get_mems(MemoryElement.TYPE_1W)
        # cflib reads the 1-wire memories while connecting.
        assert ow.valid
        assert (ow.vid, ow.pid, ow.pins) == (0xBC, 0x0F, 0)
        assert ow.elements["Board name"] == "bcFlow2"
        assert ow.addr == serial.hex().upper()
        assert scf.cf.mem.ow_search(vid=0xBC, pid=0x0F) is ow
        # Written as write_ow.py does, then read back.
        ow.vid, ow.pid = 0x00, 0x00
        ow.elements["Board name"] = "Hello deck"
        written = _Wait()
        ow.write_data(written)
        written.wait()
        ow.elements = {}
        done = _Wait()
        ow.update(done)
        done.wait()
        assert ow.valid and ow.elements["Board name"] == "Hello deck" and ow.vid == 0
        # Erased as erase_ow.py does: the header no longer checks.
        erased = _Wait()
        ow.erase(erased)
        erased.wait()
        done = _Wait()
        ow.update(done)
        done.wait()
        assert not ow.valid
    assert bytes(sim.world.firmware.memory.first(MemoryType.ONE_WIRE).data) == b"\xff" * 112


@pytest.mark.sim(seed=11)
def test_cflib_queries_the_deck_memory(sim: Simulator) -> None:
    with _connect(sim) as scf:
        (deck_mem,) = scf.cf.mem.get_mems(MemoryElement.TYPE_DECK_MEMORY)
        done = _Wait()
        deck_mem.query_decks(done)
        (decks,) = done.wait()
        # The flow deck's driver maps no deck memory: the version checks and no deck is listed.
        assert decks == {}
        (tester,) = scf.cf.mem.get_mems(MemoryElement.TYPE_MEMORY_TESTER)
        read = _Wait()
        tester.read_data(100, 60, read)
        read.wait()
        assert tester.readValidationSuccess


@pytest.mark.sim(seed=11)
def test_cflib_uploads_and_flies_the_figure8(sim: Simulator) -> None:
    """autonomous_sequence_high_level.py's flight, driven by cflib: upload, define, take off,
    start relative to the hover point, land. The true path is compared with the figure mapped
    into the world through the vehicle's start pose."""
    start_pose = sim.truth()
    with _connect(sim) as scf:
        cf = scf.cf
        trajectory_mem = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        trajectory_mem.trajectory = figure8_pieces()
        assert trajectory_mem.write_data_sync()
        assert bytes(sim.world.firmware.memory.trajectory.data[: 132 * 10]) == figure8_bytes()
        # 32 pieces do not fit in 4 KiB: the write fails.
        trajectory_mem.trajectory = figure8_pieces() * 4
        assert not trajectory_mem.write_data_sync(start_addr=0)
        cf.high_level_commander.define_trajectory(1, 0, len(FIGURE8))
        cf.supervisor.send_arming_request(True)
        time.sleep(0.5)
        cf.high_level_commander.takeoff(1.0, 2.0)
        time.sleep(3.0)
        cf.high_level_commander.start_trajectory(1, 1.0, relative_position=True)
        poses: list[TruePose] = []
        deadline = time.monotonic() + FIGURE8_DURATION_S + 1.0
        while time.monotonic() < deadline:
            poses.append(sim.truth())
            time.sleep(0.01)
        plan = sim.world.firmware.planner.trajectory
        assert plan is not None
        cf.high_level_commander.land(0.0, 2.0)
        time.sleep(2.5)
        cf.high_level_commander.stop()
    c, s = math.cos(start_pose.yaw_rad), math.sin(start_pose.yaw_rad)
    errors = []
    for pose in poses:
        if pose.t_s < plan.t_begin_s:
            continue
        ex, ey, ez = figure8_at(pose.t_s - plan.t_begin_s)[:3] + plan.shift
        wx, wy = start_pose.x_m + c * ex - s * ey, start_pose.y_m + s * ex + c * ey
        errors.append(math.dist((pose.x_m, pose.y_m, pose.z_m), (wx, wy, ez)))
    assert len(errors) > 100
    # At the example's speed (up to 1.2 m/s) the vehicle lags the figure by up to ~0.3 m; it
    # flew the figure, not a hover: the path spans it.
    assert max(errors) < 0.4
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.25
    xs = [p.x_m for p in poses if p.t_s >= plan.t_begin_s]
    ys = [p.y_m for p in poses if p.t_s >= plan.t_begin_s]
    assert math.hypot(max(xs) - min(xs), max(ys) - min(ys)) > 1.5
    assert sim.touchdown is not None and not sim.crashed
