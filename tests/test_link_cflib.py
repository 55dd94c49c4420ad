"""CflibLink through unmodified cflib over UDP to the simulated Crazyflie."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from cfvision.link.base import LinkError
from cfvision.link.cflib_link import CflibLink
from cfvision.sim.faults import Fault
from cfvision.sim.simulator import Simulator
from sim_fixtures import running_simulator

pytestmark = pytest.mark.sim


@pytest.fixture
def sim() -> Iterator[Simulator]:
    with running_simulator(seed=3) as simulator:
        yield simulator


def poll(pred: object, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if callable(pred) and pred():
            return True
        time.sleep(0.01)
    return False


def test_connect_preflight_and_streamed_telemetry(sim: Simulator) -> None:
    link = CflibLink(sim.uri, log_period_ms=20)
    try:
        link.connect(5.0)
        pf = link.preflight(3.0)
        assert pf.flow_deck and pf.link_alive
        tel = link.telemetry()
        assert tel is not None and tel.age_s(time.monotonic()) < 0.5
        n0 = link.telemetry_packets
        time.sleep(0.3)
        # two 20 ms blocks for 0.3 s: about 30 callbacks, never polled
        assert link.telemetry_packets - n0 >= 10
        assert link.health().ok
    finally:
        link.close()
        link.close()  # twice is fine


def test_connect_times_out_without_a_vehicle() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        # bound but never answering: like a radio with no Crazyflie in range
        link = CflibLink(f"udp://127.0.0.1:{port}")
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=rf"connect to udp://127\.0\.0\.1:{port}"):
            link.connect(0.5)
        assert time.monotonic() - t0 < 5.0


def test_a_dropped_link_is_reported_through_connection_lost(sim: Simulator) -> None:
    link = CflibLink(sim.uri, stale_s=5.0)  # long stale timeout: only cflib can tell
    try:
        link.connect(5.0)
        link.preflight(3.0)
        sim.world.faults.add(Fault("link_drop", at_s=sim.clock.now_s()))
        assert poll(lambda: not link.health().ok, 3.0)
        assert link.health().reason.startswith("connection lost")
    finally:
        link.close()


def test_a_silent_link_is_caught_by_stale_telemetry(sim: Simulator) -> None:
    link = CflibLink(sim.uri, stale_s=0.3)
    try:
        link.connect(5.0)
        link.preflight(3.0)
        assert link.health().ok
        sim.world.faults.add(Fault("link_silent", at_s=sim.clock.now_s()))
        assert poll(lambda: not link.health().ok, 3.0)
        health = link.health()
        assert health.reason.startswith("link silent: no telemetry for")
        assert health.telemetry_age_s > 0.3
    finally:
        link.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"uri": "tcp://1.2.3.4"}, "uri: expected one of"),
        ({"uri": "udp://127.0.0.1:1", "log_period_ms": 5}, "log_period_ms"),
        ({"uri": "udp://127.0.0.1:1", "stale_s": 0.0}, "stale_s"),
    ],
)
def test_bad_arguments_are_refused(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CflibLink(**kwargs)  # type: ignore[arg-type]


def test_commands_need_a_connection() -> None:
    link = CflibLink("udp://127.0.0.1:1")
    with pytest.raises(LinkError, match="not connected"):
        link.send_hover(0.0, 0.0, 0.0, 0.3)


def test_hover_setpoints_reach_the_vehicle_through_the_sender_thread(sim: Simulator) -> None:
    link = CflibLink(sim.uri)
    commander = sim.world.firmware.commander

    def at_vehicle() -> tuple[float, float, float]:
        with sim.world.lock:
            sp = commander.setpoint
            return (sp.vx_mps, sp.vy_mps, sp.yaw_rate_deg_s)

    try:
        link.connect(5.0)
        link.preflight(3.0)
        for i in range(1, 21):
            link.send_hover(0.05, -0.02, float(i), 0.3)  # stores and returns
            time.sleep(0.01)
        # the newest setpoint arrives as cflib packed it
        assert poll(lambda: at_vehicle() == pytest.approx((0.05, -0.02, 20.0)), 3.0)
        assert link.setpoints_sent >= 1
        assert poll(lambda: link.setpoints_sent + link.setpoints_dropped == 20, 1.0)
        assert link.health().ok
    finally:
        link.close()
