"""The README's examples run as written.

Its fenced snippets are extracted: ```bash/```sh/```shell/```console blocks and untagged blocks
whose lines are commands (`cfvision ...`, `python3 ...`, `pip ...`, or `$ ` prompts) are shell;
```python blocks are Python. Python snippets run in a fresh interpreter in a temporary folder.
Shell commands run there too when they are cheap (any `--help`, `cfvision detect`,
`cfvision marker`), beside the files the README names (a short rendered clip `flight.avi`, the
thesis calibration as `calib.yaml`, rendered frames `*.png`); the expensive ones are only
parsed by cfvision's own argument parser, each listed below with the reason. Commands that are
neither are listed too, so a new kind of command in the README fails here until it is placed.
Inline `cfvision ...` commands in the prose are parsed as well, and inline `cfvision.x.y`
Python names must exist.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import cfvision
from cfvision import cli

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text(encoding="utf-8")

SHELL_LANGS = {"bash", "sh", "shell", "console"}
PYTHON_LANGS = {"python", "py", "pycon"}
# First words of a line that make an untagged block a shell block.
COMMAND_WORDS = {"cfvision", "python", "python3", "pip", "bash", "."}

# Subcommands run for real: quick, and they need only files made here.
RUN = {"detect", "marker"}
# Subcommands only parsed, and why.
PARSE_ONLY = {
    "fly": "a whole flight in real time against a simulator process (tens of seconds); "
    "tests/flights/test_fly_*.py fly it",
    "eval": "many simulated landings (minutes); tests/commands/test_eval_command.py runs one trial",
    "bench": "times every stage of both backends (minutes)",
    "sim": "serves a simulated Crazyflie until Ctrl-C",
    "calibrate": "reads a camera or renders and fits dozens of views (seconds); "
    "tests/commands/test_calibrate.py runs it on the simulator's camera and on a folder",
    "map": "renders or reads dozens of views and bundle-adjusts them (seconds); "
    "tests/commands/test_map.py runs it on the simulator's markers, a folder and a video",
    "plot": "needs a flight log (LOGDIR) from a flight",
    "view": "needs a flight log (LOGDIR) from a flight; tests/view/test_view.py replays one",
}
# Commands that are not cfvision's, never run here, and why (matched on their start).
NOT_RUN = {
    "python3 -m venv": "makes a virtualenv: this test already runs in the installed package",
    ". .venv/bin/activate": "activates that virtualenv",
    "pip install": "installs the package (network, a Rust build); the extras it names are checked",
    "python -m pytest": "the test suite itself",
    "bash .ci/run": "the whole CI run",
    "rerun ": "opens the Rerun viewer's window",
}
# Inline Python in the prose that is evaluated (with the public names of the module it calls
# into, as `from cfvision.vision import *` would give them).
EVALUATED_INLINE_PREFIXES = ("cfvision.vision.MarkerDetector(",)
# Names the README's examples import from the package: while one is missing, an inline example
# that needs it is an expected failure; once exported, a real test.
PENDING_EXPORTS = {"cfvision.vision": ("CameraCalibration",)}


@dataclass(frozen=True)
class Snippet:
    kind: str  # "shell" or "python"
    text: str
    line: int  # 1-based line of the opening fence

    @property
    def id(self) -> str:
        return f"README.md:{self.line}"


def extract_snippets(markdown: str) -> list[Snippet]:
    """The shell and Python snippets of a Markdown text, in order."""
    out: list[Snippet] = []
    for m in re.finditer(r"^```[ \t]*([\w+-]*)[^\n]*\n(.*?)^```[ \t]*$", markdown, re.M | re.S):
        lang, body = m.group(1).lower(), m.group(2)
        line = markdown.count("\n", 0, m.start()) + 1
        if lang in PYTHON_LANGS:
            out.append(Snippet("python", body, line))
        elif lang in SHELL_LANGS or (lang == "" and _looks_like_commands(body)):
            out.append(Snippet("shell", body, line))
    return out


def _looks_like_commands(body: str) -> bool:
    lines = [ln.strip() for ln in body.splitlines() if ln.strip()]
    if not lines:
        return False
    if lines[0].startswith("$ "):
        return True
    return all(ln.split()[0] in COMMAND_WORDS for ln in lines)


def shell_commands(snippet: Snippet) -> list[str]:
    """The commands of a shell snippet: `$ `-prompted lines when it has prompts (the rest is
    output), otherwise every line; `a && b` is two commands; comments dropped."""
    lines = snippet.text.splitlines()
    if any(ln.startswith("$ ") for ln in lines):
        lines = [ln[2:] for ln in lines if ln.startswith("$ ")]
    commands: list[str] = []
    for ln in lines:
        # As typed (globs and quotes stay for bash), without a trailing comment.
        ln = re.sub(r"(^|\s)#.*$", "", ln).strip()
        commands.extend(part.strip() for part in ln.split("&&") if part.strip())
    return commands


def inline_spans(markdown: str) -> list[str]:
    """The inline code spans of the prose (fenced blocks left out), whitespace collapsed: a
    span may wrap a line."""
    prose = re.sub(r"^```.*?^```[ \t]*$", "", markdown, flags=re.M | re.S)
    return [" ".join(s.split()) for s in re.findall(r"`([^`]+)`", prose)]


def inline_cfvision_commands(markdown: str) -> list[str]:
    """`cfvision ...` commands in inline code spans of the prose."""
    return list(dict.fromkeys(s for s in inline_spans(markdown) if s.startswith("cfvision ")))


def inline_python_names(markdown: str) -> list[str]:
    """Inline code spans that start with a dotted `cfvision.` name (up to any call)."""
    return list(dict.fromkeys(s for s in inline_spans(markdown) if re.match(r"cfvision\.\w", s)))


def _dotted_prefix(span: str) -> str:
    m = re.match(r"cfvision(\.\w+)+", span)
    assert m is not None
    return m.group(0)


def resolve(dotted: str) -> Any:
    """The object a dotted name stands for: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:n]))
        except ImportError:
            continue
        for attr in parts[n:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


SNIPPETS = extract_snippets(TEXT)
SHELL = [(s, c) for s in SNIPPETS if s.kind == "shell" for c in shell_commands(s)]
PYTHON = [s for s in SNIPPETS if s.kind == "python"]


def _subcommand(words: list[str]) -> str | None:
    return next((w for w in words[1:] if not w.startswith("-")), None)


def _is_synopsis(command: str) -> bool:
    """A usage line such as `cfvision sim [--port 19850] [--seed S]`, not a command."""
    return bool(re.search(r"\[--?\w", command))


# --- the extraction itself -------------------------------------------------------------------
def test_extraction_finds_the_readme_examples() -> None:
    assert SNIPPETS, "README.md has no shell or Python snippet"
    firsts = {shlex.split(c)[0] for _, c in SHELL}
    assert "cfvision" in firsts and "pip" in firsts
    sample = "```console\n$ cfvision --help\nusage: ...\n```\n\n```\nsome output\n```\n"
    (snippet,) = extract_snippets(sample)
    assert shell_commands(snippet) == ["cfvision --help"]
    (py,) = extract_snippets("```python\nimport cfvision\n```\n")
    assert py.kind == "python" and py.text == "import cfvision\n"


def test_every_command_is_placed() -> None:
    """Each command is run, parsed, or listed in NOT_RUN: nothing falls through."""
    for snippet, command in SHELL:
        words = shlex.split(command)
        if words[0] == "cfvision":
            sub = _subcommand(words)
            assert sub is None or sub in RUN or sub in PARSE_ONLY or "--help" in words, (
                f"{snippet.id}: `{command}`: add {sub!r} to RUN or PARSE_ONLY with a reason"
            )
        else:
            assert any(command.startswith(p) for p in NOT_RUN), (
                f"{snippet.id}: `{command}` is not a cfvision command: list it in NOT_RUN"
            )


# --- parsed ----------------------------------------------------------------------------------
def _parse(command: str, where: str) -> None:
    words = shlex.split(command)
    assert words[0] == "cfvision"
    try:
        cli.build_parser().parse_args(words[1:])
    except SystemExit as exc:  # argparse's usage error (printed to stderr)
        pytest.fail(f"{where}: `{command}` is refused by cfvision's parser (exit {exc.code})")


def test_a_wrong_command_is_caught() -> None:
    with pytest.raises(pytest.fail.Exception, match="refused"):
        _parse("cfvision eval --trails 100", "here")


PARSED = [
    (s, c)
    for s, c in SHELL
    if shlex.split(c)[0] == "cfvision" and not _is_synopsis(c) and "--help" not in c.split()
]


@pytest.mark.parametrize("command", [c for _, c in PARSED], ids=[f"{s.id} {c}" for s, c in PARSED])
def test_commands_parse(command: str) -> None:
    _parse(command, "README.md")


@pytest.mark.parametrize("command", inline_cfvision_commands(TEXT))
def test_inline_commands_parse(command: str) -> None:
    _parse(command, "README.md (inline)")


SYNOPSES = [(s, c) for s, c in SHELL if _is_synopsis(c)]


@pytest.mark.parametrize("command", [c for _, c in SYNOPSES])
def test_synopsis_options_exist(command: str) -> None:
    words = shlex.split(command)
    sub = _subcommand(words)
    assert sub is not None
    parser = dict(
        (name, p)
        for a in cli.build_parser()._actions
        if isinstance(a, argparse._SubParsersAction)
        for name, p in a.choices.items()
    )[sub]
    known = {o for a in parser._actions for o in a.option_strings}
    for option in re.findall(r"\[(--?[\w-]+)", command):
        assert option in known, f"`{command}`: cfvision {sub} has no option {option}"


def test_pip_extras_exist() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"][
        "optional-dependencies"
    ]
    for _, command in SHELL:
        if command.startswith("pip install"):
            for name in re.findall(r"\.\[([\w,-]+)\]", command):
                for extra in name.split(","):
                    assert extra in extras, f"`{command}`: no extra {extra!r} in pyproject.toml"


# --- run -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReadmeFiles:
    folder: Path
    truth: dict[str, float]  # "path:frame" -> the marker's true distance, metres


@pytest.fixture(scope="module")
def readme_files(tmp_path_factory: pytest.TempPathFactory) -> ReadmeFiles:
    """A folder with the files the README's examples name: a short clip of the marker
    (flight.avi), the thesis calibration (calib.yaml), two frames (*.png), and a folder of
    them (photos/)."""
    import cv2

    from cfvision.sim.camera.effects import Effects
    from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
    from cfvision.vision.calibration import CameraCalibration

    folder = tmp_path_factory.mktemp("readme")
    cam = CameraCalibration.thesis_default()
    cam.save(folder / "calib.yaml")
    fx = Effects(noise_sigma=2.0, blur_sigma_px=0.7)
    size = (cam.width, cam.height)
    video = cv2.VideoWriter(str(folder / "flight.avi"), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, size)
    truth: dict[str, float] = {}  # "path:frame" -> the marker's true distance, metres
    for k in range(3):
        distance = 0.9 + 0.2 * k
        R, t = marker_pose_facing(distance, yaw_deg=15.0 - 10.0 * k)
        frame, _ = render_marker_view(R, t, cam, effects=fx, seed=1 + k)
        video.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
        truth[f"flight.avi:{k}"] = distance
        if k < 2:
            cv2.imwrite(str(folder / f"frame{k}.png"), frame)
            truth[f"frame{k}.png:0"] = distance
            (folder / "photos").mkdir(exist_ok=True)
            cv2.imwrite(str(folder / "photos" / f"frame{k}.png"), frame)
            truth[f"photos/frame{k}.png:0"] = distance
    video.release()
    return ReadmeFiles(folder, truth)


# The marker the README's examples look for (its first paragraph: ARUCO_MIP_36h12 id 24).
MARKER_ID = 24


def _env() -> dict[str, str]:
    env = dict(os.environ)
    # The `cfvision` script of the interpreter running the tests comes first.
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("CFVISION_DEBUG", None)
    return env


RUN_COMMANDS = [
    (s, c)
    for s, c in SHELL
    if shlex.split(c)[0] == "cfvision"
    and not _is_synopsis(c)
    and ("--help" in c.split() or _subcommand(shlex.split(c)) in RUN)
]


@pytest.mark.parametrize(
    "command", [c for _, c in RUN_COMMANDS], ids=[f"{s.id} {c}" for s, c in RUN_COMMANDS]
)
def test_cheap_commands_run(command: str, readme_files: ReadmeFiles, tmp_path: Path) -> None:
    # Each command in its own copy of the folder, so one's output is not another's input.
    work = tmp_path / "work"
    shutil.copytree(readme_files.folder, work)
    # Through bash, as typed: globs such as *.png are expanded by the shell.
    proc = subprocess.run(
        ["bash", "-c", command], cwd=work, env=_env(), capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, f"`{command}` exited {proc.returncode}: {proc.stderr}"
    assert "Traceback" not in proc.stderr
    words = shlex.split(command)
    if "--json" in words:
        docs = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
        assert docs, f"`{command}` printed no JSON"
        if _subcommand(words) == "detect":
            _check_detections(command, docs, readme_files.truth, "--calib" in words)
    if "--help" in words:
        assert proc.stdout.startswith("usage: cfvision")
    if "--annotate" in words:
        out = work / words[words.index("--annotate") + 1]
        assert out.is_dir() and any(out.iterdir()), f"`{command}` wrote nothing to {out}"


def _check_detections(
    command: str, docs: list[dict[str, Any]], truth: dict[str, float], with_pose: bool
) -> None:
    """Every frame of the files made here shows the marker; with a calibration, at its true
    distance (the renderer's ground truth) within 2 %."""
    for doc in docs:
        key = f"{doc.get('path')}:{doc.get('frame', 0)}"
        if key not in truth:  # an input this test did not make (a built-in sample, say)
            continue
        ours = [d for d in doc.get("detections", []) if d.get("id") == MARKER_ID]
        assert ours, f"`{command}`: no marker {MARKER_ID} in {key}: {doc}"
        if with_pose:
            distance = ours[0]["pose"]["distance_m"]
            assert distance == pytest.approx(truth[key], rel=0.02), f"`{command}`: {key}"


@pytest.mark.parametrize("snippet", PYTHON, ids=[s.id for s in PYTHON])
def test_python_snippets_run(snippet: Snippet, readme_files: ReadmeFiles, tmp_path: Path) -> None:
    for f in readme_files.folder.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    proc = subprocess.run(
        [sys.executable, "-c", snippet.text], cwd=tmp_path, env=_env(), capture_output=True,
        text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, f"{snippet.id} failed:\n{proc.stderr}"


# --- inline Python ---------------------------------------------------------------------------
NAMES = inline_python_names(TEXT)


@pytest.mark.parametrize("span", NAMES)
def test_inline_python_names_exist(span: str) -> None:
    resolve(_dotted_prefix(span))


EVALUATED = [s for s in NAMES if s.startswith(EVALUATED_INLINE_PREFIXES)]


@pytest.mark.parametrize("span", EVALUATED)
def test_inline_python_examples_evaluate(span: str) -> None:
    ast.parse(span, mode="eval")
    module_name = _dotted_prefix(span).rsplit(".", 1)[0]
    module = importlib.import_module(module_name)
    missing = [
        n
        for n in PENDING_EXPORTS.get(module_name, ())
        if re.search(rf"\b{n}\b", span) and not hasattr(module, n)
    ]
    if missing:
        pytest.xfail(f"{module_name} does not export {missing} yet")
    namespace: dict[str, Any] = {"cfvision": cfvision}
    public = getattr(module, "__all__", [n for n in vars(module) if not n.startswith("_")])
    namespace.update({n: getattr(module, n) for n in public})
    eval(compile(span, "README.md", "eval"), namespace)
