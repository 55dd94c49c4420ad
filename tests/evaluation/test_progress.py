"""`cfvision eval`'s progress: events from the first second, an ETA from the
trials' durations, plain lines without control codes off a terminal, a bar fitted to the
terminal's width on one, nothing on stdout; and the runner's worker events."""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import pytest
from rich.console import Console

from cfvision.evaluation.progress import POOL, READY, STARTED, EvalProgress, format_duration
from cfvision.evaluation.runner import EvalOptions, run_trials
from cfvision.evaluation.trials import generate_trials

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@dataclass
class Result:
    index: int
    landed: bool = True


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _plain(total: int, clock: Clock, label: str = "trials") -> tuple[EvalProgress, io.StringIO]:
    stream = io.StringIO()
    return EvalProgress(total, label, stream=stream, clock=clock), stream


def test_format_duration() -> None:
    assert format_duration(4.4) == "4 s"
    assert format_duration(185) == "3 min 05 s"
    assert format_duration(3720) == "1 h 02 min"
    assert format_duration(-3) == "0 s"


def test_plain_output_says_what_happens_before_the_first_result() -> None:
    clock = Clock()
    progress, stream = _plain(20, clock)
    assert not progress.live  # a StringIO is not a terminal
    with progress:
        progress.event(POOL, 2)
        clock.t += 2.5
        progress.event(READY, 11)
        progress.event(STARTED, 0)
        progress.event(READY, 12)
        progress.event(STARTED, 1)
        before = stream.getvalue()
        for i in range(20):
            clock.t += 10.0
            if i + 2 < 20:
                progress.event(STARTED, i + 2)
            progress.result(Result(i, landed=i != 3))
    text = stream.getvalue()
    assert "starting 2 worker processes" in before
    assert "worker 1/2 ready after 2.5 s" in before and "worker 2/2 ready" in before
    assert "trial 0 started" in before and "trial 1 started" in before
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    # Occasional: the events above, a line per tenth of the trials, the last line.
    assert len(lines) <= 5 + 10 + 1
    assert "trial 5 started" not in text  # later starts add nothing
    assert lines[-1].startswith("trials: 20/20 done, landed 19, running 0")
    assert "eta" not in lines[-1]
    assert any(line.startswith("trials: 2/20 done") and "eta" in line for line in lines)


def test_eta_waits_for_a_trial_then_counts_down_and_settles() -> None:
    clock = Clock()
    progress, _ = _plain(4, clock)
    progress.event(POOL, 2)
    progress.event(STARTED, 0)
    progress.event(STARTED, 1)
    clock.t += 9.0
    assert progress.eta_s() is None and "1st trial" in progress.eta_text()
    clock.t += 1.0  # both trials take 10 s
    progress.result(Result(0))
    progress.event(STARTED, 2)
    # Trial 1 is due now, trial 2 has 10 s left, trial 3 is queued: 20 s of work, 2 workers.
    assert progress.eta_s() == pytest.approx(10.0)
    clock.t += 4.0
    assert progress.eta_s() == pytest.approx(8.0)  # (0 + 6 + 10) / 2: it counts down
    progress.result(Result(1))  # took 14 s: the mean is 12 s
    progress.event(STARTED, 3)
    # Trial 2 has 8 s left, trial 3 12 s: no less than the longest, whatever the sharing.
    assert progress.eta_s() == pytest.approx(12.0)
    clock.t += 6.0
    progress.result(Result(2))  # 10 s: the mean is 34/3 s, trial 3 has run 6 s of it
    assert progress.eta_s() == pytest.approx(34.0 / 3.0 - 6.0)
    clock.t += 4.0
    progress.result(Result(3))
    assert progress.eta_s() == 0.0 and progress.eta_text() == "done"


def test_unknown_event_is_refused() -> None:
    progress, _ = _plain(1, Clock())
    with pytest.raises(ValueError, match="kind"):
        progress.event("finished", 0)


@pytest.mark.parametrize("width", [40, 60, 100])
def test_terminal_bar_fits_the_width(width: int) -> None:
    stream = io.StringIO()
    console = Console(file=stream, force_terminal=True, width=width, color_system=None)
    clock = Clock()
    with EvalProgress(3, "sweep", console=console, clock=clock) as progress:
        assert progress.live
        progress.event("rate", 30.0)
        progress.event(POOL, 2)
        progress.event(READY, 1)
        progress.event(READY, 2)
        progress.event(STARTED, 0)
        progress.event(STARTED, 1)
        for i in range(3):
            clock.t += 20.0
            progress.result(Result(i))
    screen = ANSI.sub("", stream.getvalue())
    rows = [row for row in re.split(r"[\r\n]", screen) if row.strip()]
    assert rows and max(len(row) for row in rows) <= width
    assert any("3/3" in row for row in rows)
    assert any("all" in row or "2/2 ready" in row for row in rows)
    if width >= 60:
        assert any("sweep 30 Hz" in row and "done" in row for row in rows)


def test_nothing_reaches_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    with EvalProgress(1) as progress:
        progress.event(POOL, 1)
        progress.result(Result(0))
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "1/1 done" in captured.err


def test_worker_processes_report_ready_and_started(tmp_path: Path) -> None:
    """Two spawned workers: each says it is ready (its own pid) before its first trial
    starts, and each trial's start comes before its result."""
    config = tmp_path / "short.toml"  # the mission times out and lands: a short trial
    config.write_text("[flight]\nmission_timeout_s = 6.0\n", encoding="utf-8")
    options = EvalOptions(config=str(config), charge_processing=False, fixed_processing_s=0.003)
    log: list[tuple[str, float]] = []
    results = run_trials(
        generate_trials(2, 5), options, workers=2,
        on_result=lambda r: log.append(("result", r.index)),
        on_event=lambda kind, value: log.append((kind, value)),
    )  # fmt: skip
    assert [r.index for r in results] == [0, 1]
    assert log[0] == ("pool", 2)
    ready = [v for k, v in log if k == "ready"]
    assert len(ready) == 2 and len(set(ready)) == 2 and os.getpid() not in ready
    first_start = min(i for i, (k, _) in enumerate(log) if k == "started")
    assert first_start > min(i for i, (k, _) in enumerate(log) if k == "ready")
    for index in (0, 1):
        assert log.index(("started", index)) < log.index(("result", index))
