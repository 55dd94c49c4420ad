"""A simulated Crazyflie on a free loopback port for the cflib tests, shared by their fixtures."""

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
