"""`cfvision plot`: the log of a real (lockstep-simulated) flight becomes a PNG report."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cfvision import cli
from cfvision.flightlog.plot import (
    FlightLogError,
    load_flight_log,
    loop_rate_hz,
    plot_flight,
    render_report,
    state_spans,
)
from cfvision.flightlog.writer import COLUMNS
from tests.helpers.lockstep_flights import thesis_flight


def main(argv: list[str]) -> int:
    """`cfvision plot ...` in this process, through the command line's error handling."""
    return cli.main(argv)


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FPS = 30.0  # the simulated camera's frame rate: one tick per frame


def test_report_of_a_lockstep_flight() -> None:
    """The report of a real flight: the thesis scenario flown in lockstep, logged by the
    mission's own FlightLogWriter, with the simulator's ground truth in its summary."""
    flight = thesis_flight()
    assert flight.log_dir is not None and flight.landing is not None
    log = load_flight_log(flight.log_dir)
    assert len(log) == flight.result.log_rows
    assert set(log.data) | set(log.text) <= set(COLUMNS)
    # the landing spot in the marker frame: the target (stand-off, 0) plus the true error
    assert log.standoff_m == pytest.approx(0.15)
    assert log.landing_xy_m() == pytest.approx(
        (0.15 + flight.landing.dx_m, flight.landing.dy_m), abs=1e-9
    )
    states = [s for s, _, _ in state_spans(log)]
    assert states[0] in ("preflight", "takeoff")
    assert states[-1] in ("land", "done")
    for expected in ("takeoff", "search", "align", "lock", "approach", "land"):
        assert expected in states
    _, rate = loop_rate_hz(log)
    assert np.nanmedian(rate) == pytest.approx(FPS, rel=0.02)
    fig = render_report(log)
    titles = " | ".join(ax.get_title() for ax in fig.axes)
    for panel in ("top-down trajectory", "yaw", "lateral and forward", "PID yaw",
                  "PID lateral", "PID forward", "normalised innovation", "loop rate",
                  "battery", "state timeline"):  # fmt: skip
        assert panel in titles, panel
    traj = next(ax for ax in fig.axes if ax.get_title().startswith("top-down"))
    labels = [line.get_label() for line in traj.get_lines()]
    assert "landed (truth)" in labels and "target spot" in labels
    # the filtered trajectory (vision, up to the blind final stretch) ends near the landing
    filtered = next(line for line in traj.get_lines() if line.get_label() == "filtered")
    xs, ys = np.asarray(filtered.get_xdata()), np.asarray(filtered.get_ydata())
    seen = np.isfinite(xs) & np.isfinite(ys)
    x_end, y_end = xs[seen][-1], ys[seen][-1]
    lx, ly = log.landing_xy_m() or (math.nan, math.nan)
    assert math.hypot(x_end - lx, y_end - ly) < 0.15


def test_plot_command_writes_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    flight = thesis_flight()
    assert flight.log_dir is not None
    # a crashed mission may leave no summary: the CSV alone must do
    shutil.copy(flight.log_dir / "flight.csv", tmp_path / "flight.csv")
    assert main(["plot", str(tmp_path)]) == 0
    out = Path(capsys.readouterr().out.strip())
    assert out == tmp_path / "report.png"
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 50_000
    other = plot_flight(tmp_path, tmp_path / "other.png")
    assert other.read_bytes()[:8] == PNG_MAGIC


def test_not_a_flight_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path)]) == 2
    assert "no flight.csv" in capsys.readouterr().err
    (tmp_path / "flight.csv").write_text("a,b\n1,2\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="not a flight log"):
        load_flight_log(tmp_path)
    (tmp_path / "flight.csv").write_text(",".join(COLUMNS) + "\n", encoding="utf-8")
    with pytest.raises(FlightLogError, match="no rows"):
        render_report(load_flight_log(tmp_path))
