"""The thesis scenario (1.5 m from the marker at 30 deg, hover 0.3 m) flown by `cfvision fly`
through cflib over UDP to the simulator, in real time, with each backend (the Python one also
rides out a 3 s occlusion of the marker).

The landing error comes from the simulator's ground truth. One flight per backend carries all
of its assertions (landing, safety, frames, log, the --json object) to keep the suite short.
They judge what must hold on a busy machine too: the landing, the firmware's watchdog never
starved of setpoints while the vehicle flew, every frame the loop took the newest one there
was and none taken twice (late frames dropped, never queued). How fast the loop ran is the
benchmarks' business (benches/bench_loop.py), not a pass/fail line here.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import statistics
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cfvision.camera.slot import Frame, LatestFrameSlot
from cfvision.cli import main
from cfvision.flights.realtime import FlightOptions, SimRig, fly
from cfvision.flights.sim_process import SimProcess
from cfvision.mission.config import load_config
from cfvision.sim.camera.camera import SimCameraConfig
from cfvision.sim.faults import Fault
from cfvision.sim.firmware.supervisor import SupervisorState

pytestmark = [pytest.mark.sim, pytest.mark.slow]

TOLERANCE_M = 0.05  # the landing goal: within 5 cm of the target spot
JSON_KEYS = {
    "outcome", "reason", "uri", "backend", "sim", "duration_s", "loop", "frames", "landing",
    "log_dir", "ending", "took_off", "landed", "signals", "log", "wind_estimate", "marker_motion",
}  # fmt: skip
LOOP_KEYS = {"rate_hz_mean", "rate_hz_p5", "latency_ms_p50", "latency_ms_p99", "video_latency_ms"}
FRAME_KEYS = {"received", "processed", "detected", "dropped", "repeated"}
LANDING_KEYS = {"x_m", "y_m", "error_m", "yaw_error_deg"}
# A bound on each flight in simulated time (a nominal one lands in about 27 s), so a flight
# that never lands fails instead of hovering on.
MISSION_TIMEOUT_S = 90.0
# The flight log's times have six significant digits (a tenth of a millisecond at 100 s).
LOG_TIME_TOL_S = 1e-3
# What the firmware's supervisor does to a vehicle starved of setpoints (level it out, then
# cut the motors); never while the mission flies it.
STARVED = {
    SupervisorState.WARNING_LEVEL_OUT,
    SupervisorState.EXCEPTION_FREE_FALL,
    SupervisorState.LOCKED,
}


@dataclass
class Witness:
    """What the simulator saw of a flight: the supervisor's states (simulated time, state), as
    its process reports them when it stops, and, for every frame the flight's receiver handed
    over (in delivery order, the order of the flight's frame numbers), its exposure time and a
    simulated time just after the flight had it."""

    sims: list[SimProcess] = field(default_factory=list)
    delivered: list[tuple[float, float]] = field(default_factory=list)

    @property
    def supervisor(self) -> list[tuple[float, SupervisorState]]:
        (sim,) = self.sims
        return [(t, SupervisorState[name]) for t, name in sim.report["supervisor"]]


@pytest.fixture
def witness(monkeypatch: pytest.MonkeyPatch) -> Iterator[Witness]:
    w = Witness()
    sim_start, slot_put = SimProcess.start, LatestFrameSlot.put

    def start(self: SimProcess, *args: Any, **kwargs: Any) -> int:
        w.sims.append(self)
        return sim_start(self, *args, **kwargs)

    def put(self: LatestFrameSlot, frame: Frame) -> None:
        slot_put(self, frame)
        w.delivered.append((frame.t_capture_s, w.sims[-1].clock.now_s()))

    monkeypatch.setattr(SimProcess, "start", start)
    monkeypatch.setattr(LatestFrameSlot, "put", put)
    yield w


def log_rows(log_dir: Path) -> list[dict[str, str]]:
    with (log_dir / "flight.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def check_flight(summary: dict[str, Any], log_dir: Path, backend: str, seen: Witness) -> None:
    assert summary["outcome"] == "landed", summary
    assert summary["backend"] == backend
    assert summary["landing"]["error_m"] < TOLERANCE_M, summary["landing"]
    assert set(summary["loop"]) >= LOOP_KEYS
    rows = log_rows(log_dir)
    saved = json.loads((log_dir / "summary.json").read_text())
    assert rows[-1]["state"] == "done" and saved["log_rows"] == len(rows)

    # Safety: from take-off to touchdown the firmware never went without setpoints long enough
    # for its commander watchdog to level the vehicle out (0.5 s) or cut the motors (2 s): the
    # simulator's own supervisor says so. (The link's hold keep-alive bridges slow ticks; on a
    # starved machine simulated time slows with the simulator, as the vehicle's would not, so
    # this is about the ground station's behaviour, not the machine's speed.)
    (sim,) = seen.sims
    touchdown = sim.touchdown
    assert touchdown is not None
    starved = [(t, s.name) for t, s in seen.supervisor if t < touchdown.t_s and s in STARVED]
    assert starved == [], starved

    # Frames: each one the loop took once, in order, and always the newest there was: the frame
    # after it had not arrived when the tick before ended (the loop takes frames only between
    # ticks), so a late loop skips frames (counted as dropped) and never works off a queue.
    frames = summary["frames"]
    assert frames["repeated"] == 0
    assert frames["processed"] <= frames["received"] <= len(seen.delivered)
    seqs = [int(r["frame_seq"]) for r in rows if r["frame_seq"]]
    assert len(seqs) == len(set(seqs)) and seqs == sorted(seqs)
    assert sum(r["nis"] != "" or r["lost"] != "" for r in rows) == frames["processed"]
    skipped = sum(b - a - 1 for a, b in itertools.pairwise(seqs))
    assert skipped <= frames["dropped"], frames  # every frame skipped in flight was dropped
    t0 = statistics.median(
        seen.delivered[int(r["frame_seq"])][0] - float(r["t_capture_s"])
        for r in rows
        if r["frame_seq"]
    )  # the log's time origin on the simulator's clock
    late, checked = [], 0
    for prev, row in itertools.pairwise(rows):
        if row["frame_seq"] and int(row["frame_seq"]) + 1 < len(seen.delivered):
            checked += 1
            had_next_s = seen.delivered[int(row["frame_seq"]) + 1][1] - t0
            if had_next_s < float(prev["t_s"]) - LOG_TIME_TOL_S:
                late.append((row["tick"], row["frame_seq"]))
    assert late == [] and checked >= frames["processed"] - 1, late

    # The summary reports the video link's latency as the log has it; a frame never arrives
    # before its exposure plus the simulated link's latency (the filter compensates it).
    camera = SimCameraConfig()
    video_ms = [float(r["video_latency_ms"]) for r in rows if r["video_latency_ms"]]
    assert min(video_ms) >= 1000.0 * camera.latency_s - LOG_TIME_TOL_S * 1000.0
    assert summary["loop"]["video_latency_ms"] == pytest.approx(
        float(np.median([float(r["video_latency_ms"]) for r in rows if r["nis"] or r["lost"]])),
        rel=1e-3,
    )
    # The link's own record is in the summary (what reached cflib, keep-alives included).
    assert saved["link_keepalives_sent"] >= 0 and saved["link_max_setpoint_gap_s"] > 0.0


def test_thesis_scenario_lands_within_5cm_rust_through_the_cli(
    tmp_path: Path, witness: Witness
) -> None:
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
    check_flight(summary, log_dir, "rust", witness)


def test_thesis_scenario_lands_within_5cm_python_through_a_3s_occlusion(
    tmp_path: Path, witness: Witness
) -> None:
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
    check_flight(summary, tmp_path, "python", witness)
    states = [t["to"] for t in result.transitions]
    assert "hold" in states, states
    i = states.index("hold")
    assert "align" in states[i + 1 :]  # found again after the occlusion
