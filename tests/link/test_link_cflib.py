"""CflibLink through unmodified cflib over UDP to the simulated Crazyflie.

The link keeps time on the simulator's clock, as in a simulated flight (`cfvision fly`), so
staleness is judged in the vehicle's time. Waits here are bounded only to fail instead of
hanging: a busy machine makes the threads slow, and these tests judge what they do, not when.
"""

from __future__ import annotations

import math
import socket
import time

import pytest

from cfvision.link.base import LinkError
from cfvision.link.cflib_link import CflibLink
from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.faults import Fault
from tests.helpers.clocks import until

pytestmark = pytest.mark.sim(seed=3)


# Generous bounds for a connection and a preflight on a busy machine (a timeout is a failure
# path of its own, tested below).
CONNECT_S = 30.0
PREFLIGHT_S = 30.0


def test_connect_preflight_and_streamed_telemetry(sim: Simulator) -> None:
    link = CflibLink(sim.uri, clock=sim.clock, log_period_ms=20)
    try:
        link.connect(CONNECT_S)
        pf = link.preflight(PREFLIGHT_S)
        assert pf.flow_deck and pf.link_alive
        tel = link.telemetry()
        assert tel is not None and tel.t_s <= sim.clock.now_s()
        assert tel.battery_v == pytest.approx(sim.world.vbat_v, abs=0.05)
        # the log blocks keep coming through cflib's callbacks, never polled for
        n0 = link.telemetry_packets
        assert until(lambda: link.telemetry_packets >= n0 + 10)
        newer = link.telemetry()
        assert newer is not None and newer.t_s > tel.t_s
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
        # it gives up at its timeout, saying so (not on some other failure)
        message = rf"connect to udp://127\.0\.0\.1:{port}: no answer within 0\.5 s"
        with pytest.raises(LinkError, match=message):
            link.connect(0.5)


def test_a_dropped_link_is_reported_through_connection_lost(sim: Simulator) -> None:
    # a stale timeout far beyond the test: only cflib can tell
    link = CflibLink(sim.uri, clock=sim.clock, stale_s=3600.0)
    try:
        link.connect(CONNECT_S)
        link.preflight(PREFLIGHT_S)
        sim.world.faults.add(Fault("link_drop", at_s=sim.clock.now_s()))
        assert until(lambda: not link.health().ok)
        assert link.health().reason.startswith("connection lost")
    finally:
        link.close()


def test_a_silent_link_is_caught_by_stale_telemetry(sim: Simulator) -> None:
    link = CflibLink(sim.uri, clock=sim.clock, stale_s=0.3)
    try:
        link.connect(CONNECT_S)
        link.preflight(PREFLIGHT_S)
        sim.world.faults.add(Fault("link_silent", at_s=sim.clock.now_s()))
        assert until(lambda: not link.health().ok)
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
    link = CflibLink(sim.uri, clock=sim.clock)
    commander = sim.world.firmware.commander

    def at_vehicle() -> tuple[float, float, float]:
        with sim.world.lock:
            sp = commander.setpoint
            return (sp.vx_mps, sp.vy_mps, sp.yaw_rate_deg_s)

    try:
        link.connect(CONNECT_S)
        link.preflight(PREFLIGHT_S)
        for i in range(1, 21):
            link.send_hover(0.05, -0.02, math.radians(i), 0.3)  # stores and returns
        # the newest setpoint arrives as cflib packed it, its yaw rate in deg/s
        assert until(lambda: at_vehicle() == pytest.approx((0.05, -0.02, 20.0)))
        assert link.setpoints_sent >= 1
        assert until(lambda: link.setpoints_sent + link.setpoints_dropped == 20)
        assert link.health().ok
    finally:
        link.close()


def test_a_send_lock_cflib_lost_does_not_hang_the_close(sim: Simulator) -> None:
    """cflib's Crazyflie.send_packet does not release its lock when a send raises (its link set
    to None by another thread between the check and the send); close_link then blocks on it.
    The close must still return, and soon."""
    link = CflibLink(sim.uri, clock=sim.clock)
    link.connect(CONNECT_S)
    cf = link._cf
    assert cf is not None
    cf._send_lock.acquire()  # the lock as a raising send leaves it
    try:
        t0 = time.monotonic()
        link.close()
        assert time.monotonic() - t0 < 10.0
    finally:
        cf._send_lock.release()
