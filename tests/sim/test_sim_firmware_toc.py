"""The simulator's TOCs are the firmware's: the names cflib's utilities and examples look up
exist with the firmware's types and flags; persistent params are stored, read back and cleared
over cflib's persistent-param calls; kalman.initialYaw is radians, as the firmware documents."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.utils.reset_estimator import reset_estimator

from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.wire import firmware_toc
from cfvision.sim.wire.toc import SIMULATED_LOG, SIMULATED_PARAMS, log_toc, param_toc

pytestmark = pytest.mark.sim(seed=4)


def test_the_tocs_hold_what_cflib_programs_ask_for() -> None:
    logs, params = log_toc(), param_toc()

    def log_type(name: str) -> str:
        return logs.entries[logs.id_of(name)].var_type.c_name

    # cflib.utils.reset_estimator, the flow deck's and the multiranger's variables, the PID.
    for name in ("kalman.varPX", "kalman.varPY", "kalman.varPZ", "controller.cmd_thrust"):
        assert log_type(name) == "float"
    assert log_type("motion.deltaX") == "int16_t" and log_type("motion.squal") == "uint8_t"
    for side in ("front", "back", "left", "right", "up", "zrange"):
        assert log_type(f"range.{side}") == "uint16_t"
    roll_kp = params.entries[params.id_of("pid_attitude.roll_kp")]
    assert roll_kp.var_type.c_name == "float" and roll_kp.persistent
    assert params.entries[params.id_of("led.bitmask")].var_type.c_name == "uint8_t"
    assert params.entries[params.id_of("deck.bcFlow2")].read_only
    # Everything the simulator computes or acts on is in the firmware's lists.
    firmware_logs = {f"{g}.{n}" for g, n, _ in firmware_toc.LOG}
    firmware_params = {f"{g}.{n}" for g, n, *_ in firmware_toc.PARAM}
    assert {e.full_name for e in SIMULATED_LOG} <= firmware_logs
    assert {s.full_name for s in SIMULATED_PARAMS} <= firmware_params
    assert len(logs) == len(firmware_logs) and len(params) == len(firmware_params)
    assert len(firmware_toc.FIRMWARE_COMMIT) == 40


def _call(start: Any) -> Any:
    """Runs a cflib call that answers through a callback, and returns what the callback got."""
    done = threading.Event()
    got: list[Any] = []

    def callback(*args: Any) -> None:
        got.append(args[-1])
        done.set()

    start(callback)
    assert done.wait(3.0), "no answer"
    return got[0]


def test_persistent_params_store_read_and_clear(sim: Simulator) -> None:
    name = "pid_attitude.roll_kp"
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        param = scf.cf.param
        scf.wait_for_params()
        assert param.toc.get_element_by_complete_name(name).is_persistent()
        assert not param.toc.get_element_by_complete_name("kalman.initialX").is_persistent()
        state = _call(lambda cb: param.persistent_get_state(name, cb))
        assert state.is_stored is False and state.default_value == pytest.approx(250.0)
        param.set_value(name, 180.0)
        assert _call(lambda cb: param.persistent_store(name, cb)) is True
        param.set_value(name, 200.0)
        state = _call(lambda cb: param.persistent_get_state(name, cb))
        assert state.is_stored and state.stored_value == pytest.approx(180.0)
        assert state.default_value == pytest.approx(250.0)
        assert _call(lambda cb: param.persistent_clear(name, cb)) is True
        assert _call(lambda cb: param.persistent_clear(name, cb)) is False  # nothing stored
        assert _call(lambda cb: param.persistent_get_state(name, cb)).is_stored is False
        with pytest.raises(AttributeError):
            param.persistent_store("kalman.initialX", lambda *_: None)


def test_reset_estimator_and_initial_yaw_in_radians(sim: Simulator) -> None:
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        scf.cf.param.set_value("kalman.initialX", 0.5)
        scf.cf.param.set_value("kalman.initialYaw", math.pi / 2)
        reset_estimator(scf)  # cflib's own: resets, then waits for the variances to settle
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            estimate = sim.world.vehicle.estimate
            if abs(estimate.x_m - 0.5) < 1e-6:
                break
            time.sleep(0.02)
    assert estimate.x_m == pytest.approx(0.5, abs=1e-6)
    # pi/2 read as degrees would be 0.027 rad; the simulated gyro drifts a little meanwhile.
    assert estimate.yaw_rad == pytest.approx(math.pi / 2, abs=0.01)
