"""A mission config or scenario with some of its keys set, read through its own reader.

An override is a dotted key as the TOML file writes it (`approach.standoff_m`,
`camera.frame_rate_hz`) and a value. It is set in the file's parsed tables (or in empty ones,
without a file) and the whole is read again by `mission.config.config_from_mapping` or
`Scenario.from_mapping`, so a swept value is checked, and refused, exactly as the same line in
the file would be, with the same message.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cfvision.config_files import load_toml

if TYPE_CHECKING:
    from cfvision.mission.config import MissionConfig
    from cfvision.sim.world.scenario import Scenario

# (dotted key, value)
Override = tuple[str, Any]


def with_value(data: Mapping[str, Any], key: str, value: Any) -> dict[str, Any]:
    """A deep copy of the parsed tables `data` with the dotted `key` set to `value`; the
    tables on the way are made when missing."""
    out = copy.deepcopy(dict(data))
    parts = key.split(".")
    table: dict[str, Any] = out
    for depth, part in enumerate(parts[:-1]):
        inner = table.setdefault(part, {})
        if not isinstance(inner, dict):
            where = ".".join(parts[: depth + 1])
            raise ValueError(f"{where}: is a value, not a table, so {key} cannot be set")
        table = inner
    table[parts[-1]] = value
    return out


def mission_config(path: str | Path | None, overrides: Sequence[Override] = ()) -> MissionConfig:
    """The mission config of the file at `path` (None: the defaults) with `overrides` set."""
    from cfvision.mission.config import MAX_CONFIG_BYTES, config_from_mapping, load_config

    if not overrides:
        return load_config(path)
    data: dict[str, Any] = load_toml(path, MAX_CONFIG_BYTES) if path is not None else {}
    for key, value in overrides:
        data = with_value(data, key, value)
    return config_from_mapping(data)


def scenario(path: str | Path | None, overrides: Sequence[Override] = ()) -> Scenario:
    """The scenario of the file at `path` (None: the thesis scenario) with `overrides` set;
    relative paths in it stay relative to the file's folder."""
    from cfvision.sim.world.scenario import Scenario

    if not overrides:
        return Scenario.from_file(path) if path is not None else Scenario()
    data: dict[str, Any] = load_toml(path) if path is not None else {}
    for key, value in overrides:
        data = with_value(data, key, value)
    base_dir = Path(path).parent if path is not None else None
    return Scenario.from_mapping(data, base_dir=base_dir)
