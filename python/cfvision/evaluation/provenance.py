"""Where an evaluation's numbers come from: the code, the inputs, the seeds and the engine.

Written into every eval's JSON so that a result can be traced and flown again. The git commit
is read only when the package runs from a git checkout (its files tracked by the repository
around them); without git, or outside a checkout, it is null and nothing fails.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import shlex
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from cfvision.mission.config import MissionConfig
    from cfvision.mission.route import Route
    from cfvision.sim.world.scenario import Scenario

GIT_TIMEOUT_S = 5.0
PACKAGE_DIR = Path(__file__).resolve().parents[1]
_COMMIT = re.compile(r"^[0-9a-f]{40}([0-9a-f]{24})?$")  # SHA-1 or SHA-256


def _git(package_dir: Path, *args: str) -> subprocess.CompletedProcess[str] | None:
    git = shutil.which("git")
    if git is None:
        return None
    try:
        return subprocess.run(
            [git, "-C", str(package_dir), *args],
            capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=False,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None


def git_state(package_dir: Path | None = None) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout the package runs from; (None, None) when it does not
    run from one (an installed wheel, even inside some other repository) or git is absent.
    Dirty: tracked files differ from the commit."""
    where = PACKAGE_DIR if package_dir is None else package_dir
    tracked = _git(where, "ls-files", "--error-unmatch", "__init__.py")
    if tracked is None or tracked.returncode != 0:
        return None, None
    head = _git(where, "rev-parse", "HEAD")
    if head is None or head.returncode != 0 or not _COMMIT.match(head.stdout.strip()):
        return None, None
    status = _git(where, "status", "--porcelain", "--untracked-files=no")
    dirty = None if status is None or status.returncode != 0 else bool(status.stdout.strip())
    return head.stdout.strip(), dirty


def package_version() -> str:
    """The installed distribution's version, as `cfvision.__version__` reads it."""
    try:
        return version("cfvision")
    except PackageNotFoundError:
        return "0.0.0"


def jsonable(obj: Any) -> Any:
    """A dataclass tree (configs, scenarios) as JSON values: dataclasses and mappings as
    objects, sequences and sets as arrays, paths as strings, non-finite numbers as "inf",
    "-inf" or "nan" (JSON has none of them)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, set | frozenset):
        return sorted(jsonable(v) for v in obj)
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    return repr(obj)


def provenance(
    *,
    argv: Sequence[str],
    config: MissionConfig,
    scenario: Scenario,
    seed: int,
    trial_seeds: Sequence[int],
    workers: int,
    sweep: Sequence[Mapping[str, Any]] = (),
    engine: str | None = None,
    mission: str | Path | None = None,
    route: Route | None = None,
    cycles: int = 1,
) -> dict[str, Any]:
    """The `provenance` object of an eval's JSON. `config` and `scenario` are the ones the
    trials start from (a sweep's points set `sweep`'s keys over them); `workers` the processes
    that flew the trials (1: this process, no pool); `engine` names a cluster that flew them
    instead of this machine's pool; `mission` the route file every trial flew (`route` as read
    from it) and `cycles` the missions flown per trial, recharging in between."""
    commit, dirty = git_state()
    return {
        "cfvision_version": package_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "command_line": shlex.join(["cfvision", *argv]),
        "argv": list(argv),
        "engine": engine or ("process pool" if workers > 1 else "in process"),
        "workers": workers,
        "seed": seed,
        "trial_seeds": [int(s) for s in trial_seeds],
        "config": jsonable(config),
        "scenario": jsonable(scenario),
        "sweep": [dict(axis) for axis in sweep],
        "mission": None
        if mission is None
        else {"file": str(mission), "route": None if route is None else jsonable(route)},
        "cycles": int(cycles),
    }
