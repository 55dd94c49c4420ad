"""Fixtures for every test: the backend under test, and a simulated Crazyflie over UDP."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from types import ModuleType

import pytest

from cfvision.core import BACKENDS, load_backend
from tests.helpers.sim_fixtures import Simulator, running_simulator


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C as a terminal gives it, even when the suite was started where SIGINT is ignored
    (a shell script's `cmd &` starts it so): the tests of what a Ctrl-C does send SIGINT to
    this process and to programs they start, which inherit an ignored signal through exec."""
    del config
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    """Each backend's name in turn ("rust", "python"): a test taking it runs once for each."""
    name: str = request.param
    return name


@pytest.fixture
def core(backend: str) -> ModuleType:
    """The core module of `backend` (the Rust core or its pure-Python twin)."""
    return load_backend(backend)


@pytest.fixture
def sim(request: pytest.FixtureRequest) -> Iterator[Simulator]:
    """A simulator on a free loopback port, seeded by the test's marker `sim(seed=...)`."""
    marker = request.node.get_closest_marker("sim")
    if marker is None or "seed" not in marker.kwargs:
        pytest.fail("a test that takes `sim` is marked @pytest.mark.sim(seed=...)")
    with running_simulator(seed=marker.kwargs["seed"]) as simulator:
        yield simulator
