"""The thesis's own libraries (filterpy, simple-pid), an optional extra of cfvision: the
baseline parts of `cfvision bench` that need them are skipped, and say so, without them."""

from __future__ import annotations

import importlib
from collections.abc import Sequence

# import name -> distribution name
BASELINE_MODULES = {"filterpy": "filterpy", "simple_pid": "simple-pid"}


def missing_baseline_modules() -> list[str]:
    """The distributions of the thesis's libraries that cannot be imported."""
    missing = []
    for module, dist in BASELINE_MODULES.items():
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(dist)
    return missing


def baseline_skip_reason(missing: Sequence[str]) -> str:
    return f"needs {', '.join(missing)}: install the bench extra (pip install 'cfvision[bench]')"
