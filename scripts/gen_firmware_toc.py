#!/usr/bin/env python3
"""Writes python/cfvision/sim/wire/firmware_toc.py: the log and param TOCs that the Crazyflie
firmware (github.com/bitcraze/crazyflie-firmware) compiles for a Crazyflie 2.x.

    git clone https://github.com/bitcraze/crazyflie-firmware
    python scripts/gen_firmware_toc.py crazyflie-firmware

Which sources are compiled follows the Kbuild files from src/Kbuild down, with the options
configs/defconfig and configs/cf2_defconfig set and every other Kconfig option at its default
(choices at their default member; `depends on` of simple &&/||/! form honoured). In those
sources every LOG_GROUP_START ... LOG_GROUP_STOP and PARAM_GROUP_START ... PARAM_GROUP_STOP
block gives its entries with their types and flags (read-only, persistent), in file order;
LOG_ADD_DEBUG entries need CONFIG_DEBUG_LOG_ENABLE (default off) and are left out. A default
value is taken where the variable's initialiser in the same file is a plain number.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

OUT = (
    Path(__file__).resolve().parents[1] / "python" / "cfvision" / "sim" / "wire" / "firmware_toc.py"
)

LOG_TYPES = {
    "LOG_UINT8": "uint8_t",
    "LOG_UINT16": "uint16_t",
    "LOG_UINT32": "uint32_t",
    "LOG_INT8": "int8_t",
    "LOG_INT16": "int16_t",
    "LOG_INT32": "int32_t",
    "LOG_FLOAT": "float",
    "LOG_FP16": "FP16",
}
PARAM_TYPES = {
    "PARAM_UINT8": "uint8_t",
    "PARAM_UINT16": "uint16_t",
    "PARAM_UINT32": "uint32_t",
    "PARAM_INT8": "int8_t",
    "PARAM_INT16": "int16_t",
    "PARAM_INT32": "int32_t",
    "PARAM_FLOAT": "float",
}


class Tree:
    """Files of one firmware commit, read through git (the checkout or a bare mirror)."""

    def __init__(self, repo: Path) -> None:
        self.repo = repo
        self.commit = self._git("rev-parse", "HEAD").strip()
        self.files = set(self._git("ls-tree", "-r", "--name-only", "HEAD").split())

    def _git(self, *args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(self.repo), *args], check=True, capture_output=True, text=True
        ).stdout

    def read(self, path: str) -> str:
        return self._git("show", f"HEAD:{path}")


def kconfig_options(tree: Tree) -> set[str]:
    """The options that are on: set in the defconfigs, or on by default."""
    on: set[str] = set()
    off: set[str] = set()
    for config in ("configs/defconfig", "configs/cf2_defconfig"):
        for line in tree.read(config).splitlines():
            if m := re.match(r"CONFIG_(\w+)=y", line):
                on.add(m.group(1))
            elif m := re.match(r"# CONFIG_(\w+) is not set", line):
                off.add(m.group(1))
    defaults: dict[str, tuple[bool, str]] = {}  # name -> (default y, depends-on expression)
    choice_defaults: list[str] = []
    for path in sorted(p for p in tree.files if p.endswith("Kconfig")):
        name: str | None = None
        depends: list[str] = []
        in_choice = False
        for raw in tree.read(path).splitlines():
            line = raw.strip()
            if m := re.match(r"(?:menu)?config\s+(\w+)", line):
                name, depends = m.group(1), []
                defaults.setdefault(name, (False, ""))
            elif line == "choice":
                in_choice, name = True, None
            elif line == "endchoice":
                in_choice = False
            elif m := re.match(r"depends on\s+(.+)", line):
                depends.append(m.group(1))
                if name:
                    defaults[name] = (defaults[name][0], " && ".join(f"({d})" for d in depends))
            elif m := re.match(r"default\s+(\w+)(?:\s+if\s+(.+))?$", line):
                value, cond = m.group(1), m.group(2)
                if in_choice and name is None:
                    choice_defaults.append(value)
                elif name and value == "y" and not defaults[name][0]:
                    expr = " && ".join(f"({d})" for d in depends + ([cond] if cond else []))
                    defaults[name] = (True, expr)
    on.update(choice_defaults)

    def holds(expr: str) -> bool:
        py = re.sub(r"\b([A-Z_][A-Z0-9_]*)\b", lambda m: f"({m.group(1)!r} in on)", expr)
        py = py.replace("&&", " and ").replace("||", " or ").replace("!", " not ")
        try:
            # eval of our own rewrite of a Kconfig expression: names became membership tests
            return bool(eval(py, {"on": on}))
        except SyntaxError:
            return False

    for _ in range(5):  # options that depend on options: settle
        for option, (default_y, expr) in defaults.items():
            if default_y and option not in off and (not expr or holds(expr)):
                on.add(option)
    return on


def compiled_sources(tree: Tree, options: set[str]) -> list[str]:
    sources: list[str] = []

    def walk(directory: str) -> None:
        kbuild = f"{directory}/Kbuild"
        if kbuild not in tree.files:
            return
        for line in tree.read(kbuild).splitlines():
            m = re.match(r"obj-(y|\$\(CONFIG_(\w+)\))\s*\+=\s*(.+)", line.strip())
            if not m or (m.group(2) and m.group(2) not in options):
                continue
            for item in m.group(3).split():
                if item.endswith("/"):
                    walk(f"{directory}/{item.rstrip('/')}")
                elif item.endswith(".o"):
                    source = f"{directory}/{item[:-2]}.c"
                    if source in tree.files:
                        sources.append(source)

    walk("src")
    return sources


_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_NUMBER = r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)[fFuUlL]*"


def _number(token: str, macros: dict[str, float]) -> float | None:
    token = token.strip().strip("()")
    if re.fullmatch(_NUMBER, token):
        return float(token.rstrip("fFuUlL"))
    return macros.get(token)


def _default(text: str, address: str, macros: dict[str, float]) -> float | None:
    """The initial value of `&var` or `&var.field`: a number or a #define of one, from the
    variable's initialiser or, for a field, a designated initialiser `.field = ...`."""
    target = address.lstrip("&").strip()
    if re.fullmatch(r"\w+", target):
        m = re.search(rf"\b{target}\s*=\s*([^;,{{}}]+?)\s*;", text)
    elif m2 := re.fullmatch(r"\w+\.(\w+)", target):
        m = re.search(rf"\.{m2.group(1)}\s*=\s*([^;,{{}}]+?)\s*[,}}]", text)
    else:
        return None
    return _number(m.group(1), macros) if m else None


def numeric_macros(tree: Tree) -> dict[str, float]:
    """`#define NAME number` from the firmware's headers; the Crazyflie 2 platform's first."""
    macros: dict[str, float] = {}
    headers = sorted(p for p in tree.files if p.startswith("src/") and p.endswith(".h"))
    headers.sort(key=lambda p: 0 if "cf2" in p else 1)
    for header in headers:
        for m in re.finditer(rf"^#define\s+(\w+)\s+\(?({_NUMBER})\)?\s*$", tree.read(header), re.M):
            macros.setdefault(m.group(1), float(m.group(2).rstrip("fFuUlL")))
    return macros


def _calls(body: str) -> list[tuple[str, str]]:
    """(macro, argument text) of every LOG_ADD*/PARAM_ADD* call, parentheses balanced."""
    calls = []
    for m in re.finditer(r"\b((?:LOG|PARAM)_ADD\w*)\s*\(", body):
        depth, i = 1, m.end()
        while i < len(body) and depth:
            depth += {"(": 1, ")": -1}.get(body[i], 0)
            i += 1
        calls.append((m.group(1), body[m.end() : i - 1]))
    return calls


def entries(
    tree: Tree, sources: list[str], macros: dict[str, float]
) -> tuple[list[tuple[str, ...]], list[tuple[object, ...]]]:
    logs: list[tuple[str, ...]] = []
    params: list[tuple[object, ...]] = []
    seen: set[tuple[str, str]] = set()
    for source in sources:
        text = _COMMENT.sub("", tree.read(source))
        for kind, group, body in re.findall(
            r"\b(LOG|PARAM)_GROUP_START\(\s*(\w+)\s*\)(.*?)\b\1_GROUP_STOP\(\s*\2\s*\)", text, re.S
        ):
            for macro, args in _calls(body):
                parts = [a.strip() for a in args.split(",")]
                if len(parts) < 3 or macro in ("LOG_ADD_DEBUG",) or macro.endswith("GROUP"):
                    continue
                type_expr, name, address = parts[0], parts[1], parts[2]
                if (kind, f"{group}.{name}") in seen:
                    continue
                seen.add((kind, f"{group}.{name}"))
                flags = {f.strip() for f in type_expr.split("|")}
                if kind == "LOG":
                    base = next((LOG_TYPES[f] for f in flags if f in LOG_TYPES), None)
                    if base:
                        logs.append((group, name, base))
                else:
                    base = next((PARAM_TYPES[f] for f in flags if f in PARAM_TYPES), None)
                    if base:
                        default = _default(text, address, macros)
                        params.append(
                            (
                                group,
                                name,
                                base,
                                "PARAM_RONLY" in flags,
                                "PARAM_PERSISTENT" in flags,
                                default,
                            )
                        )
    return logs, params


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    tree = Tree(Path(sys.argv[1]))
    options = kconfig_options(tree)
    sources = compiled_sources(tree, options)
    logs, params = entries(tree, sources, numeric_macros(tree))
    lines = [
        '"""The log and param TOCs of the Crazyflie 2.x firmware, generated by',
        "scripts/gen_firmware_toc.py from github.com/bitcraze/crazyflie-firmware at",
        f"{tree.commit} ({len(sources)} compiled sources). Do not edit: re-run the script.",
        "",
        "LOG: (group, name, type). PARAM: (group, name, type, read_only, persistent, default or",
        'None where the source\'s initialiser is not a plain number)."""',
        "",
        "from __future__ import annotations",
        "",
        f'FIRMWARE_COMMIT = "{tree.commit}"',
        "",
        "LOG: tuple[tuple[str, str, str], ...] = (",
        *(f"    ({g!r}, {n!r}, {t!r})," for g, n, t in logs),
        ")",
        "",
        "PARAM: tuple[tuple[str, str, str, bool, bool, float | None], ...] = (",
        *(f"    ({g!r}, {n!r}, {t!r}, {ro}, {pe}, {d!r})," for g, n, t, ro, pe, d in params),
        ")",
        "",
    ]
    OUT.write_text("\n".join(lines))
    print(f"{OUT}: {len(logs)} log variables, {len(params)} params from {len(sources)} sources")
    return 0


if __name__ == "__main__":
    sys.exit(main())
