"""The Rerun view options shared by `cfvision fly`, `detect` and `view`: checked before
anything starts, in one line each (no Rerun installed, an .rrd that cannot be written)."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from cfvision.commands.errors import InputError

OPEN_HINT = "open it with `rerun {uri}` (the viewer of the rerun-sdk package)"


def add_view_arguments(parser: argparse.ArgumentParser, *, live: str, save: str) -> None:
    """`--view` (serve live) and `--view-save FILE.rrd`, named by `live` and `save`."""
    parser.add_argument(
        live,
        action="store_true",
        help="serve a live Rerun view (camera, detection, poses, time series) for a viewer"
        " to connect to: `rerun URI` with the URI printed on stderr (needs cfvision[view])",
    )
    parser.add_argument(
        save,
        type=Path,
        metavar="FILE.rrd",
        help="write the same Rerun view to a file (open it with `rerun FILE.rrd`)",
    )


def view_args(live: bool, save: Path | None, live_flag: str, save_flag: str) -> None:
    """Refuses a view that cannot be had: Rerun missing, or a file that cannot be made."""
    from cfvision.view.recording import ViewUnavailableError, require_rerun

    if not live and save is None:
        return
    try:
        require_rerun(live_flag if live else save_flag)
    except ViewUnavailableError as exc:
        raise InputError(str(exc)) from None
    if save is not None:
        if save.suffix.lower() != ".rrd":
            raise InputError(f"{save_flag} {save}: expected a .rrd file name")
        if save.is_dir():
            raise InputError(f"{save_flag} {save}: is a directory")
        if not save.parent.is_dir():
            raise InputError(f"{save_flag} {save}: no folder {save.parent}")


def serve_until_interrupted(uri: str, prog: str) -> None:
    """Keeps a served view up until Ctrl-C: a viewer may connect at any time meanwhile."""
    print(f"{prog}: view served; {OPEN_HINT.format(uri=uri)}; Ctrl-C to stop", file=sys.stderr)
    threading.Event().wait()
