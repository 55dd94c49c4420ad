"""Lockstep flights shared by several test modules, each flown once per test session.

Not a test module (pytest collects only test_*.py and bench_*.py): the flights are cached
here so the lockstep, UDP-comparison and plot tests read the same flight and its log."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario

# The seed of the thesis-scenario flight that the lockstep and UDP tests both fly.
THESIS_SEED = 7
# A fixed processing charge per tick: the flight is repeatable bit for bit.
FIXED_PROCESSING_S = 0.003

_ROOT = Path(tempfile.mkdtemp(prefix="cfvision-lockstep-tests-"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)


@functools.cache
def thesis_flight(backend: str = "rust") -> LockstepFlight:
    """The thesis scenario (1.5 m, 30 deg, hover 0.3 m) with the default mission, logged."""
    return fly_lockstep(
        Scenario(),
        load_config(None),
        seed=THESIS_SEED,
        backend=backend,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=_ROOT / f"thesis-{backend}",
    )
