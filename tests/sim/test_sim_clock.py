"""The real-time simulator's clock on scripted wall and world times: simulated time follows the
wall clock while the world keeps up, and slows down (never jumps back) when it cannot."""

from __future__ import annotations

import pytest

from cfvision.sim.drivers.simulator import SimClock


def test_simulated_time_slows_down_when_the_world_falls_behind() -> None:
    wall, world = [100.0], [0.0]
    clock = SimClock(lambda: world[0], max_lag_s=0.02, wall=lambda: wall[0])
    assert clock.now_s() == 0.0
    clock.start()
    wall[0] = 100.015
    assert clock.now_s() == pytest.approx(0.015)  # within the lag: the wall clock
    assert clock.slowdown_s == 0.0
    # The world's driver stalls for half a second: the mission's clock stops 20 ms ahead of
    # the world instead of running on, so the vehicle never sees a gap it could not act in.
    wall[0] = 100.5
    assert clock.now_s() == pytest.approx(0.02)
    readings = [clock.now_s()]
    assert clock.target_s() == pytest.approx(0.02)  # the driver steps only that far ...
    assert clock.slowdown_s == pytest.approx(0.48)  # ... and gives up the rest
    world[0] = 0.02
    wall[0] = 100.51
    readings.append(clock.now_s())
    assert readings[-1] == pytest.approx(0.03)  # on from there at the wall clock's rate
    world[0] = 0.03
    wall[0] = 100.52
    readings.append(clock.target_s())
    assert readings[-1] == pytest.approx(0.04) and clock.slowdown_s == pytest.approx(0.48)
    assert readings == sorted(readings)


def test_without_a_world_it_is_the_wall_clock() -> None:
    wall = [5.0]
    clock = SimClock(wall=lambda: wall[0])
    clock.start()
    wall[0] = 7.5
    assert clock.now_s() == clock.target_s() == 2.5 and clock.slowdown_s == 0.0
