"""Argument checks of the twin: the same rules, messages and limits as the Rust bindings'
`crates/cfcore/src/py/checks.rs` (see there and the module docstring of _cfcore.pyi).

Every error message starts with the argument's name. Real numbers are int, float, bool or
numpy scalars (never str, bytes or arrays); integers are int or numpy integers (never bool or
float); booleans are bool or numpy.bool_; arrays are float64 numpy arrays of the stated shape,
finite, with a bounded number of rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
T = TypeVar("T")

# Same limits as py/checks.rs.
MAX_POINTS = 1 << 20
MAX_DLT_POINTS = 100_000
MAX_AXES = 64
MAX_COUNT = 2**32 - 1
MAX_IMAGE_SIDE = 1 << 16
MAX_SOLUTIONS = 1 << 16

_TEXT = (str, bytes, bytearray, np.ndarray)


def real(name: str, value: object) -> float:
    """A real number, possibly non-finite."""
    if type(value) is float:
        return value
    if isinstance(value, _TEXT):
        raise TypeError(f"{name}: expected a real number, got {type(value).__name__}")
    try:
        return float(value)  # type: ignore[arg-type]
    except OverflowError:
        raise ValueError(f"{name}: out of the float64 range") from None
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a real number, got {type(value).__name__}") from None


def finite(name: str, value: object) -> float:
    v = real(name, value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def positive(name: str, value: object) -> float:
    v = real(name, value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: must be positive and finite, got {v}")
    return v


def integer(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool | float | np.bool_) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name}: expected an integer, got {type(value).__name__}")
    v = int(value)
    if not lo <= v <= hi:
        if not -(2**63) <= v < 2**63:
            raise ValueError(f"{name}: must be an integer in [{lo}, {hi}]")
        raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got {v}")
    return v


def count(name: str, value: object) -> int:
    return integer(name, value, 0, MAX_COUNT)


def boolean(name: str, value: object) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise TypeError(f"{name}: expected a bool, got {type(value).__name__}")


def string(name: str, value: object) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected a str, got {type(value).__name__}")
    return value


def or_default(name: str, value: object, default: T, convert: Callable[[str, object], T]) -> T:
    """None is the default (as the Rust bindings, whose defaults are None in the signature)."""
    return default if value is None else convert(name, value)


def _sequence(
    name: str, value: object, n: int, what: str, item: Callable[[str, object], T]
) -> list[T]:
    if not (isinstance(value, list | tuple) or (isinstance(value, np.ndarray) and value.ndim == 1)):
        raise TypeError(f"{name}: expected a list of {n} {what}, got {type(value).__name__}")
    if len(value) != n:
        raise ValueError(f"{name}: expected {n} entries (one per axis), got {len(value)}")
    return [item(f"{name}[{i}]", v) for i, v in enumerate(value)]


def real_list(name: str, value: object, n: int) -> list[float]:
    return _sequence(name, value, n, "real numbers", real)


def bool_list(name: str, value: object, n: int) -> list[bool]:
    return _sequence(name, value, n, "bools", boolean)


def f64_array(
    name: str, obj: object, shape: tuple[int | None, ...], max_len: int = MAX_POINTS
) -> F64:
    """A float64 numpy array of `shape` (None = any length up to max_len), all finite."""
    want = "(" + ", ".join("N" if d is None else str(d) for d in shape) + ")"
    if not isinstance(obj, np.ndarray) or obj.dtype != np.float64:
        got = (
            f"dtype {obj.dtype} shape {list(obj.shape)}"
            if isinstance(obj, np.ndarray)
            else type(obj).__name__
        )
        raise TypeError(f"{name}: expected a float64 numpy array of shape {want}, got {got}")
    ok = obj.ndim == len(shape) and all(
        w is None or w == d for d, w in zip(obj.shape, shape, strict=True)
    )
    if not ok:
        raise ValueError(f"{name}: expected shape {want}, got {list(obj.shape)}")
    for axis, (d, w) in enumerate(zip(obj.shape, shape, strict=True)):
        if w is None and d > max_len:
            raise ValueError(f"{name}: axis {axis} has {d} entries, at most {max_len} are accepted")
    flat = obj.ravel()
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size:
        raise ValueError(f"{name}: must be finite, element {bad[0]} is {flat[bad[0]]}")
    return obj


def finite_result(name: str, what: str, values: object) -> None:
    """ValueError naming `name` unless every value is finite (finite inputs can overflow)."""
    if not bool(np.all(np.isfinite(np.asarray(values, dtype=np.float64)))):
        raise ValueError(f"{name}: the {what} overflows the float64 range (inputs too extreme)")
