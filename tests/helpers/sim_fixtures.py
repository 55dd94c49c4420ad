"""A simulated Crazyflie on a free loopback port, behind the `sim` fixture (tests/conftest.py)
and the cflib-examples test."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import cflib.crtp

from cfvision.sim.drivers.simulator import Simulator


@contextmanager
def running_simulator(seed: int, port: int = 0) -> Iterator[Simulator]:
    """Starts the simulator (and cflib's drivers), stops it after, and fails the test if its
    thread raised meanwhile."""
    cflib.crtp.init_drivers()
    simulator = Simulator(seed=seed)
    simulator.start(port=port)
    try:
        yield simulator
    finally:
        simulator.stop()
    assert simulator.error is None
