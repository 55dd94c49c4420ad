"""The package installs with its Rust core and CLI."""

import ast
import inspect
from pathlib import Path

import pytest

import cfvision
from cfvision import cli
from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig


def test_both_backends_load() -> None:
    assert load_backend("rust").BACKEND == "rust"
    assert load_backend("python").BACKEND == "python"


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend"):
        load_backend("fortran")


def test_cli_lists_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert name in out


def test_backends_expose_the_same_names() -> None:
    rust = {n for n in dir(load_backend("rust")) if not n.startswith("_")}
    python = {n for n in dir(load_backend("python")) if not n.startswith("_")}
    from cfvision.core import twin

    assert set(twin.__all__) - {"__version__"} <= python
    missing_in_python = rust - python
    missing_in_rust = set(twin.__all__) - rust - {"__version__"}
    assert not missing_in_python, f"twin lacks {sorted(missing_in_python)}"
    assert not missing_in_rust, f"Rust core lacks {sorted(missing_in_rust)}"


def _stub_parameters(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    every = [*a.posonlyargs, *a.args, *([a.vararg] if a.vararg else []), *a.kwonlyargs]
    every += [a.kwarg] if a.kwarg else []
    return [p.arg for p in every if p.arg not in ("self", "cls")]


def test_the_stub_signatures_are_the_twins() -> None:
    """stubtest holds _cfcore.pyi to the Rust module (make lint, CI); this holds it to the
    twin: the same parameters in the same order. FrameCore's config is
    typed as the FrameCoreConfig dataclass itself, so the stub has no list of its fields."""
    from cfvision.core import twin

    stub = ast.parse(Path(cfvision.__file__).with_name("_cfcore.pyi").read_text("utf-8"))
    checked = 0
    for node in stub.body:
        if isinstance(node, ast.FunctionDef):
            assert list(inspect.signature(getattr(twin, node.name)).parameters) == (
                _stub_parameters(node)
            ), node.name
            checked += 1
        if not isinstance(node, ast.ClassDef):
            continue
        cls = getattr(twin, node.name)
        for item in node.body:
            if not isinstance(item, ast.FunctionDef):
                continue
            where = f"{node.name}.{item.name}"
            if any(isinstance(d, ast.Name) and d.id == "property" for d in item.decorator_list):
                continue  # the fuzz test compares the properties of both backends' objects
            method = "__init__" if item.name == "__new__" else item.name
            if method.startswith("__") and method != "__init__":
                continue
            params = [p for p in inspect.signature(getattr(cls, method)).parameters if p != "self"]
            assert params == _stub_parameters(item), where
            checked += 1
    assert checked > 20
    init = next(
        n for n in ast.walk(stub) if isinstance(n, ast.ClassDef) and n.name == "FrameCore"
    ).body
    new = next(f for f in init if isinstance(f, ast.FunctionDef) and f.name == "__new__")
    config = new.args.args[1]
    assert config.arg == "config" and ast.unparse(config.annotation) == FrameCoreConfig.__name__
