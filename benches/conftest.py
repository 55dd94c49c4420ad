"""The backend under benchmark, as in tests/conftest.py: each bench taking it runs for both."""

from __future__ import annotations

from types import ModuleType

import pytest

from cfvision.core import BACKENDS, load_backend


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    """Each backend's name in turn ("rust", "python")."""
    name: str = request.param
    return name


@pytest.fixture
def core(backend: str) -> ModuleType:
    """The core module of `backend` (the Rust core or its pure-Python twin)."""
    return load_backend(backend)
