"""The simulated link belongs to one client, as a radio link does, and no packet moves the vehicle
that the firmware would not fly: a second sender is ignored while the first is alive, non-finite
setpoints are dropped, and random, truncated or oversized datagrams on every port and channel
are answered or ignored without an exception. Counts are bounded; the seeds are fixed."""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from collections.abc import Iterator

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.firmware.supervisor import SupervisorState
from cfvision.sim.wire.crtp import CrtpPacket, Port
from cfvision.sim.wire.protocol import CrazyflieProtocol
from cfvision.sim.wire.server import CLIENT_TIMEOUT_S, LinkCondition, UdpCrtpServer, is_loopback
from cfvision.sim.world.world import World
from tests.sim.test_sim_firmware import Radio, hover_for

_HOVER = struct.Struct("<Bffff")  # generic setpoint type 10: vx, vy, yaw rate, z
_TYPE_HOVER = 10
_NONE = LinkCondition()


def _hover_datagram(vx: float, z: float) -> bytes:
    return CrtpPacket(
        Port.COMMANDER_GENERIC, 0, _HOVER.pack(_TYPE_HOVER, vx, 0.0, 0.0, z)
    ).to_datagram()


def _udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    return sock


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


@pytest.fixture
def echo_server() -> Iterator[tuple[UdpCrtpServer, FakeClock, list[str]]]:
    """A bare server that echoes every packet, with a clock the test moves."""
    clock = FakeClock()
    events: list[str] = []
    server = UdpCrtpServer(lambda p: [p], lambda: events.append("new client"), clock=clock)
    server.open()
    yield server, clock, events
    server.close()


def _pump(server: UdpCrtpServer) -> None:
    for _ in range(5):
        server.poll(0.02, _NONE)


def test_a_second_sender_is_ignored_while_the_first_is_alive(
    echo_server: tuple[UdpCrtpServer, FakeClock, list[str]],
) -> None:
    server, clock, events = echo_server
    first, second = _udp_socket(), _udp_socket()
    try:
        first.sendto(b"\x3c\x01", ("127.0.0.1", server.port))
        _pump(server)
        assert server.client == first.getsockname()
        assert first.recv(64) == b"\x3c\x01"  # served
        for _ in range(10):
            second.sendto(b"\x3c\x02", ("127.0.0.1", server.port))
            clock.t_s += CLIENT_TIMEOUT_S / 20  # the first stays within its timeout...
            first.sendto(b"\x3c\x01", ("127.0.0.1", server.port))  # ...by speaking
            _pump(server)
        assert server.client == first.getsockname()
        assert server.packets_foreign == 10
        assert events == ["new client"]
        with pytest.raises(TimeoutError):
            second.recv(64)  # never answered
    finally:
        first.close()
        second.close()


def test_a_silent_client_is_replaced_after_the_timeout(
    echo_server: tuple[UdpCrtpServer, FakeClock, list[str]],
) -> None:
    server, clock, events = echo_server
    first, second = _udp_socket(), _udp_socket()
    try:
        first.sendto(b"\x3c\x01", ("127.0.0.1", server.port))
        _pump(server)
        clock.t_s += CLIENT_TIMEOUT_S * 0.9
        second.sendto(b"\x3c\x02", ("127.0.0.1", server.port))
        _pump(server)
        assert server.client == first.getsockname()  # silent, but not for long enough
        clock.t_s += CLIENT_TIMEOUT_S * 0.2
        second.sendto(b"\x3c\x02", ("127.0.0.1", server.port))
        _pump(server)
        assert server.client == second.getsockname()
        assert second.recv(64) == b"\x3c\x02"
        assert events == ["new client", "new client"]
    finally:
        first.close()
        second.close()


def test_a_closed_client_is_replaced_at_once_and_release_is_explicit(
    echo_server: tuple[UdpCrtpServer, FakeClock, list[str]],
) -> None:
    server, _clock, events = echo_server
    first, second, third = _udp_socket(), _udp_socket(), _udp_socket()
    try:
        first.sendto(b"\x3c\x01", ("127.0.0.1", server.port))
        _pump(server)
        first.close()  # cflib's close_link: no goodbye, the port is just gone
        second.sendto(b"\x3c\x02", ("127.0.0.1", server.port))
        _pump(server)
        if server.client != second.getsockname():
            pytest.skip("this kernel does not report ICMP errors to unconnected sockets")
        assert second.recv(64) == b"\x3c\x02"  # its very first packet was served
        server.release_client()
        third.sendto(b"\x3c\x03", ("127.0.0.1", server.port))
        _pump(server)
        assert server.client == third.getsockname()
        assert len(events) == 3
    finally:
        second.close()
        third.close()


@pytest.mark.sim(seed=11)
def test_a_hijacker_cannot_take_over_a_connected_cflib(sim: Simulator) -> None:
    received: list[float] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        config = LogConfig(name="guard", period_in_ms=20)
        config.add_variable("stateEstimate.z", "float")
        config.data_received_cb.add_callback(
            lambda t, data, cfg: received.append(data["stateEstimate.z"])
        )
        scf.cf.log.add_config(config)
        config.start()
        deadline = time.monotonic() + 3.0
        while len(received) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        owner = sim.server.client
        hijacker = _udp_socket()
        try:
            # A fast hover command, then a log reset, from another port: what once flew the
            # simulator into a wall and stopped the mission's telemetry.
            for i in range(377):
                hijacker.sendto(_hover_datagram(4.0, 0.5), ("127.0.0.1", sim.port))
                if i % 25 == 0:
                    time.sleep(0.01)  # paced, so the socket buffer does not drop them
            hijacker.sendto(
                CrtpPacket(Port.LOG, 1, bytes((5,))).to_datagram(), ("127.0.0.1", sim.port)
            )
            before = len(received)
            time.sleep(0.5)
            config.stop()
        finally:
            hijacker.close()
        assert len(received) > before  # the owner's log stream went on
    assert owner is not None and sim.server.client in (owner, None)
    assert sim.server.packets_foreign >= 300  # a few may be lost to the socket buffer
    truth = sim.truth()
    assert truth.on_ground and truth.z_m == pytest.approx(0.0, abs=1e-3)
    assert math.hypot(truth.vx_mps, truth.vy_mps) < 1e-3


@pytest.mark.sim(seed=11)
def test_cflib_reconnects_at_once_and_each_connection_is_a_new_client(sim: Simulator) -> None:
    for _ in range(3):
        with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
            scf.wait_for_params()
            assert scf.cf.platform.get_protocol_version() == 12
    assert sim.server.clients_served == 3
    assert sim.server.packets_foreign == 0


# -- non-finite setpoints ----------------------------------------------------------------------


@pytest.fixture
def world() -> World:
    w = World(seed=5)
    w.run_for(0.6)  # booted and ready to fly
    return w


def _assert_sane(world: World, ceiling_m: float) -> None:
    truth = world.truth()
    values = (truth.x_m, truth.y_m, truth.z_m, truth.vx_mps, truth.vy_mps, truth.vz_mps)
    assert all(math.isfinite(v) for v in values), truth
    assert truth.z_m < ceiling_m
    assert not world.crashed, world.crash_reason


@pytest.mark.parametrize(
    ("name", "send"),
    [
        ("hover vx NaN", lambda r: r.commander.send_hover_setpoint(math.nan, 0.0, 0.0, 0.4)),
        ("hover z NaN", lambda r: r.commander.send_hover_setpoint(0.0, 0.0, 0.0, math.nan)),
        ("hover z inf", lambda r: r.commander.send_hover_setpoint(0.0, 0.0, 0.0, math.inf)),
        ("velocity -inf", lambda r: r.commander.send_velocity_world_setpoint(-math.inf, 0, 0, 0)),
        ("position NaN", lambda r: r.commander.send_position_setpoint(0.0, math.nan, 0.4, 0.0)),
        ("zdistance NaN", lambda r: r.commander.send_zdistance_setpoint(math.nan, 0.0, 0.0, 0.4)),
        ("legacy roll NaN", lambda r: r.commander.send_setpoint(math.nan, 0.0, 0.0, 40000)),
        ("hl go_to NaN", lambda r: r.hl.go_to(math.nan, 0.0, 0.4, 0.0, 1.0)),
        ("hl go_to 0 s", lambda r: r.hl.go_to(1.0, 0.0, 0.4, 0.0, 0.0)),
        ("hl takeoff inf", lambda r: r.hl.takeoff(math.inf, 1.0)),
        ("hl land NaN s", lambda r: r.hl.land(0.0, math.nan)),
    ],
)
def test_non_finite_setpoints_are_dropped(world: World, name: str, send: object) -> None:
    assert callable(send)
    radio = Radio(world)
    hover_for(radio, 2.0, z=0.4)
    start = world.truth()
    dropped = world.firmware.setpoints_dropped
    for _ in range(25):  # half a second of them, at the mission's rate
        send(radio)
        world.run_for(0.02)
        _assert_sane(world, ceiling_m=0.5)
    assert world.firmware.setpoints_dropped - dropped == 25, name
    now = world.truth()
    # Nothing of it was flown: the last good setpoint held, then the watchdog's level-out.
    assert math.hypot(now.x_m - start.x_m, now.y_m - start.y_m) < 0.05
    hover_for(radio, 1.0, z=0.4)  # a good setpoint is flown again
    assert world.truth().z_m == pytest.approx(0.4, abs=0.05)
    assert world.firmware.supervisor.state == SupervisorState.FLYING


def test_only_nan_setpoints_meet_the_watchdog(world: World) -> None:
    radio = Radio(world)
    hover_for(radio, 2.0, z=0.4)
    for _ in range(150):  # 3 s of NaN: as if the link had gone quiet
        radio.commander.send_hover_setpoint(math.nan, 0.0, 0.0, 0.4)
        world.run_for(0.02)
        truth = world.truth()
        assert all(math.isfinite(v) for v in (truth.x_m, truth.y_m, truth.z_m)), truth
        assert truth.z_m < 0.5
    # The firmware's watchdog (2 s without a setpoint) stopped the motors, as on a real link
    # gone quiet: the vehicle dropped from its hover height.
    assert world.vehicle.motor_command == 0.0
    assert world.truth().on_ground
    assert world.firmware.supervisor.state != SupervisorState.FLYING


def test_non_finite_param_writes_keep_the_value(world: World) -> None:
    protocol = CrazyflieProtocol(world)
    params = world.params
    ident = params.toc.id_of("kalman.initialX")
    before = params.get("kalman.initialX")
    reply = protocol.handle(
        CrtpPacket(Port.PARAM, 2, struct.pack("<Hf", ident, math.nan)), world.t_s
    )
    assert params.get("kalman.initialX") == before
    assert reply == [CrtpPacket(Port.PARAM, 2, struct.pack("<Hf", ident, before))]


# -- fuzz ---------------------------------------------------------------------------------------


def _random_datagram(rng: random.Random) -> bytes:
    header = rng.randrange(256)
    length = rng.choice((0, 1, 2, 3, 4, 5, 9, 13, 17, 20, 29, 30, 31, 40, 63, 64, 100))
    body = bytes(rng.randrange(256) for _ in range(length))
    if rng.random() < 0.3:  # structured: real ports and commands with random arguments
        header = (rng.choice(list(Port)) << 4) | 0x0C | rng.randrange(4)
        floats = struct.pack(
            "<4f", *(rng.choice((math.nan, math.inf, -1e30, 0.0, 1.0)) for _ in range(4))
        )
        body = bytes((rng.randrange(16),)) + floats + body[:8]
    return bytes((header,)) + body


def test_random_packets_on_every_port_and_channel_never_raise() -> None:
    """The protocol in simulated time: every datagram handled, the state stays finite."""
    rng = random.Random(1234)
    world = World(seed=2)
    world.run_for(0.6)
    protocol = CrazyflieProtocol(world)
    radio = Radio(world)
    hover_for(radio, 1.0, z=0.4)
    for i in range(4000):
        datagram = _random_datagram(rng)
        try:
            packet = CrtpPacket.from_datagram(datagram)
        except ValueError:
            continue  # the server refuses these before the protocol sees them
        protocol.handle(packet, world.t_s)
        if i % 20 == 0:
            protocol.poll(world.t_s)
            world.run_for(0.01)
            truth = world.truth()
            assert all(math.isfinite(v) for v in (truth.x_m, truth.y_m, truth.z_m)), (i, datagram)


@pytest.mark.sim(seed=11)
def test_random_datagrams_over_udp_leave_the_link_working(sim: Simulator) -> None:
    rng = random.Random(99)
    noise = _udp_socket()
    try:
        for i in range(1500):
            noise.sendto(_random_datagram(rng), ("127.0.0.1", sim.port))
            if i % 25 == 0:
                time.sleep(0.01)
        noise.sendto(b"", ("127.0.0.1", sim.port))
        noise.sendto(bytes(2000), ("127.0.0.1", sim.port))
        time.sleep(0.3)
    finally:
        noise.close()
    assert sim.error is None
    assert sim.server.packets_failed == 0, sim.server.last_failure
    assert sim.server.packets_malformed > 0
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:  # the noise's port is gone: served
        scf.wait_for_params()
        assert scf.cf.param.get_value("deck.bcFlow2") == "1"
    assert sim.error is None


def test_loopback_check() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert not is_loopback("my-laptop")
