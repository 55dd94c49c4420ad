"""Backend choice: the Rust core (`cfvision._cfcore`, default) or its pure-Python twin.

Both expose the same names (see `cfvision/_cfcore.pyi`); code asks for one with
`load_backend` and never imports either directly, but for the simulator's vehicle
(`sim.physics.vehicle.Vehicle` derives from the Rust `VehicleCore`: a class needs its base
when it is defined; the twin's is its bit-exact reference in the tests).
"""

from __future__ import annotations

from types import ModuleType
from typing import Literal

BackendName = Literal["rust", "python"]
BACKENDS: tuple[BackendName, ...] = ("rust", "python")


def load_backend(name: str = "rust") -> ModuleType:
    """Returns the core module for `name` ("rust" or "python")."""
    if name == "rust":
        from cfvision import _cfcore

        return _cfcore
    if name == "python":
        from cfvision.core import twin

        return twin
    raise ValueError(f"backend: expected one of {BACKENDS}, got {name!r}")
