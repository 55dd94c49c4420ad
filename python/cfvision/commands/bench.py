"""`cfvision bench` (not available yet)."""

from __future__ import annotations

import argparse
import sys

HELP = "bench (not available yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    del args
    print("cfvision bench: not available yet", file=sys.stderr)
    return 2
