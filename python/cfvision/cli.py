"""The `cfvision` command: one subcommand per module in `cfvision.commands`."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from cfvision.commands.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    InputError,
    debug_requested,
    one_line,
)

# Each module defines `HELP: str`, `add_arguments(parser)` and `run(args) -> int`.
SUBCOMMANDS = (
    "fly", "sim", "detect", "marker", "calibrate", "map", "bench", "eval", "plot", "view"
)  # fmt: skip


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every default in --help, but not "(default: None)" (such an option's help says what
    leaving it out does) nor "(default: False)" on an on/off flag."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line on stderr, exit 2, and whose help
    shows every default (subparsers too: they are made with parser_class=OneLineParser)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="cfvision",
        description="Vision-based autonomous flight and landing for the Crazyflie.",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an unexpected error (also: CFVISION_DEBUG=1)",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"cfvision.commands.{name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args._argv = argv  # the command line as given, for what a command records of its run
    prog = f"cfvision {args.command}"
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (`cfvision detect ... | head`): stop quietly, as Unix tools do.
        # Point stdout at /dev/null so the interpreter's final flush cannot fail again.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except InputError as exc:
        if debug_requested(argv):
            traceback.print_exc()
        print(f"{prog}: {one_line(str(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # the last line of defence: one line, the traceback on request
        if debug_requested(argv):
            traceback.print_exc()
        print(
            f"{prog}: unexpected error: {type(exc).__name__}: {one_line(str(exc))}"
            " (run with --debug or CFVISION_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
