"""Flights through unmodified cflib over `udp://`: MotionCommander, the high-level commander
and the commander watchdog move (or stop) the simulated vehicle; checked on ground truth."""

from __future__ import annotations

import math
import time

import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.positioning.motion_commander import MotionCommander

from cfvision.sim.drivers.simulator import Simulator
from cfvision.sim.firmware.supervisor import INFO_IS_FLYING, INFO_IS_LOCKED, SupervisorState

pytestmark = pytest.mark.sim(seed=11)


def test_motion_commander_flies_as_commanded(sim: Simulator) -> None:
    # MotionCommander times its moves on the wall clock, and a simulator that cannot keep up
    # on a busy machine slows simulated time down; so each move runs for a stretch of
    # simulated time, and the distance expected is the commanded speed over what the world
    # actually flew between the commands.
    start = sim.truth()
    heading = (math.cos(start.yaw_rad), math.sin(start.yaw_rad))

    def settle(duration_s: float) -> None:
        sim.wait_until(sim.world.t_s + duration_s)

    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        with MotionCommander(scf, default_height=0.3) as mc:
            settle(1.0)  # the climb ends with a ramp; let the height settle
            up = sim.truth()
            assert up.z_m == pytest.approx(0.3, abs=0.05)
            t0 = sim.world.t_s
            mc.start_forward(0.2)
            settle(1.0)
            mc.stop()
            forward_m = 0.2 * (sim.world.t_s - t0)
            settle(0.3)
            moved = sim.truth()
            dx, dy = moved.x_m - start.x_m, moved.y_m - start.y_m
            assert dx * heading[0] + dy * heading[1] == pytest.approx(forward_m, abs=0.04)
            assert abs(dx * heading[1] - dy * heading[0]) < 0.04
            t0 = sim.world.t_s
            mc.start_turn_left(45.0)
            settle(1.0)
            mc.stop()
            turn_deg = 45.0 * (sim.world.t_s - t0)
            settle(0.3)
            turned = sim.truth()
            dyaw = (turned.yaw_rad - start.yaw_rad + math.pi) % (2 * math.pi) - math.pi
            assert math.degrees(dyaw) == pytest.approx(turn_deg, abs=4.0)
            # Most of the way down first, so the landing's final motor stop (which comes on
            # the wall clock) finds the vehicle just above the floor.
            mc.down(0.25, velocity=0.2)
            settle(1.0)
        settle(0.3)
    landed = sim.truth()
    assert landed.on_ground and not sim.crashed
    assert sim.touchdown is not None and sim.touchdown.t_s > 3.0


def test_high_level_takeoff_and_land(sim: Simulator) -> None:
    heights: list[float] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        log = LogConfig("z", period_in_ms=50)
        log.add_variable("stateEstimate.z")
        log.data_received_cb.add_callback(lambda _t, d, _c: heights.append(d["stateEstimate.z"]))
        scf.cf.log.add_config(log)
        log.start()
        hl = scf.cf.high_level_commander
        hl.takeoff(0.4, 1.0)
        t0 = sim.world.t_s
        sim.wait_until(t0 + 1.6)
        assert sim.truth().z_m == pytest.approx(0.4, abs=0.03)
        assert max(heights) == pytest.approx(0.4, abs=0.05)  # the log saw it too
        hl.land(0.0, 2.0)
        sim.wait_until(sim.world.t_s + 2.3)
        hl.stop()
        log.stop()
    assert sim.truth().on_ground and not sim.crashed
    touchdown = sim.touchdown
    assert touchdown is not None and touchdown.vertical_speed_mps < 0.5


def test_watchdog_stops_a_vehicle_left_without_setpoints(sim: Simulator) -> None:
    infos: list[int] = []
    with SyncCrazyflie(sim.uri, cf=Crazyflie()) as scf:
        log = LogConfig("sup", period_in_ms=20)
        log.add_variable("supervisor.info")
        log.data_received_cb.add_callback(lambda _t, d, _c: infos.append(d["supervisor.info"]))
        scf.cf.log.add_config(log)
        log.start()
        t_end = sim.world.t_s + 2.0
        while sim.world.t_s < t_end:  # 2 s (simulated) of hover setpoints at about 50 Hz
            scf.cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.4)
            time.sleep(0.02)
        time.sleep(0.05)
        firmware = sim.world.firmware
        t_last = firmware.commander.timestamp_s
        assert sim.truth().z_m == pytest.approx(0.4, abs=0.05)
        sim.wait_until(t_last + 0.8)
        assert firmware.supervisor.state == SupervisorState.WARNING_LEVEL_OUT
        pose = sim.truth()
        assert abs(pose.roll_rad) < 0.01 and abs(pose.pitch_rad) < 0.01
        assert pose.z_m == pytest.approx(0.4, abs=0.05)
        sim.wait_until(t_last + 3.0)
        log.stop()
    assert firmware.supervisor.state == SupervisorState.LOCKED
    assert sim.world.vehicle.motor_command == 0.0 and sim.truth().on_ground
    assert any(int(i) & INFO_IS_FLYING for i in infos)
    assert int(infos[-1]) & INFO_IS_LOCKED
