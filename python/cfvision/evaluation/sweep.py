"""Sweeps: the same trials at each value of a key, or at each point of a grid of keys.

A key is a mission config key (`approach.standoff_m`), a scenario key (`camera.frame_rate_hz`),
both dotted as their TOML files write them, or `rate_limit_hz` (the eval's `--rate-limit`).
`marker.*` and `camera.*` are tables of both files: a key only one of them has is that one's;
one both have (`marker.id`) must be written `config.marker.id` or `scenario.marker.id`.

Values are TOML values (`0.15`, `30`, `true`, `"DICT_4X4_50"`; a bare word is a string) and
are checked by the file's own reader (`evaluation.overrides`). Several axes make a grid, the
cartesian product, first axis slowest.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from cfvision.evaluation import overrides

if TYPE_CHECKING:
    from cfvision.evaluation.runner import EvalOptions

CONFIG, SCENARIO, EVAL, SOURCES = "config", "scenario", "eval", "sources"
RATE_KEY = "rate_limit_hz"
RATE_RANGE_HZ = (0.5, 1000.0)
# Scenario.from_mapping's tables and top-level keys. `faults` is an array of tables: no key.
SCENARIO_TABLES = ("marker", "camera", "start", "vehicle", "battery", "room", "wind")
SCENARIO_SCALARS = ("name", "physics_rate_hz")
# Scenario keys every trial replaces with its own draw (evaluation.trials.trial_scenario):
# sweeping them would change nothing. The start pose only with random starts. (The flow-deck
# drift and the camera's noise, exposure and contrast are drawn around the scenario's values,
# not replaced: they may be swept.)
DRAWN_PER_TRIAL: tuple[str, ...] = ()
DRAWN_RANDOM_START = ("start.x_m", "start.y_m", "start.yaw_deg")


@dataclass(frozen=True)
class SweepAxis:
    """One swept key: `key` as given, the file it belongs to (`target`), its dotted name in
    that file (`name`) and its values, in the order given."""

    key: str
    target: str  # CONFIG, SCENARIO, EVAL or SOURCES
    name: str
    values: tuple[Any, ...]
    # SOURCES: each value's scenario overrides (evaluation.sources), in the values' order
    sets: tuple[tuple[overrides.Override, ...], ...] = ()

    @property
    def is_rate(self) -> bool:
        return self.target == EVAL and self.name == RATE_KEY

    def describe(self, value: Any) -> str:
        """The value for people: "30 Hz", "approach.standoff_m = 0.2"."""
        return f"{value:g} Hz" if self.is_rate else f"{self.key} = {_shown(value)}"

    def file_label(self, value: Any) -> str:
        """The value in a file name: "30hz", "approach.standoff_m=0.2"."""
        text = f"{value:g}hz" if self.is_rate else f"{self.key}={_shown(value)}"
        return "".join(c if c.isalnum() or c in "._=-+" else "_" for c in text)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"key": self.key, "target": self.target, "name": self.name,
                               "values": list(self.values)}  # fmt: skip
        if self.target == SOURCES:
            out["sets"] = {v: dict(o) for v, o in zip(self.values, self.sets, strict=True)}
        return out

    def overrides_at(self, value: Any) -> tuple[overrides.Override, ...]:
        """A SOURCES axis's scenario overrides at `value`."""
        return self.sets[self.values.index(value)]


def _shown(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def parse_value(text: str) -> Any:
    """A TOML number, boolean or string (`0.2`, `30`, `true`, `"x"`); anything else (a bare
    word, a date) is the text itself, for the file's reader to take or refuse."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    return value if isinstance(value, bool | int | float | str) else text


def split_sweep(text: str) -> tuple[str, list[Any]]:
    """ "approach.standoff_m=0.1,0.2" -> ("approach.standoff_m", [0.1, 0.2])."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(
            f"{text!r}: expected KEY=VALUE,VALUE,... (e.g. approach.standoff_m=0.1,0.2)"
        )
    parts = [p.strip() for p in rest.split(",")]
    if not any(parts):
        raise ValueError(f"{key}: no values given")
    if not all(parts):
        raise ValueError(f"{key}: an empty value in {rest!r}")
    values = [parse_value(p) for p in parts]
    for i, value in enumerate(values):
        if any(_same(value, other) for other in values[:i]):
            raise ValueError(f"{key}: {parts[i]} given twice")
    return key, values


def _same(a: Any, b: Any) -> bool:
    return (type(a) is type(b) and a == b) or (_is_number(a) and _is_number(b) and a == b)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _field_names(obj: Any) -> set[str]:
    return {f.name for f in dataclasses.fields(obj)}


def _in_mission(section: str, name: str) -> bool:
    from cfvision.core.frame import FrameCoreConfig
    from cfvision.mission.config import CONTROL_KEYS_ELSEWHERE, SECTIONS

    if section == "control":
        return name in _field_names(FrameCoreConfig) and name not in CONTROL_KEYS_ELSEWHERE
    return section in SECTIONS and name in _field_names(SECTIONS[section])


def _in_scenario(section: str, name: str) -> bool:
    from cfvision.sim.world.scenario import Scenario

    table = getattr(Scenario(), section, None) if section in SCENARIO_TABLES else None
    if table is None or not dataclasses.is_dataclass(table):
        return False
    head = name.split(".")[0]
    return head in _field_names(table)


def resolve_key(key: str) -> tuple[str, str]:
    """(target, dotted name in the target's file) of a key as given."""
    from cfvision.mission.config import SECTIONS

    for prefix in (CONFIG, SCENARIO):
        if key.startswith(prefix + "."):
            return prefix, key[len(prefix) + 1 :]
    if key == RATE_KEY:
        return EVAL, key
    if key in SCENARIO_SCALARS:
        return SCENARIO, key
    section, dot, name = key.partition(".")
    mission_sections = {*SECTIONS, "control"}
    if not dot or not name:
        raise ValueError(
            f"{key}: unknown key; a key is SECTION.KEY as in the mission config "
            f"({', '.join(sorted(mission_sections))}) or the scenario "
            f"({', '.join(SCENARIO_TABLES)}), or {', '.join(SCENARIO_SCALARS)}, or {RATE_KEY}"
        )
    in_mission = section in mission_sections
    in_scenario = section in SCENARIO_TABLES
    if in_mission and in_scenario:  # [marker], [camera]: the key decides
        in_mission, in_scenario = _in_mission(section, name), _in_scenario(section, name)
        if in_mission and in_scenario:
            raise ValueError(
                f"{key}: both the mission config and the scenario have it; "
                f"write {CONFIG}.{key} or {SCENARIO}.{key}"
            )
        if not (in_mission or in_scenario):
            raise ValueError(
                f"{key}: unknown key; neither the mission config's [{section}] nor the "
                f"scenario's [{section}] has {name!r}"
            )
    if in_mission:
        return CONFIG, key  # its reader refuses a key the section does not have
    if in_scenario:
        return SCENARIO, key
    raise ValueError(
        f"{section}: unknown section; the mission config's are "
        f"{', '.join(sorted(mission_sections))}, the scenario's {', '.join(SCENARIO_TABLES)}"
    )


def make_axis(
    key: str, values: Sequence[Any], *, scenario_path: str | None, config_path: str | None,
    random_start: bool,
) -> SweepAxis:  # fmt: skip
    """The axis of `key`, every value checked alone against the base files by their readers
    (the grid's combinations are checked by the caller)."""
    target, name = resolve_key(key)
    if target == SCENARIO:
        drawn = DRAWN_PER_TRIAL + (DRAWN_RANDOM_START if random_start else ())
        if name in drawn:
            why = "--start random" if name.startswith("start.") else (
                "evaluation.trials.TrialRanges"
            )  # fmt: skip
            raise ValueError(
                f"{key}: every trial draws its own ({why}); sweeping it changes nothing"
            )
    for value in values:
        try:
            if target == CONFIG:
                overrides.mission_config(config_path, [(name, value)])
            elif target == SCENARIO:
                overrides.scenario(scenario_path, [(name, value)])
            else:
                check_rate(value)
        except ValueError as exc:
            raise ValueError(f"{key}={_shown(value)}: {exc}") from None
    return SweepAxis(key=key, target=target, name=name, values=tuple(values))


def sources_axis(path: str, scenario_path: str | None) -> SweepAxis:
    """The axis of `--sweep-sources FILE`: none, each of the file's error sources alone on
    the base scenario, all of them; every point checked by the scenario's reader."""
    from cfvision.evaluation.sources import sources

    found = sources(path)
    for name, sets in found.items():
        try:
            overrides.scenario(scenario_path, sets)
        except ValueError as exc:
            raise ValueError(f"{path}: the source {name!r}: {exc}") from None
    return SweepAxis(key=SOURCES, target=SOURCES, name=str(path), values=tuple(found),
                     sets=tuple(found.values()))  # fmt: skip


def check_rate(value: Any) -> float:
    """A loop rate in RATE_RANGE_HZ, as --rate-limit takes it."""
    lo, hi = RATE_RANGE_HZ
    if not _is_number(value):
        raise ValueError(f"{RATE_KEY}: must be a number, got {value!r}")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{RATE_KEY}: {value:g} Hz is out of range [{lo:g}, {hi:g}]")
    return float(value)


def rate_axis(text: str) -> SweepAxis:
    """The axis of `--sweep-rate 5,10,20`: every rate in RATE_RANGE_HZ, no duplicates."""
    lo, hi = RATE_RANGE_HZ
    rates: list[float] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            hz = float(part)
        except ValueError:
            raise ValueError(f"sweep-rate: {part!r} is not a number") from None
        if not (math.isfinite(hz) and lo <= hz <= hi):
            raise ValueError(f"sweep-rate: {hz:g} Hz is out of range [{lo:g}, {hi:g}]")
        if hz in rates:
            raise ValueError(f"sweep-rate: {hz:g} Hz given twice")
        rates.append(hz)
    if not rates:
        raise ValueError(f"sweep-rate: no rates in {text!r}")
    return SweepAxis(key=RATE_KEY, target=EVAL, name=RATE_KEY, values=tuple(rates))


def grid(axes: Sequence[SweepAxis]) -> list[tuple[Any, ...]]:
    """Every combination of the axes' values, the first axis slowest."""
    return list(itertools.product(*(a.values for a in axes)))


def point_values(axes: Sequence[SweepAxis], point: Sequence[Any]) -> dict[str, Any]:
    return {a.key: v for a, v in zip(axes, point, strict=True)}


def point_label(axes: Sequence[SweepAxis], point: Sequence[Any]) -> str:
    return ", ".join(a.describe(v) for a, v in zip(axes, point, strict=True))


def point_file_label(axes: Sequence[SweepAxis], point: Sequence[Any]) -> str:
    return "_".join(a.file_label(v) for a, v in zip(axes, point, strict=True))


def point_options(
    options: EvalOptions, axes: Sequence[SweepAxis], point: Sequence[Any]
) -> EvalOptions:
    """`options` with the point's values: mission and scenario overrides, the loop rate."""
    config = [(a.name, v) for a, v in zip(axes, point, strict=True) if a.target == CONFIG]
    scenario = [(a.name, v) for a, v in zip(axes, point, strict=True) if a.target == SCENARIO]
    for a, v in zip(axes, point, strict=True):
        if a.target == SOURCES:
            scenario.extend(a.overrides_at(v))
    out = dataclasses.replace(
        options,
        config_overrides=(*options.config_overrides, *config),
        scenario_overrides=(*options.scenario_overrides, *scenario),
    )
    for a, v in zip(axes, point, strict=True):
        if a.is_rate:
            out = dataclasses.replace(out, rate_limit_hz=float(v))
    return out
