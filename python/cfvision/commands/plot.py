"""`cfvision plot` (not available yet)."""

from __future__ import annotations

import argparse
import sys

HELP = "plot (not available yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    del args
    print("cfvision plot: not available yet", file=sys.stderr)
    return 2
