"""The flight report is legible: legends never cover a plot, no two pieces
of text overlap, nothing is cut off at the figure's edge, and the state timeline names a state
inside its bar only where the name fits. Checked on the drawn figure of a real (lockstep)
flight's log and on a log with many close events."""

from __future__ import annotations

import csv
import itertools
import shutil
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from cfvision.flightlog.plot import load_flight_log, render_report
from tests.helpers.lockstep_flights import thesis_flight


def _drawn(fig: Figure) -> None:
    fig.canvas.draw()


def _groups(fig: Figure) -> list[list[Axes]]:
    """Axes that share one place on the figure (a plot and its twin) form a group."""
    groups: list[list[Axes]] = []
    for ax in fig.axes:
        pos = ax.get_position().bounds
        for g in groups:
            if g[0].get_position().bounds == pos:
                g.append(ax)
                break
        else:
            groups.append([ax])
    return groups


def _texts(ax: Axes) -> list[Text]:
    out: list[Text] = [ax.title]
    # What the axes draw: a twin hides its x axis; tick labels of ticks inside the limits.
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    if ax.xaxis.get_visible():
        out.append(ax.xaxis.label)
        out += [t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1]
    if ax.yaxis.get_visible():
        out.append(ax.yaxis.label)
        out += [t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1]
    legend = ax.get_legend()
    if legend is not None:
        out += list(legend.get_texts())
    out += list(ax.texts)
    return [t for t in out if t.get_visible() and t.get_text().strip()]


def _box(artist: Text) -> Bbox:
    return artist.get_window_extent()


def _overlap(a: Bbox, b: Bbox, slack: float = 0.5) -> bool:
    return min(a.x1, b.x1) - max(a.x0, b.x0) > slack and min(a.y1, b.y1) - max(a.y0, b.y0) > slack


def _check(fig: Figure) -> None:
    _drawn(fig)
    figbox = fig.bbox
    plots = [ax.get_window_extent() for ax in fig.axes if ax.axison]
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        lbox = legend.get_window_extent()
        for plot in plots:
            assert not _overlap(lbox, plot), f"the legend of {ax.get_title()!r} covers a plot"
        assert not _overlap(lbox, _box(ax.title)), f"{ax.get_title()!r}: legend under title"
    # Every piece of text inside the figure, and no two of different plots (or two legend
    # entries, two tick labels...) on top of each other.
    tagged: list[tuple[int, Text]] = []
    for g, group in enumerate(_groups(fig)):
        for ax in group:
            tagged += [(g, t) for t in _texts(ax)]
    boxes = [(g, t, _box(t)) for g, t in tagged]
    for _, text, box in boxes:
        assert figbox.x0 - 0.5 <= box.x0 and box.x1 <= figbox.x1 + 0.5, text.get_text()
        assert figbox.y0 - 0.5 <= box.y0 and box.y1 <= figbox.y1 + 0.5, text.get_text()
    for (g1, t1, b1), (g2, t2, b2) in itertools.combinations(boxes, 2):
        assert not _overlap(b1, b2), (
            f"{t1.get_text()!r} (plot {g1}) overlaps {t2.get_text()!r} (plot {g2})"
        )
    # The headline too.
    suptitle = fig.get_suptitle()
    assert suptitle
    timeline = next(ax for ax in fig.axes if ax.get_title().startswith("state timeline"))
    # A state name shown inside its bar fits in it.
    for text in timeline.texts:
        if text.get_visible() and text.get_text() in timeline_states(timeline):
            bar = _bar_under(timeline, text)
            assert bar is not None and _box(text).x0 >= bar.x0 and _box(text).x1 <= bar.x1


def timeline_states(ax: Axes) -> set[str]:
    legend = ax.get_legend()
    assert legend is not None
    return {t.get_text() for t in legend.get_texts()}


def _bar_under(ax: Axes, text: Text) -> Bbox | None:
    cx = (_box(text).x0 + _box(text).x1) / 2.0
    for patch in ax.patches:
        box = patch.get_window_extent()
        if box.x0 <= cx <= box.x1:
            return box
    return None


def test_report_of_a_flight_is_legible() -> None:
    flight = thesis_flight()
    assert flight.log_dir is not None
    fig = render_report(load_flight_log(flight.log_dir))
    _check(fig)
    timeline = next(ax for ax in fig.axes if ax.get_title().startswith("state timeline"))
    states = timeline_states(timeline)
    assert {"takeoff", "align", "approach", "land"} <= states
    shown = {t.get_text() for t in timeline.texts if t.get_visible()}
    assert "approach" in shown  # the long state is named in its bar
    # the events: numbered on the timeline, listed under it
    numbers = [t for t in timeline.texts if t.get_text().isdigit()]
    listing = " ".join(
        t.get_text() for t in timeline.texts if "\n" in t.get_text() or " s " in t.get_text()
    )
    assert len(numbers) >= 5
    assert "search->align" in listing


def test_crowded_events_and_short_states_stay_legible(tmp_path: Path) -> None:
    """Short states and events close together (the marker lost and found a few times in two
    seconds): the names that do not fit are left to the legend, the event numbers stack
    without touching, the longer list still fits."""
    flight = thesis_flight()
    assert flight.log_dir is not None
    with open(flight.log_dir / "flight.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    # hold and research in turn every 8 ticks (0.27 s at 30 fps), each change an event
    for i in range(300, 364):
        state = "hold" if (i - 300) // 8 % 2 == 0 else "research"
        rows[i]["state"] = state
        rows[i]["event"] = f"->{state}: marker lost for a moment" if (i - 300) % 8 == 0 else ""
    with open(tmp_path / "flight.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    shutil.copy(flight.log_dir / "summary.json", tmp_path / "summary.json")
    fig = render_report(load_flight_log(tmp_path))
    _check(fig)
    timeline = next(ax for ax in fig.axes if ax.get_title().startswith("state timeline"))
    assert {"hold", "research"} <= timeline_states(timeline)
    hidden = {t.get_text() for t in timeline.texts if not t.get_visible()}
    assert {"hold", "research"} <= hidden  # 0.27 s bars are too narrow for their names
    numbers = [t for t in timeline.texts if t.get_text().isdigit()]
    assert len(numbers) >= 14
    levels = {round(t.get_position()[1], 6) for t in numbers}
    assert len(levels) >= 2  # close numbers were stacked
