"""Progress of an evaluation on stderr, from its first second.

An evaluation is silent for a while before its first trial ends: the worker processes are
spawned (each imports numpy, OpenCV and the simulator), then every trial is a whole simulated
flight (tens of seconds of wall time). So the display follows events, not only results: the
pool starting, each worker ready, each trial started and finished. The runner reports them
(`evaluation.runner.run_trials`'s `on_event` and `on_result`).

On a terminal it is a rich progress bar redrawn in place and fitted to the terminal's width;
anywhere else (a pipe, a log file, CI) a plain line now and then, with no control codes.
stdout is never written (`--json` prints there).

The ETA: every finished trial gives a duration; the remaining work is the queued trials at
the mean duration plus what the running ones have left of it, shared by the workers. It is
shown once one trial has finished and settles as more do.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any, TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    SpinnerColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Column
from rich.text import Text

if TYPE_CHECKING:
    from cfvision.evaluation.stats import TrialResult

# Event kinds the runner reports (with their value).
POOL = "pool"  # a process pool is starting: value = number of workers
READY = "ready"  # a worker process has imported everything: value = its pid
STARTED = "started"  # a trial started: value = its index
POINT = "point"  # a sweep moves on to its next point: value = the point's index

# Below this terminal width the bar shows only the count and the ETA (rich would otherwise
# squeeze the count out).
WIDE_COLUMNS = 80
# Plain (non-terminal) output: a line per this fraction of the trials finished.
PLAIN_STEP = 0.1


def format_duration(seconds: float) -> str:
    """42 s, 3 min 05 s, 1 h 02 min."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class _EtaColumn(ProgressColumn):
    """Reads the ETA from the owner at each redraw, so it counts down between events."""

    def __init__(self, owner: EvalProgress) -> None:
        super().__init__(table_column=Column(no_wrap=True))
        self._owner = owner

    def render(self, task: Task) -> Text:
        return Text(self._owner.eta_text(), style="progress.remaining")


class EvalProgress:
    """The progress of `total` trials. Use as a context manager; feed it `event(kind, value)`
    and `result(trial_result)` (any object with `.landed`)."""

    def __init__(
        self,
        total: int,
        label: str = "trials",
        stream: TextIO | None = None,
        *,
        point_labels: Sequence[str] = (),
        clock: Callable[[], float] = time.monotonic,
        console: Console | None = None,
    ) -> None:
        if total < 0:
            raise ValueError(f"total: must be >= 0, got {total}")
        self.total = total
        self.label = label
        self._clock = clock
        self._console = console if console is not None else Console(file=stream, stderr=True)
        # A dumb terminal cannot redraw in place: it gets the plain lines too.
        self.live = self._console.is_terminal and not self._console.is_dumb_terminal
        self._lock = threading.RLock()  # eta_text is read under it too
        self._t0 = clock()
        self.done = 0
        self.landed = 0
        self.workers = 1
        self.ready = 0
        self.point_labels = tuple(point_labels)  # a sweep's points, as its events name them
        self._point: str | None = None
        self._running: dict[int, float] = {}  # trial index -> start time
        self._durations: list[float] = []
        self._next_plain = PLAIN_STEP
        self._progress: Progress | None = None
        self._task: Any = None

    # --- lifecycle ------------------------------------------------------------------------
    def __enter__(self) -> EvalProgress:
        if self.live:

            def text(template: str) -> TextColumn:
                return TextColumn(template, table_column=Column(no_wrap=True))

            columns: list[str | ProgressColumn] = [
                text("{task.description}"), BarColumn(bar_width=None), MofNCompleteColumn(),
            ]  # fmt: skip
            if self._console.width >= WIDE_COLUMNS:
                columns = [
                    SpinnerColumn(), *columns, text("landed {task.fields[landed]}"),
                    text("{task.fields[status]}"), TimeElapsedColumn(),
                ]  # fmt: skip
            self._progress = Progress(
                *columns,
                _EtaColumn(self),
                console=self._console,
                expand=True,
                refresh_per_second=4,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.label, total=self.total, landed=0, status="")
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._progress is not None:
            self._refresh()
            self._progress.stop()
            self._progress = None
        elif self.total and self.done >= self.total:
            self._plain(self._summary_line())

    # --- inputs ---------------------------------------------------------------------------
    def event(self, kind: str, value: float) -> None:
        with self._lock:
            if kind == POOL:
                self.workers, self.ready = max(1, int(value)), 0
                text = (
                    f"{self.label}: starting {self.workers} worker processes"
                    " (imports, then the renderer's lens tables: seconds)"
                )
            elif kind == READY:
                self.ready += 1
                text = (
                    f"{self.label}: worker {self.ready}/{self.workers} ready"
                    f" after {self._elapsed():.1f} s"
                )
            elif kind == STARTED:
                self._running[int(value)] = self._clock()
                text = f"{self.label}: trial {int(value)} started"
            elif kind == POINT:
                i = int(value)
                self._point = self.point_labels[i] if i < len(self.point_labels) else f"#{i}"
                n = max(len(self.point_labels), i + 1)
                text = f"{self.label}: point {i + 1}/{n}: {self._point}"
            else:
                raise ValueError(f"kind: unknown progress event {kind!r}")
            # Every event until the first trial ends says the evaluation is under way; after
            # that the finished trials do, and later starts would only add lines.
            say = self.done == 0 or kind in (POOL, POINT)
            # The bar shows the rest; above it stay the milestones.
            milestone = kind in (POOL, POINT) or (kind == READY and self.ready == self.workers)
        if self.live:
            self._refresh()
        if say and (milestone or not self.live):
            self._plain(text)

    def result(self, trial: TrialResult) -> None:
        now = self._clock()
        with self._lock:
            self.done += 1
            self.landed += bool(trial.landed)
            t_start = self._running.pop(int(getattr(trial, "index", -1)), None)
            if t_start is not None:
                self._durations.append(now - t_start)
            due = self.total and self.done / self.total >= self._next_plain - 1e-9
            if due:
                while self._next_plain <= self.done / self.total + 1e-9:
                    self._next_plain += PLAIN_STEP
        if self.live:
            self._refresh()
        elif due and self.done < self.total:
            self._plain(self._summary_line())

    # --- derived --------------------------------------------------------------------------
    def _elapsed(self) -> float:
        return self._clock() - self._t0

    def eta_s(self) -> float | None:
        """Seconds to the last trial's end; None before any trial has finished."""
        with self._lock:
            if not self._durations:
                return None
            if self.done >= self.total:
                return 0.0
            mean = sum(self._durations) / len(self._durations)
            now = self._clock()
            left = [max(mean - (now - t), 0.0) for t in self._running.values()]
            queued = max(self.total - self.done - len(left), 0)
            share = (sum(left) + queued * mean) / max(self.workers, 1)
            return max(share, max(left, default=0.0))

    def eta_text(self) -> str:
        eta = self.eta_s()
        if eta is None:
            return "eta: after 1st trial"
        if self.done >= self.total:
            return "done"
        return f"eta {format_duration(eta)}"

    def _status(self) -> str:
        if self.ready < self.workers and self.done == 0 and not self._running:
            return f"workers {self.ready}/{self.workers} ready"
        return f"running {len(self._running)}"

    def _description(self) -> str:
        return self.label if self._point is None else f"{self.label} {self._point}"

    def _summary_line(self) -> str:
        with self._lock:
            return (
                f"{self.label}: {self.done}/{self.total} done, landed {self.landed}, "
                f"running {len(self._running)}, {format_duration(self._elapsed())} elapsed"
            ) + ("" if self.done >= self.total else f", {self.eta_text()}")

    # --- output ---------------------------------------------------------------------------
    def _refresh(self) -> None:
        if self._progress is None:
            return
        with self._lock:
            status, description = self._status(), self._description()
        self._progress.update(
            self._task, completed=self.done, landed=self.landed, status=status,
            description=description,
        )  # fmt: skip

    def _plain(self, text: str) -> None:
        # Through rich: above the bar on a terminal (wrapped to its width), as it is elsewhere.
        self._console.print(text, markup=False, highlight=False, soft_wrap=not self.live)
