"""How a `cfvision` command fails: one line on stderr, a documented exit code, no traceback.

A command raises `InputError` for anything the user can mend (an argument, a file, a key); the
top level (`cfvision.cli.main`) prints `cfvision COMMAND: message` and exits with
`EXIT_USAGE`. Any other exception is a bug or an environment fault: it is reported in one line
too, with its type, and `--debug` (or `CFVISION_DEBUG=1`) shows the traceback for a report.
"""

from __future__ import annotations

import os

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

DEBUG_ENV = "CFVISION_DEBUG"


class InputError(Exception):
    """Bad input from the user: an argument, a file or a key. The message names it."""


def debug_requested(argv: list[str]) -> bool:
    """Whether the traceback of an unexpected error should be shown."""
    flag = os.environ.get(DEBUG_ENV, "").strip().lower()
    return "--debug" in argv or flag not in ("", "0", "false", "no")


def one_line(text: str) -> str:
    """Folds a message onto one line (OpenCV and cflib messages span several)."""
    return " ".join(str(text).split())
