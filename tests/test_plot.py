"""`cfvision plot`: a flight log written by the real FlightLogWriter becomes a PNG report."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from cfvision.commands import plot as plot_command
from cfvision.flightlog.plot import (
    FlightLogError,
    load_flight_log,
    loop_rate_hz,
    plot_flight,
    render_report,
    state_spans,
)
from cfvision.flightlog.writer import COLUMNS, FlightLogWriter, write_summary


def main(argv: list[str]) -> int:
    """The plot subcommand alone (the whole CLI imports every subcommand)."""
    parser = argparse.ArgumentParser()
    plot_command.add_arguments(parser)
    return plot_command.run(parser.parse_args(argv[1:]))


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FPS = 30.0
STATES = (("takeoff", 2.5), ("search", 1.0), ("align", 3.0), ("lock", 1.0), ("approach", 6.0),
          ("land", 2.0))  # fmt: skip


def write_flight(log_dir: Path, with_summary: bool = True) -> int:
    """A short flight through the writer: ticks at the frame rate, states in order, the
    estimate converging, a few ticks without a detection."""
    rng = np.random.default_rng(5)
    w = FlightLogWriter(log_dir)
    t, tick, yaw, lat, fwd = 0.0, 0, math.radians(25.0), 0.3, 1.2
    for state, duration in STATES:
        t_end = t + duration
        first = True
        while t < t_end:
            servo = state in ("align", "lock", "approach")
            seen = servo and tick % 17 != 0
            if servo:
                yaw, lat = 0.9 * yaw, 0.93 * lat
            if state == "approach":
                fwd = max(0.15, fwd - 0.15 / FPS)
            row: dict[str, object] = {
                "tick": tick, "t_s": t, "state": state, "event": f"->{state}" if first else "",
                "frame_seq": tick, "t_capture_s": t - 0.1, "t_arrival_s": t - 0.002,
                "t_send_s": t, "video_latency_ms": 100.0, "loop_latency_ms": 2.0,
                "processing_ms": 1.5, "battery_v": 4.0 - 0.005 * t, "odo_z_m": 0.3,
                "cmd_z_m": 0.3, "yaw_deg": 5.0,
            }  # fmt: skip
            if servo:
                if seen:
                    row.update(detected=True, meas_yaw_rad=yaw + 0.01 * rng.standard_normal(),
                               meas_lateral_m=lat, meas_forward_m=fwd, meas_up_m=0.0)  # fmt: skip
                row.update(
                    est_yaw_rad=yaw, est_lateral_m=lat, est_forward_m=fwd, est_up_m=0.0,
                    nis=float(rng.chisquare(4)), accepted=seen, lost=False,
                    pid_yaw_p=-yaw, pid_yaw_i=0.0, pid_yaw_d=0.0, pid_lateral_p=-lat,
                    pid_lateral_i=0.0, pid_lateral_d=0.0, pid_forward_p=0.15 - fwd,
                    pid_forward_i=0.0, pid_forward_d=0.0,
                    forward_enabled=state == "approach", cmd_vx_body_mps=0.05,
                    cmd_vy_body_mps=-0.02, cmd_yaw_rate_deg_s=-math.degrees(yaw),
                )  # fmt: skip
            assert set(row) <= set(COLUMNS)
            w.write(row)
            t += 1.0 / FPS
            tick += 1
            first = False
    w.close()
    if with_summary:
        landing = {"x_m": 0.01, "y_m": -0.005, "error_m": 0.0112}
        write_summary(log_dir, {"outcome": "landed", "reason": "ok", "landing": landing})
    return tick


def test_report_has_every_panel(tmp_path: Path) -> None:
    n = write_flight(tmp_path)
    log = load_flight_log(tmp_path)
    assert len(log) == n
    assert log.landing_xy_m() == pytest.approx((0.16, -0.005))
    assert [s for s, _, _ in state_spans(log)] == [s for s, _ in STATES]
    _, rate = loop_rate_hz(log)
    assert np.nanmedian(rate) == pytest.approx(FPS, rel=0.01)
    fig = render_report(log)
    titles = " | ".join(ax.get_title() for ax in fig.axes)
    for panel in ("top-down trajectory", "yaw", "lateral and forward", "PID yaw",
                  "PID lateral", "PID forward", "normalised innovation", "loop rate",
                  "battery", "state timeline"):  # fmt: skip
        assert panel in titles, panel
    # the trajectory ends at the stand-off and shows the landing spot
    traj = next(ax for ax in fig.axes if ax.get_title().startswith("top-down"))
    labels = [line.get_label() for line in traj.get_lines()]
    assert "landed (truth)" in labels and "target spot" in labels


def test_plot_command_writes_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_flight(tmp_path, with_summary=False)  # a crashed mission may leave no summary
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
