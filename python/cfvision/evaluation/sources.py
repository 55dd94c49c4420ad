"""Each error source of a scenario alone: the sweep axis of `cfvision eval --sweep-sources FILE`.

The file is a scenario (`scenarios/realistic.toml`) read as a list of the keys it sets. Its
keys are grouped into the physical sources a reader asks about (the camera's mount, its
calibration, the air, ...: `GROUPS`, by key prefix); a key no group names is a source of its
own, so nothing the file sets is left out of the table. The axis's points are `none` (the
base scenario, `--scenario` or the thesis's), each source alone on top of the base, and `all`
(every key of the file on top of the base: the file itself when the base is the thesis's).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cfvision.config_files import load_toml
from cfvision.evaluation.overrides import Override

NONE, ALL = "none", "all"
# (source name, the key prefixes it holds), in the order of the table. A prefix ending in "_"
# holds the keys it begins ("camera.mount_": the mount's pitch, yaw, roll and offset); any
# other is a key or a table ("camera.analog": every key of [camera.analog]).
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("marker print", ("marker.size_m", "marker.nominal_size_m")),
    ("marker bow", ("marker.sag_mm",)),
    ("camera mount", ("camera.mount_",)),
    ("frame timing", ("camera.latency_", "camera.frame_timestamps", "camera.drop_probability")),
    ("image noise", ("camera.noise_sigma", "camera.shot_noise", "camera.blur_sigma_px")),
    ("lighting", ("camera.exposure", "camera.contrast", "camera.brightness", "camera.glare_")),
    ("motion blur", ("camera.blur_body_rates", "camera.exposure_time_s")),
    ("calibration", ("camera.calibration_error",)),
    ("analog video", ("camera.analog", "camera.interference_")),
    ("flow drift", ("vehicle.flow_drift_m_per_min",)),
    ("flow scale", ("vehicle.flow_scale_error", "vehicle.flow_min_height_m")),
    ("ground effect", ("vehicle.ground_effect",)),
    ("air", ("wind", "faults")),
)
# Keys that name the file, not an error.
NOT_A_SOURCE = ("name",)
# Tables that say what the landings are held to (`[goal]`), not what they meet: in `all` (the
# file itself), never a source of their own (its row would be `none` again).
NOT_A_SOURCE_TABLES = ("goal",)


def _leaves(data: Mapping[str, Any], prefix: str = "") -> list[Override]:
    """Every (dotted key, value) the parsed tables set; an array (of tables) is one value."""
    out: list[Override] = []
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.extend(_leaves(value, dotted + "."))
        else:
            out.append((dotted, value))
    return out


def _within(key: str, prefix: str) -> bool:
    if prefix.endswith("_"):
        return key.startswith(prefix)
    return key == prefix or key.startswith(prefix + ".")


def sources(path: str | Path) -> dict[str, tuple[Override, ...]]:
    """The file's sources in table order, each with the overrides that switch it on: `none`
    first, `all` last (every key, `[goal]` included). A file that sets no error is refused."""
    data = load_toml(path)
    keys = [(k, v) for k, v in _leaves(data) if k not in NOT_A_SOURCE]
    if not keys:
        raise ValueError(f"{path}: sets no key, so there is no source to switch on")
    found: dict[str, list[Override]] = {}
    for key, value in keys:
        if any(_within(key, t) for t in NOT_A_SOURCE_TABLES):
            continue
        name = next((n for n, prefixes in GROUPS if any(_within(key, p) for p in prefixes)), key)
        found.setdefault(name, []).append((key, value))
    if not found:
        raise ValueError(f"{path}: sets no error source, only what names or judges the landings")
    order = [n for n, _ in GROUPS if n in found] + [n for n in found if n not in dict(GROUPS)]
    out: dict[str, tuple[Override, ...]] = {NONE: ()}
    out.update((n, tuple(found[n])) for n in order)
    out[ALL] = tuple(keys)
    return out
