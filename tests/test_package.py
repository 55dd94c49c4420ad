"""The package installs with its Rust core and CLI."""

import pytest

from cfvision import cli
from cfvision.core import load_backend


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
