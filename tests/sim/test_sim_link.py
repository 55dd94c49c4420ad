"""The simulated Crazyflie as unmodified cflib sees it over `udp://`: connecting, TOCs and their
cache, parameters, log streaming, scan probe, and a closed link."""

from __future__ import annotations

import itertools
import socket
import struct
import threading
import time
from pathlib import Path

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.faults import Fault
from cfvision.sim.wire.crtp import Port
from cfvision.sim.wire.toc import TOC_CMD_ITEM_V2

pytestmark = pytest.mark.sim(seed=3)


# Bound on waits for cflib's threads: a guard against a hang, generous for a busy machine (the
# tests judge what arrives and on which simulated time, never how fast).
WAIT_S = 30.0


def _wait_for(predicate: object, timeout_s: float = WAIT_S) -> bool:
    assert callable(predicate)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def test_connect_disconnect_cycles(sim: Simulator) -> None:
    for _ in range(3):
        with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
            scf.wait_for_params()
            assert scf.cf.param.get_value("deck.bcFlow2") == "1"
            assert scf.cf.param.get_value("stabilizer.estimator") == "2"
            assert scf.cf.platform.get_protocol_version() == 12
    # Three connections, three different client ports: the server followed each one.
    assert sim.server.packets_in > 0


def test_toc_cache_skips_item_requests(sim: Simulator, tmp_path: Path) -> None:
    cache = str(tmp_path / "toc")
    with SyncCrazyflie(sim.uri, cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()
    first = sum(n for (port, cmd), n in sim.protocol.toc_requests.items() if cmd == TOC_CMD_ITEM_V2)
    assert first == len(sim.protocol.log_toc) + len(sim.world.params.toc)
    assert len(list((tmp_path / "toc").glob("*.json"))) == 2  # log and param TOCs, distinct CRCs

    sim.protocol.toc_requests.clear()
    with SyncCrazyflie(sim.uri, cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()
        # The cached TOC is complete: every name resolves.
        assert scf.cf.param.get_value("kalman.resetEstimation") == "0"
        assert scf.cf.log.toc.get_element_by_complete_name("pm.vbat") is not None
    second = sum(n for (_, cmd), n in sim.protocol.toc_requests.items() if cmd == TOC_CMD_ITEM_V2)
    assert second == 0
    assert sim.protocol.toc_requests[(Port.LOG, 3)] == 1  # the CRC was still asked for


def test_param_set_is_acknowledged(sim: Simulator) -> None:
    updates: list[tuple[str, str]] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        scf.wait_for_params()
        scf.cf.param.add_update_callback(
            group="pm", name="lowVoltage", cb=lambda n, v: updates.append((n, v))
        )
        scf.cf.param.set_value("pm.lowVoltage", 3.3)
        assert _wait_for(lambda: updates)
        assert sim.world.params.get("pm.lowVoltage") == pytest.approx(3.3, abs=1e-6)
        assert float(scf.cf.param.get_value("pm.lowVoltage")) == pytest.approx(3.3, abs=1e-6)
        with pytest.raises(AttributeError):
            scf.cf.param.set_value("deck.bcFlow2", 0)  # read-only in the TOC


@pytest.mark.parametrize("period_ms", [10, 50])
def test_log_streams_at_the_asked_period(sim: Simulator, period_ms: int) -> None:
    stamps: list[int] = []
    rows: list[dict[str, float]] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        config = LogConfig("t", period_in_ms=period_ms)
        config.add_variable("pm.vbat")  # stored type (float)
        config.add_variable("supervisor.info", "uint16_t")
        config.add_variable("stabilizer.roll", "FP16")
        config.add_variable("range.zrange", "int32_t")
        config.add_variable("pm.state", "int8_t")

        def on_data(ts: int, data: dict[str, float], _config: LogConfig) -> None:
            stamps.append(ts)
            rows.append(data)

        config.data_received_cb.add_callback(on_data)
        scf.cf.log.add_config(config)
        config.start()
        assert _wait_for(lambda: len(stamps) >= 9)
        config.stop()
        config.delete()
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert all(g == period_ms for g in gaps[:8]), gaps
    assert set(rows[0]) == {
        "pm.vbat",
        "supervisor.info",
        "stabilizer.roll",
        "range.zrange",
        "pm.state",
    }


def test_log_block_limits(sim: Simulator) -> None:
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        config = LogConfig("too-big", period_in_ms=10)
        for name in ("x", "y", "z", "vx", "vy", "vz", "ax"):
            config.add_variable(f"stateEstimate.{name}")
        with pytest.raises(AttributeError):
            scf.cf.log.add_config(config)  # 28 bytes > 26: cflib refuses before sending
        with pytest.raises(KeyError):
            bad = LogConfig("unknown", period_in_ms=10)
            bad.add_variable("nope.nothing")
            scf.cf.log.add_config(bad)


def test_scan_probe_is_answered(sim: Simulator) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        s.connect(("127.0.0.1", sim.port))
        s.send(b"\xff")
        assert len(s.recv(64)) >= 1


def test_link_echo(sim: Simulator) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        s.connect(("127.0.0.1", sim.port))
        ping = bytes((0xF0 | 0x0C,)) + struct.pack("<Bd", 0, 12.5)
        s.send(ping)
        assert s.recv(64) == ping


def test_closed_link_raises_connection_lost(sim: Simulator) -> None:
    lost = threading.Event()
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
        sim.world.faults.add(Fault("link_drop", at_s=sim.clock.now_s() + 0.1))
        assert lost.wait(timeout=WAIT_S)


def test_silent_link_stops_answering_but_keeps_the_connection(sim: Simulator) -> None:
    stamps: list[int] = []
    lost = threading.Event()
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
        config = LogConfig("t", period_in_ms=20)
        config.add_variable("pm.vbat")
        config.data_received_cb.add_callback(lambda ts, _d, _c: stamps.append(ts))
        scf.cf.log.add_config(config)
        config.start()
        assert _wait_for(lambda: len(stamps) >= 5)
        t0 = sim.world.t_s
        sim.faults.add(Fault("link_silent", at_s=t0 + 0.1, duration_s=0.5))
        sim.wait_until(t0 + 0.3)
        scf.cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.0)  # lost in the silence
        sim.wait_until(t0 + 0.9)
        assert sim.world.firmware.commander.priority < 2  # no low-level setpoint arrived
        # data comes back after the silence (cflib's thread may hand it over a little later)
        assert _wait_for(lambda: stamps[-1] >= round((t0 + 0.7) * 1000))
        config.stop()
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert max(gaps) >= 480  # nothing came for the half second of silence
    assert stamps[-1] >= round((t0 + 0.7) * 1000)  # and data came back after it
    assert not lost.is_set()  # the UDP driver cannot tell


def test_packet_loss_drops_the_given_fraction(sim: Simulator) -> None:
    stamps: list[int] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        config = LogConfig("t", period_in_ms=10)
        config.add_variable("pm.vbat")
        config.data_received_cb.add_callback(lambda ts, _d, _c: stamps.append(ts))
        scf.cf.log.add_config(config)
        config.start()
        assert _wait_for(lambda: len(stamps) >= 3)
        t0 = sim.world.t_s
        sim.faults.add(Fault("packet_loss", at_s=t0, duration_s=1.0, params={"probability": 0.5}))
        sim.wait_until(t0 + 1.05)
        # everything sent in that second has been through cflib (its thread may lag)
        assert _wait_for(lambda: stamps[-1] > round((t0 + 1.05) * 1000))
        config.stop()
    window = [s for s in stamps if t0 * 1000 + 20 < s <= (t0 + 1.0) * 1000]
    assert 0.3 <= len(window) / 98 <= 0.7  # about half of the 100 packets of that second


def test_dropped_link_comes_back_for_a_new_connection(sim: Simulator) -> None:
    lost = threading.Event()
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
        t0 = sim.clock.now_s()
        sim.faults.add(Fault("link_drop", at_s=t0 + 0.05, duration_s=0.4))
        assert lost.wait(timeout=WAIT_S)
    sim.wait_until(t0 + 0.5)
    assert _wait_for(lambda: sim.server.is_open)
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:  # same port, answering again
        scf.wait_for_params()
        assert scf.cf.param.get_value("deck.bcFlow2") == "1"


def test_supervisor_port_answers_cflib(sim: Simulator) -> None:
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        supervisor = scf.cf.supervisor
        assert supervisor.can_fly
        assert supervisor.is_armed and supervisor.is_auto_armed
        assert not supervisor.is_flying and not supervisor.is_locked
        assert supervisor.read_bitfield() == sim.world.firmware.info_bits()
