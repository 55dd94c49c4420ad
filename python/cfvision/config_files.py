"""Reading the small text files a user names: mission configs, scenarios, calibrations.

One reader for all of them, so each file is refused the same way for the same fault, with a
message that starts with the file's path and says what is wrong:

- missing, a folder, unreadable, or not a regular file (a FIFO would block the open and the
  read forever, /dev/zero would read until memory runs out): checked with `stat` before
  opening, and opened with O_NONBLOCK in case the path is swapped for a FIFO in between;
- larger than `MAX_FILE_BYTES` (1 MiB; these files are a few kB, a larger one is a mistake);
- not UTF-8 text (a UTF-8 byte-order mark is accepted, as editors on Windows write one);
- not valid TOML, or nested so deeply that the parser runs out of stack (tomllib recurses
  per level, so a file of 3000 `[` is a RecursionError rather than a TOMLDecodeError).

`FileInputError` is a ValueError, so callers that already turn ValueError into one line
(the `cfvision` commands) need nothing new.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

MAX_FILE_BYTES = 1 << 20


class FileInputError(ValueError):
    """A named file cannot be used; the message starts with its path and says why."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_bytes(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The whole content of the regular file at `path`, at most `max_bytes` long."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileInputError(f"{p}: no such file") from None
    except NotADirectoryError:
        raise FileInputError(f"{p}: no such file (a parent is not a directory)") from None
    except OSError as exc:
        raise FileInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileInputError(f"{p}: is {_kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise FileInputError(f"{p}: too large ({st.st_size} bytes; at most {max_bytes})")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(p, flags)
    except OSError as exc:
        raise FileInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        # The path may have been replaced since the stat: judge what was opened.
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise FileInputError(f"{p}: is {_kind(mode)}, not a regular file")
        chunks: list[bytes] = []
        size = 0
        while size <= max_bytes:
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise FileInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size > max_bytes:  # it grew after the stat
        raise FileInputError(f"{p}: too large (more than {max_bytes} bytes)")
    return b"".join(chunks)


def read_text(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> str:
    """The file at `path` as UTF-8 text (see `read_bytes` for what is refused)."""
    data = read_bytes(path, max_bytes)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileInputError(
            f"{Path(path)}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x})"
        ) from None


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """TOML text as a dict; `source` (a path, or a description) starts any error message."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FileInputError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise FileInputError(f"{source}: not valid TOML: nested too deeply") from None


def load_toml(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> dict[str, Any]:
    """The TOML file at `path` as a dict."""
    return parse_toml(read_text(path, max_bytes), str(Path(path)))
