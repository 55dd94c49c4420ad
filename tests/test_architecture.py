"""The package's imports point only down its layers, and its parameters say what they take.

Every module under python/cfvision is parsed with `ast`; every import counts, wherever it
stands (module level, inside a function, under TYPE_CHECKING) and however it is spelt
(`import a.b`, `from a import b`, `from . import b`, `from ..b import c`). A module may import
its own top-level package and any package of a lower layer, never a higher one nor another
package of its own layer. The simulator has a table of its own for its sub-packages (wire,
physics, firmware, ...), held the same way within cfvision.sim. (A name built at run time for
importlib, as cli.py does for its subcommands, is not seen.)
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "python" / "cfvision"


@dataclass(frozen=True)
class LayerTable:
    """The layers of one package's children, bottom to top. Each entry: (the sub-packages or
    modules directly under `root`, why there); children in one entry are siblings: neither may
    import the other."""

    root: str  # dotted: "cfvision", "cfvision.sim"
    layers: tuple[tuple[frozenset[str], str], ...]

    @property
    def rank(self) -> dict[str, int]:
        return {name: rank for rank, (names, _) in enumerate(self.layers) for name in names}

    @property
    def directory(self) -> Path:
        return PACKAGE_DIR.joinpath(*self.root.split(".")[1:])


PACKAGE_LAYERS = LayerTable(
    "cfvision",
    (
        (frozenset({"frames", "config_files", "config_fields", "_cfcore"}),
         "frame conversions and file reading: plain helpers that know nothing of cfvision"),
        (frozenset({"core"}),
         "the backend choice and the pure-Python twin of the Rust core; uses the frames"),
        (frozenset({"vision", "link"}),
         "marker detection and calibration on the core; the Link interface and its cflib side"),
        (frozenset({"camera"}),
         "capture sources and the latest-frame slot, stamped on the link's clock"),
        (frozenset({"mission", "sim"}),
         "the mission (config, states, runner) knows only Link, frames and the core; the"
         " simulated Crazyflie knows only the bottom layers: neither knows the other"),
        (frozenset({"flightlog"}),
         "CSV/JSON/video log and plots of the records the mission hands it"),
        (frozenset({"view"}),
         "the Rerun view of those records, live or replayed from a flight log"),
        (frozenset({"flights"}),
         "the only place that wires a mission to a vehicle (cflib or the simulator) and a log"),
        (frozenset({"evaluation", "benchmarks"}),
         "Monte-Carlo trials and `cfvision bench` sections, built on flights"),
        (frozenset({"commands", "reference_docs"}),
         "the `cfvision` subcommands, and the writer of the documented-keys pages"),
        (frozenset({"cli"}),
         "the entry point that dispatches to a subcommand"),
    ),
)  # fmt: skip

# The simulated Crazyflie's own layers (the table in sim/__init__.py's docstring).
SIM_LAYERS = LayerTable(
    "cfvision.sim",
    (
        (frozenset({"faults", "wire"}),
         "the fault schedule every part asks; CRTP framing, packet contents, TOCs, services"
         " and the UDP server, which know nothing of what flies"),
        (frozenset({"stand"}),
         "where the marker stand is at a time: its scenario path and the marker_moved fault"),
        (frozenset({"physics", "camera"}),
         "the body (vehicle under its controllers, battery, room) takes the wire's setpoint;"
         " the camera (scene, renderer, analog link) asks the faults: neither knows the other"),
        (frozenset({"firmware"}),
         "commander, planner and supervisor, on the vehicle's estimate and the wire's packets"),
        (frozenset({"world"}),
         "the scenario that describes a world and the World that steps body, firmware, faults"),
        (frozenset({"drivers"}),
         "the real-time simulator over UDP and the lockstep runner, which step the world"),
    ),
)  # fmt: skip

TABLES = (PACKAGE_LAYERS, SIM_LAYERS)


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, dotted ("cfvision.mission.runner")
    target: str  # the imported module or name, dotted ("cfvision.sim.world.world")
    line: int

    def __str__(self) -> str:
        return f"{self.module} (line {self.line}) imports {self.target}"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules(table: LayerTable = PACKAGE_LAYERS) -> list[Path]:
    return sorted(table.directory.rglob("*.py"))


def imports_of(path: Path, source: str | None = None) -> Iterator[Import]:
    """Every import in the file (or in `source`, read as if it were that file), relative ones
    made absolute; `from a import b` yields `a.b` (a submodule or a name in `a`: either way
    it belongs to `a`'s package)."""
    module = module_name(path)
    is_package = path.name == "__init__.py"
    here = module.split(".") if is_package else module.split(".")[:-1]
    text = path.read_text(encoding="utf-8") if source is None else source
    for node in ast.walk(ast.parse(text, str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(module, alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for alias in node.names:
                yield Import(module, f"{prefix}.{alias.name}", node.lineno)


def layer_of(dotted: str, root: str = "cfvision") -> str | None:
    """The child of `root` a dotted name belongs to ("" for `root` itself); None outside it."""
    parts, top = dotted.split("."), root.split(".")
    if parts[: len(top)] != top:
        return None
    return parts[len(top)] if len(parts) > len(top) else ""


def upward_imports(
    path: Path, source: str | None = None, table: LayerTable = PACKAGE_LAYERS
) -> list[str]:
    """The imports of one module (see imports_of) that do not point down `table`'s layers,
    each named."""
    rank = table.rank
    bad: list[str] = []
    for imp in imports_of(path, source):
        here, there = layer_of(imp.module, table.root), layer_of(imp.target, table.root)
        if here is None or there is None or here == there or here == "":
            continue  # outside the table's package, within one child, or the package's __init__
        if there == "":
            bad.append(f"{imp}: the {table.root} package itself (import the module instead)")
        elif table is PACKAGE_LAYERS and there == "__version__":
            continue  # from the package's own __init__, which imports nothing of cfvision
        elif here not in rank or there not in rank:
            missing = here if here not in rank else there
            bad.append(f"{imp}: {missing!r} has no layer in {table.root}'s table")
        elif rank[there] == rank[here]:
            bad.append(f"{imp}: {there!r} is a sibling of {here!r} (same layer)")
        elif rank[there] > rank[here]:
            bad.append(f"{imp}: {there!r} is a layer above {here!r}")
    return bad


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.root)
def test_every_package_has_a_layer(table: LayerTable) -> None:
    root = table.directory
    tops = {p.relative_to(root).parts[0] for p in package_modules(table) if p.parent != root}
    tops |= {p.stem for p in root.glob("*.py") if p.stem != "__init__"}
    tops |= {p.name.split(".")[0] for p in root.glob("_cfcore*")}
    missing = sorted(tops - set(table.rank))
    assert not missing, f"no layer in {table.root}'s table for {missing}"


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.root)
def test_imports_point_down(table: LayerTable) -> None:
    bad = [line for path in package_modules(table) for line in upward_imports(path, table=table)]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_sim_docstring_shows_the_table() -> None:
    # The table a reader sees in sim/__init__.py is the one this file holds the code to.
    doc = ast.get_docstring(ast.parse((SIM_LAYERS.directory / "__init__.py").read_text("utf-8")))
    shown: dict[int, set[str]] = {}
    layer = 0
    for line in (doc or "").splitlines():
        words = line[4:].split()
        if not line.startswith("    ") or not words or words[0] == "layer":
            continue
        if words[0].isdigit():
            layer, words = int(words[0]), words[1:]
        if line[4:11].strip() or line[11:23].strip():  # a row that names a package or module
            shown.setdefault(layer, set()).add(words[0].removesuffix("/").removesuffix(".py"))
    held = {rank + 1: set(names) for rank, (names, _) in enumerate(SIM_LAYERS.layers)}
    assert shown == held


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from cfvision.sim.world.world import World\n", "'sim' is a sibling of 'mission'"),
        ("def f():\n    from cfvision.flights import realtime\n",
         "'flights' is a layer above 'mission'"),
        ("from ...flightlog import writer\n", "imports cfvision.flightlog.writer"),
        ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import cfvision.sim\n",
         "imports cfvision.sim: 'sim' is a sibling"),
    ],
)  # fmt: skip
def test_an_upward_import_is_named(source: str, expected: str) -> None:
    # The checker itself: a mission module importing upwards, spelt four ways.
    bad = upward_imports(PACKAGE_DIR / "mission" / "sub" / "_fake.py", source)
    assert len(bad) == 1 and expected in bad[0], bad


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from cfvision.sim.firmware.firmware import Firmware\n",
         "'firmware' is a layer above 'physics'"),
        ("from ..camera import scene\n", "'camera' is a sibling of 'physics'"),
        ("def f():\n    import cfvision.sim.drivers.lockstep\n",
         "'drivers' is a layer above 'physics'"),
        ("from cfvision import sim\n", "the cfvision.sim package itself"),
        ("from cfvision.sim import world\n", "'world' is a layer above 'physics'"),
        ("from cfvision.sim import helpers\n", "'helpers' has no layer in cfvision.sim's"),
    ],
)  # fmt: skip
def test_an_upward_import_within_sim_is_named(source: str, expected: str) -> None:
    # The same checker on sim's own table: a physics module importing across or upwards.
    bad = upward_imports(PACKAGE_DIR / "sim" / "physics" / "_fake.py", source, SIM_LAYERS)
    assert len(bad) == 1 and expected in bad[0], bad


def test_sim_allows_what_points_down() -> None:
    # ... and lets through what the table allows: a lower layer, its own package, outside sim.
    source = (
        "from cfvision.sim.wire.setpoint import Setpoint\n"
        "from cfvision.sim.physics import battery\n"
        "from . import geometry\n"
        "from cfvision.frames import wrap_angle\n"
    )
    assert upward_imports(PACKAGE_DIR / "sim" / "physics" / "_fake.py", source, SIM_LAYERS) == []


# --- parameters typed Any where a project type is meant ----------------------------------
# Names that, in this package, always stand for one of its own objects (a Scenario, a World,
# a MissionConfig, a MissionRunner, ...): a parameter or field of that name typed `Any` hides
# what it takes from the reader and from mypy.
PROJECT_OBJECT_NAMES = frozenset(
    {"scenario", "world", "config", "runner", "spec", "options", "flight", "sim", "rig",
     "result", "landing", "trial", "params", "calibration", "renderer", "scene", "link",
     "detector", "core", "out", "camera"}
)  # fmt: skip
# In these packages no parameter or dataclass field is bare `Any` unless its name says it
# takes anything (a JSON value, keyword values).
STRICT_PACKAGES = ("flights", "mission")
GENERIC_NAMES = frozenset({"value", "values", "obj"})


def any_annotated(path: Path) -> Iterator[tuple[str, int]]:
    """(name, line) of every parameter and class-level annotated field typed bare `Any`."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            a = node.args
            for arg in [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]:
                if arg is not None and _is_any(arg.annotation):
                    yield f"{node.name}({arg.arg})", arg.lineno
        elif isinstance(node, ast.ClassDef):
            for stmt in node.body:
                if (
                    isinstance(stmt, ast.AnnAssign)
                    and isinstance(stmt.target, ast.Name)
                    and _is_any(stmt.annotation)
                ):
                    yield f"{node.name}.{stmt.target.id}", stmt.lineno


def _is_any(annotation: ast.expr | None) -> bool:
    if annotation is None:
        return False
    text = ast.unparse(annotation).strip("'\"")
    return text in ("Any", "typing.Any", "Any | None", "None | Any")


def _bare(name: str) -> str:
    inner = name[name.index("(") + 1 : -1] if "(" in name else name.rsplit(".", 1)[-1]
    return inner.lstrip("_")


def test_no_project_object_typed_any() -> None:
    bad: list[str] = []
    for path in package_modules():
        module = module_name(path)
        strict = layer_of(module) in STRICT_PACKAGES
        for name, line in any_annotated(path):
            bare = _bare(name)
            if bare in PROJECT_OBJECT_NAMES or (strict and bare not in GENERIC_NAMES):
                bad.append(f"{module} (line {line}): {name} is typed Any")
    assert not bad, "use the project's type or a Protocol:\n" + "\n".join(bad)


def test_each_class_name_names_one_thing() -> None:
    # One name, one meaning: `from cfvision.x import Estimate` must not depend on which x.
    where: dict[str, list[str]] = {}
    for path in package_modules():
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ClassDef):
                where.setdefault(node.name, []).append(module_name(path))
    twice = {name: modules for name, modules in where.items() if len(modules) > 1}
    assert not twice, f"class names defined more than once: {twice}"
