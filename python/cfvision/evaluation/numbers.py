"""Summary numbers of a list of trial values, as the eval's tables and JSON give them."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def value_stats(values: Sequence[float], keys: Sequence[str]) -> dict[str, float | None]:
    """`keys` of the finite `values`: "mean", "std", "max", "pN" (the N-th percentile); None
    for each without a finite value."""
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)
    out: dict[str, float | None] = {}
    for key in keys:
        if a.size == 0:
            out[key] = None
        elif key == "mean":
            out[key] = float(a.mean())
        elif key == "std":
            out[key] = float(a.std(ddof=0))
        elif key == "max":
            out[key] = float(a.max())
        elif key.startswith("p"):
            out[key] = float(np.percentile(a, float(key[1:])))
        else:
            raise ValueError(f"keys: unknown statistic {key!r}")
    return out
