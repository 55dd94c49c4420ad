"""What a scenario's landings must show for `cfvision eval` to call its goal met: its `[goal]`
table (docs/scenario.md), the still-air thesis goal by default."""

from __future__ import annotations

from dataclasses import dataclass

from cfvision.config_fields import check_fields, ranged


@dataclass(frozen=True)
class LandingGoal:
    """Every share of trials that must land, and land within 5 cm, and the largest spread."""

    min_landed_fraction: float = ranged(1.0, 0.0, 1.0, "share of the trials that must land")
    min_within_5cm_fraction: float = ranged(
        0.99, 0.0, 1.0, "share that must land within 5 cm of the spot"
    )
    max_axis_std_m: float = ranged(
        0.015, 0.0, 1.0, "largest std of the landing point per axis (x, y)", lo_open=True
    )

    def __post_init__(self) -> None:
        check_fields(self, "goal.")

    def describe(self) -> str:
        """The goal in words, as `cfvision eval` prints it."""
        landed = (
            "all land"
            if self.min_landed_fraction >= 1.0
            else f">= {100 * self.min_landed_fraction:g} % land"
        )
        return (
            f"{landed}, >= {100 * self.min_within_5cm_fraction:g} % within 5 cm, "
            f"std <= {100 * self.max_axis_std_m:g} cm per axis"
        )
