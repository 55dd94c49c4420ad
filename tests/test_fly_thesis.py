"""The thesis scenario (1.5 m from the marker at 30 deg, hover 0.3 m) flown by `cfvision fly`
through cflib over UDP to the simulator, in real time, with each backend (the Python one also
rides out a 3 s occlusion of the marker).

The landing error comes from the simulator's ground truth. One flight per backend carries all
of its assertions (landing, loop rate, frames, log, the --json object) to keep the suite short.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path
from typing import Any

import pytest

from cfvision.cli import main
from cfvision.mission.config import load_config
from cfvision.mission.flight import FlightOptions, SimRig, fly
from cfvision.sim.faults import Fault

pytestmark = [pytest.mark.sim, pytest.mark.slow]

TOLERANCE_M = 0.05  # issue 4 item 8
JSON_KEYS = {
    "outcome", "reason", "uri", "backend", "sim", "duration_s", "loop", "frames", "landing",
    "log_dir", "ending", "took_off", "landed", "signals", "log",
}  # fmt: skip
LOOP_KEYS = {"rate_hz_mean", "rate_hz_p5", "latency_ms_p50", "latency_ms_p99", "video_latency_ms"}
FRAME_KEYS = {"received", "processed", "detected", "dropped", "repeated"}
LANDING_KEYS = {"x_m", "y_m", "error_m", "yaw_error_deg"}
# A bound on each flight (a nominal one lands in about 27 s), so a starved machine fails fast.
MISSION_TIMEOUT_S = 90.0
# At least this share of the frames the camera delivered went through the loop.
KEEP_UP_FRACTION = 0.8
# Longest gap between setpoints handed to cflib that a flight may show (see check_flight).
SETPOINT_GAP_BOUND_S = 0.25


def log_rows(log_dir: Path) -> list[dict[str, str]]:
    with (log_dir / "flight.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def check_flight(summary: dict[str, Any], log_dir: Path, backend: str) -> None:
    assert summary["outcome"] == "landed", summary
    assert summary["backend"] == backend
    assert summary["landing"]["error_m"] < TOLERANCE_M, summary["landing"]
    # the loop kept up with the camera, one tick per frame (judged by frame accounting, not
    # by wall-clock rates: a loaded CI machine may overwrite a few frames unread) ...
    assert set(summary["loop"]) >= LOOP_KEYS
    frames = summary["frames"]
    assert frames["processed"] <= frames["received"]
    assert frames["processed"] >= KEEP_UP_FRACTION * frames["received"], frames
    rows = log_rows(log_dir)
    seqs = [int(r["frame_seq"]) for r in rows if r["frame_seq"]]
    # ... and no frame was processed twice
    assert len(seqs) == len(set(seqs)) and seqs == sorted(seqs)
    assert sum(r["nis"] != "" or r["lost"] != "" for r in rows) == frames["processed"]
    # Setpoints reached cflib every 100 ms by design (a slow tick is bridged by the link's hold
    # keep-alive). A stall of the whole process is not: inside a long test session one reached
    # 0.15 s, so this bound is the safety margin to the firmware's 0.5 s watchdog, not the
    # design target; and the control thread never went silent long enough to stop the
    # keep-alive.
    saved = json.loads((log_dir / "summary.json").read_text())
    assert saved["link_max_setpoint_gap_s"] <= SETPOINT_GAP_BOUND_S
    assert saved["max_setpoint_gap_s"] < 0.45
    assert rows[-1]["state"] == "done" and saved["log_rows"] == len(rows)


def test_thesis_scenario_lands_within_5cm_rust_through_the_cli(tmp_path: Path) -> None:
    config = tmp_path / "mission.toml"
    config.write_text(f"[flight]\nmission_timeout_s = {MISSION_TIMEOUT_S}\n", encoding="utf-8")
    log_dir = tmp_path / "log"
    argv = [
        "fly",
        "--json",
        "--backend",
        "rust",
        "--config",
        str(config),
        "--log-dir",
        str(log_dir),
    ]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    summary = json.loads(out.getvalue())
    assert code == 0
    assert set(summary) == JSON_KEYS
    assert set(summary["loop"]) == LOOP_KEYS and set(summary["frames"]) == FRAME_KEYS
    assert set(summary["landing"]) == LANDING_KEYS
    assert summary["uri"].startswith("udp://127.0.0.1:")
    assert {k: summary["sim"][k] for k in ("scenario", "seed")} == {"scenario": "thesis", "seed": 0}
    assert summary["sim"]["truth"]["on_ground"] and not summary["sim"]["truth"]["crashed"]
    assert summary["ending"] == "landed" and summary["landed"] and summary["log"]["complete"]
    assert summary["log_dir"] == str(log_dir)
    # the simulated video link's own latency, which the filter compensates (100 ms)
    assert 95.0 <= summary["loop"]["video_latency_ms"] <= 150.0
    check_flight(summary, log_dir, "rust")


def test_thesis_scenario_lands_within_5cm_python_through_a_3s_occlusion(tmp_path: Path) -> None:
    # One flight for two checks: the Python backend lands the thesis scenario within 5 cm, and
    # a 3 s occlusion of the marker while aligning is ridden out (hold, search again, resume).
    def occlude(rig: SimRig) -> None:
        rig.sim.faults.add(Fault("marker_occluded", at_s=6.0, duration_s=3.0))

    out = fly(
        FlightOptions(
            backend="python",
            log_dir=tmp_path,
            config=load_config().replace("flight", mission_timeout_s=MISSION_TIMEOUT_S),
            on_sim_start=occlude,
        )
    )
    summary, result = out["json"], out["result"]
    check_flight(summary, tmp_path, "python")
    states = [t["to"] for t in result.transitions]
    assert "hold" in states, states
    i = states.index("hold")
    assert "align" in states[i + 1 :]  # found again after the occlusion
