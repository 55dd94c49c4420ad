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
