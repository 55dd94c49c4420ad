"""The one ranged-field check behind the mission file, the scenario and the core's config."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import pytest

from cfvision.config_fields import check_fields, check_ranged, range_text, ranged


@dataclass(frozen=True)
class Example:
    speed_mps: float = ranged(0.5, 0.0, 2.0, "a speed", lo_open=True)
    count: int = ranged(3, 1, 10, "a count")
    limit: float = ranged(1.0, 0.0, math.inf, "a limit, inf = none", unit="m")

    def __post_init__(self) -> None:
        check_fields(self)


FIELDS = {f.name: f for f in dataclasses.fields(Example)}


def test_values_are_converted_to_the_fields_type() -> None:
    assert Example(speed_mps=1).speed_mps == 1.0
    assert isinstance(Example(speed_mps=1).speed_mps, float)
    assert Example(limit=math.inf).limit == math.inf
    assert check_ranged("count", FIELDS["count"], 10) == 10


@pytest.mark.parametrize(
    ("key", "value", "error", "message"),
    [
        ("speed_mps", 0.0, ValueError, r"^speed_mps: 0\.0 is out of range \(0\.0, 2\.0\]$"),
        ("speed_mps", 2.5, ValueError, r"^speed_mps: 2\.5 is out of range"),
        ("speed_mps", math.nan, ValueError, r"^speed_mps: must be finite, got nan"),
        ("speed_mps", math.inf, ValueError, r"^speed_mps: must be finite, got inf"),
        ("speed_mps", "fast", TypeError, r"^speed_mps: expected a number, got 'fast'"),
        ("speed_mps", True, TypeError, r"^speed_mps: expected a number"),
        ("count", 2.0, TypeError, r"^count: expected an integer, got 2\.0"),
        ("count", 0, ValueError, r"^count: 0 is out of range \[1, 10\]"),
        ("limit", -1.0, ValueError, r"^limit: -1\.0 is out of range \[0\.0, inf\] m"),
    ],
)
def test_bad_values_are_refused_naming_the_key(
    key: str, value: object, error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        Example(**{key: value})  # type: ignore[arg-type]


def test_range_text_formats_the_bounds() -> None:
    assert range_text(FIELDS["speed_mps"], ".6g") == "(0, 2]"
    assert range_text(FIELDS["limit"]) == "[0.0, inf] m"
