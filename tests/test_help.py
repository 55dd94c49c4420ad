"""`--help` of every subcommand shows every default, once."""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

import pytest

from cfvision import cli


def _subcommands(
    parser: argparse.ArgumentParser, prefix: str = "cfvision"
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every parser under `parser` (nested subcommands too), with its command line."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{prefix} {name}", sub
                yield from _subcommands(sub, f"{prefix} {name}")


def _shown_default(action: argparse.Action) -> bool:
    """Options whose default --help must show: a value other than None, not hidden, and not an
    on/off flag (those are off unless given)."""
    return (
        bool(action.option_strings)
        and action.default is not None
        and action.default is not argparse.SUPPRESS
        and action.help is not argparse.SUPPRESS
        and action.nargs != 0
    )


def _rendered(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The lines --help prints for one option, on one line."""
    formatter = parser._get_formatter()
    formatter.add_argument(action)
    return " ".join(formatter.format_help().split())


PARSER = cli.build_parser()
COMMANDS = dict(_subcommands(PARSER))


def test_every_subcommand_is_found() -> None:
    assert {c.split()[1] for c in COMMANDS} >= set(cli.SUBCOMMANDS)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_default_is_shown_once(command: str) -> None:
    parser = COMMANDS[command]
    assert isinstance(parser.formatter_class, type)
    assert issubclass(parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter)
    checked = 0
    for action in parser._actions:
        text = _rendered(parser, action)
        assert "(default: None)" not in text, f"{command} {action.option_strings}: {text}"
        if not _shown_default(action):
            continue
        name = f"{command} {'/'.join(action.option_strings)}"
        assert action.help, f"{name} has a default ({action.default!r}) but no help to show it"
        assert f"(default: {action.default})" in text, f"{name}: {text}"
        # One default per option: no hand-written "(default 20)" next to the formatter's.
        assert len(re.findall(r"\(default\b", text)) == 1, f"{name}: {text}"
        checked += 1
    if command in ("cfvision eval", "cfvision sim"):
        assert checked >= 3  # --trials/--seed/--backend..., --port/--host/--seed...


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_prints_and_exits_zero(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*command.split()[1:], "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: " + command)
    for action in COMMANDS[command]._actions:
        if _shown_default(action):
            assert f"(default: {action.default})" in " ".join(out.split())
