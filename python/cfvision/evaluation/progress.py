"""A progress bar on stderr: redrawn in place on a terminal, a line per tenth otherwise (so a
log file or CI output is not flooded with carriage returns)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30


class ProgressBar:
    def __init__(self, total: int, label: str = "trials", stream: TextIO | None = None) -> None:
        if total < 0:
            raise ValueError(f"total: must be >= 0, got {total}")
        self.total = total
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.landed = 0
        self._t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_tenth = -1

    def update(self, landed: bool, note: str = "") -> None:
        self.done += 1
        self.landed += bool(landed)
        tenth = (10 * self.done) // max(self.total, 1)
        if self._tty or tenth != self._last_tenth or self.done == self.total:
            self._last_tenth = tenth
            self._draw(note)

    def _draw(self, note: str) -> None:
        frac = self.done / self.total if self.total else 1.0
        filled = round(BAR_WIDTH * frac)
        elapsed = time.monotonic() - self._t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        text = (
            f"{self.label} [{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {self.done}/{self.total}"
            f" landed {self.landed}  {elapsed:5.0f} s, eta {eta:4.0f} s"
        )
        if note:
            text += f"  {note}"
        if self._tty:
            self.stream.write("\r" + text[:160].ljust(160))
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
