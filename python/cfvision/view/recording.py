"""Where a view goes: a Rerun Relay served from this process (a viewer connects with
`rerun URI`), an .rrd file, or both.

Rerun (PyPI `rerun-sdk`, the `view` extra) is imported only here and in the modules that log;
without it `require_rerun` says how to install it, in one line.
"""

from __future__ import annotations

import contextlib
import importlib.util
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import rerun as rr

APPLICATION_ID = "cfvision"
# Rerun's own default port (the viewer and `rr.serve_relay` use it); another is taken when busy.
DEFAULT_PORT = 9876
HOST = "127.0.0.1"
# Buffered for viewers that connect late: a whole flight's frames fit.
RELAY_MEMORY_LIMIT = "2GiB"
FLUSH_TIMEOUT_S = 10.0


class ViewUnavailableError(RuntimeError):
    """Rerun is not installed; the message says how to get it."""


def require_rerun(option: str) -> None:
    """Raises ViewUnavailableError (naming `option`) unless rerun-sdk can be imported."""
    if importlib.util.find_spec("rerun") is None:
        raise ViewUnavailableError(
            f"{option}: needs Rerun, which is not installed: install cfvision[view]"
            " (pip install 'cfvision[view]', or pip install rerun-sdk)"
        )


def _free_port(preferred: int) -> int:
    """`preferred` if nothing listens there, else a port the OS picks."""
    for port in (preferred, 0):
        with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
            try:
                s.bind((HOST, port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise OSError("no free port for the Rerun Relay")


@dataclass
class ViewRecording:
    """An open recording and where it goes (`uri` when served, `path` when saved)."""

    stream: rr.RecordingStream
    uri: str | None
    path: Path | None

    def close(self, timeout_s: float = FLUSH_TIMEOUT_S) -> None:
        """Everything logged reaches its sinks (the file gets its footer); never raises."""
        with contextlib.suppress(Exception):
            self.stream.flush(timeout_sec=timeout_s)
        with contextlib.suppress(Exception):
            self.stream.disconnect()


def open_recording(
    name: str, *, serve: bool, save: Path | None, port: int = DEFAULT_PORT
) -> ViewRecording:
    """A new recording served on a Relay (`serve`) and/or written to `save` (.rrd)."""
    require_rerun("--view")
    import rerun as rr

    stream = rr.RecordingStream(APPLICATION_ID, recording_id=None)
    stream.send_recording_name(name)
    sinks: list[rr.RelayServerSink | rr.FileSink] = []
    uri = None
    if serve:
        relay = rr.RelayServerSink(HOST, _free_port(port), server_memory_limit=RELAY_MEMORY_LIMIT)
        uri = relay.uri
        sinks.append(relay)
    if save is not None:
        sinks.append(rr.FileSink(str(save)))
    if not sinks:
        raise ValueError("a view needs somewhere to go: serve it, save it, or both")
    stream.set_sinks(*sinks)
    return ViewRecording(stream, uri, save)
