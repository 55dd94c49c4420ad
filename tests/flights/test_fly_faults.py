"""`cfvision fly` against the simulator's faults, through cflib over UDP, in real time.

Each fault is injected a few simulated seconds after the vehicle is first up (while
aligning): counted from take-off, not from the simulator's start, so on a loaded machine,
whose connect and preflight take longer, it still comes in flight. A flight takes about ten
seconds; each must end safely (landed or motors stopped, with the reason) and leave a
complete log: every tick a row, the last one `done`, and a summary.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import pytest

from cfvision.flights.realtime import FlightOptions, SimRig, fly
from cfvision.mission.config import load_config
from cfvision.sim.faults import Fault

pytestmark = [pytest.mark.sim, pytest.mark.slow]

# A fault's `at_s` here: simulated seconds after the vehicle is first AIRBORNE_Z_M up (settled
# at hover, aligning); the injection happens then, at the simulator's time.
T_FAULT_S = 1.5
AIRBORNE_Z_M = 0.2
# A bound on each flight, so a starved CI machine fails a test instead of stalling the suite.
MISSION_TIMEOUT_S = 40.0


def run_flight(
    tmp_path: Path,
    faults: list[Fault] = (),  # type: ignore[assignment]
    config: Any = None,
    during: Callable[[SimRig], None] | None = None,
    record: bool = False,
) -> tuple[dict[str, Any], Any, SimRig]:
    rigs: list[SimRig] = []

    def on_start(rig: SimRig) -> None:
        if faults:
            threading.Thread(target=inject_in_flight, args=(rig, list(faults)), daemon=True).start()
        rigs.append(rig)
        if during is not None:
            during(rig)

    out = fly(
        FlightOptions(
            log_dir=tmp_path,
            config=(config or load_config()).replace("flight", mission_timeout_s=MISSION_TIMEOUT_S),
            on_sim_start=on_start,
            record=record,
        )
    )
    return out["json"], out["result"], rigs[0]


def inject_in_flight(rig: SimRig, faults: list[Fault]) -> None:
    """Adds each fault `at_s` simulated seconds after the vehicle first reaches AIRBORNE_Z_M."""
    for fault in sorted(faults, key=lambda f: f.at_s):
        t_s = wait_in_flight(rig, fault.at_s)
        if t_s is None:
            return
        rig.sim.faults.add(replace(fault, at_s=t_s))


_t_up: dict[int, float] = {}


def wait_in_flight(rig: SimRig, after_s: float) -> float | None:
    """Polls the ground truth until `after_s` simulated seconds after the vehicle first
    reached AIRBORNE_Z_M, and returns the simulated time then (None after twice the mission
    timeout in wall time: the flight ended without it)."""
    deadline = time.monotonic() + 2 * MISSION_TIMEOUT_S
    while time.monotonic() < deadline:
        truth = rig.sim.truth()
        if id(rig) not in _t_up and not truth.on_ground and truth.z_m >= AIRBORNE_Z_M:
            _t_up[id(rig)] = truth.t_s
        if id(rig) in _t_up and truth.t_s >= _t_up[id(rig)] + after_s:
            return truth.t_s
        time.sleep(0.005)
    return None


def assert_complete_log(tmp_path: Path, summary: dict[str, Any], result: Any) -> None:
    with (tmp_path / "flight.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == result.log_rows > 0
    assert rows[-1]["state"] == "done"
    assert [int(r["tick"]) for r in rows] == list(range(1, len(rows) + 1))
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["outcome"] == summary["outcome"] and saved["reason"] == summary["reason"]
    assert saved["log_rows"] == len(rows) and saved["log_error"] == ""


def assert_down_and_stopped(rig: SimRig) -> None:
    truth = rig.sim.truth()
    assert truth.on_ground
    assert math.hypot(truth.vx_mps, truth.vy_mps) < 0.01


@pytest.mark.parametrize(
    ("kind", "reason"),
    [
        ("link_drop", "link lost: connection lost"),
        ("link_silent", "link lost: link silent: no telemetry for"),
        ("camera_blackout", "camera: 10 corrupt frames in the last"),
        ("corrupt_frames", "camera: 10 corrupt frames in the last"),
    ],
)
def test_faults_end_on_the_ground_and_say_why(tmp_path: Path, kind: str, reason: str) -> None:
    summary, result, rig = run_flight(tmp_path, [Fault(kind, at_s=T_FAULT_S)])
    assert summary["outcome"] in ("aborted", "crashed"), summary
    assert reason in summary["reason"], summary["reason"]
    if kind.startswith("camera") or kind == "corrupt_frames":
        # the link still works: a real landing, not a fall
        assert summary["outcome"] == "aborted" and not rig.sim.crashed
    assert_down_and_stopped(rig)
    assert_complete_log(tmp_path, summary, result)


def test_low_battery_lands(tmp_path: Path) -> None:
    summary, result, rig = run_flight(
        tmp_path, [Fault("battery_sag", at_s=T_FAULT_S, params={"volts": 0.8})]
    )
    assert summary["outcome"] == "aborted"
    assert summary["reason"].startswith("low battery:"), summary["reason"]
    assert not rig.sim.crashed
    assert_down_and_stopped(rig)
    assert_complete_log(tmp_path, summary, result)


def test_marker_removed_lands_after_the_lost_timeout(tmp_path: Path) -> None:
    config = load_config().replace("lost", hold_s=1.0, timeout_s=3.0)
    summary, result, rig = run_flight(
        # a second later than the others: the marker has been found by then
        tmp_path,
        [Fault("marker_occluded", at_s=T_FAULT_S + 1.0)],
        config=config,
    )
    assert summary["outcome"] == "aborted"
    assert summary["reason"].startswith("marker lost for"), summary["reason"]
    states = [t["to"] for t in result.transitions]
    assert "hold" in states and "research" in states
    assert not rig.sim.crashed
    assert_down_and_stopped(rig)
    assert_complete_log(tmp_path, summary, result)


def test_ctrl_c_lands(tmp_path: Path) -> None:
    def interrupt_later(rig: SimRig) -> None:
        # SIGINT to this process, as a terminal's Ctrl-C: KeyboardInterrupt in the loop
        def interrupt() -> None:
            if wait_in_flight(rig, T_FAULT_S) is not None:
                os.kill(os.getpid(), signal.SIGINT)

        threading.Thread(target=interrupt, daemon=True).start()

    summary, result, rig = run_flight(tmp_path, during=interrupt_later, record=True)
    assert summary["outcome"] == "aborted"
    assert summary["reason"] == "interrupted by the user (Ctrl-C)"
    # --record: the annotated video was written off the loop (an encoder that falls behind
    # skips frames rather than holding the loop up, so how many is a matter of speed)
    cap = cv2.VideoCapture(str(tmp_path / "flight.avi"))
    n_video = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (480, 640, 3)
    assert 0 < n_video <= summary["frames"]["received"]
    assert not rig.sim.crashed
    assert_down_and_stopped(rig)
    assert_complete_log(tmp_path, summary, result)
    # the simulator's own process ended with the flight (the signal was the flight's)
    assert rig.sim.exit_code == 0


def test_malformed_calibration_stops_preflight(tmp_path: Path) -> None:
    bad = tmp_path / "calibration.yaml"
    bad.write_text("camera_matrix: [[1, 2], [3]]\ndist_coeff: oops\n", encoding="utf-8")
    config = load_config().replace("camera", calibration_file=str(bad))
    log_dir = tmp_path / "log"
    summary, result, rig = run_flight(log_dir, config=config)
    assert summary["outcome"] == "aborted"
    assert summary["reason"].startswith("preflight: calibration:"), summary["reason"]
    assert rig.sim.touchdown is None and rig.sim.truth().z_m == 0.0  # never took off
    assert_complete_log(log_dir, summary, result)
