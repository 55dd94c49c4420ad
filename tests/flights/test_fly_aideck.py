"""`cfvision fly` with the simulator's camera served as an AI-deck WiFi stream.

The frames take the real deck's path: rendered, encoded as CPX image packets, sent over TCP on
loopback, reassembled and decoded by `AideckSource` on a capture thread, stamped on arrival.
One flight lands (judged by the simulator's ground truth), one loses the deck's connection in
the air and must land for want of frames, as for any camera that stops.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from cfvision.flights.realtime import FlightOptions, SimRig, fly
from cfvision.mission.config import load_config
from cfvision.sim.physics.vehicle import TruePose

pytestmark = [pytest.mark.sim, pytest.mark.slow]

TOLERANCE_M = 0.05  # the landing goal, as for the in-process camera
MISSION_TIMEOUT_S = 40.0
AIRBORNE_Z_M = 0.2
DROP_AFTER_S = 1.5  # simulated seconds after first being up: aligning
GENTLE_TOUCHDOWN_MPS = 0.6  # a controlled landing; a cut at hover height falls at ~2.4 m/s
HELD_WITHIN_M = 0.15  # holding on the odometry, then straight down


def run_flight(
    tmp_path: Path, sim_camera: str, drop: bool = False
) -> tuple[dict[str, Any], SimRig]:
    rigs: list[SimRig] = []
    dropped: list[TruePose] = []

    def drop_in_flight(rig: SimRig) -> None:
        t_up = None
        deadline = time.monotonic() + 2 * MISSION_TIMEOUT_S
        while time.monotonic() < deadline:
            truth = rig.sim.truth()
            if t_up is None and not truth.on_ground and truth.z_m >= AIRBORNE_Z_M:
                t_up = truth.t_s
            if t_up is not None and truth.t_s >= t_up + DROP_AFTER_S:
                rig.sim.request("aideck_drop")
                dropped.append(truth)
                return
            time.sleep(0.005)

    def on_start(rig: SimRig) -> None:
        rigs.append(rig)
        if drop:
            threading.Thread(target=drop_in_flight, args=(rig,), daemon=True).start()

    out = fly(
        FlightOptions(
            log_dir=tmp_path,
            config=load_config().replace("flight", mission_timeout_s=MISSION_TIMEOUT_S),
            on_sim_start=on_start,
            sim_camera=sim_camera,
        )
    )
    if drop:
        assert dropped, "the flight ended before the connection was dropped"
        out["json"]["test_dropped_at"] = dropped[0]
    return out["json"], rigs[0]


def test_the_mission_lands_over_the_aideck_jpeg_stream(tmp_path: Path) -> None:
    summary, _ = run_flight(tmp_path, "aideck-jpeg")
    assert summary["outcome"] == "landed", summary["reason"]
    # the simulator's ground truth of where it came to rest
    assert summary["landing"]["error_m"] < TOLERANCE_M, summary["landing"]
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"]
    stream = summary["camera_stream"]
    assert stream["formats"] == ["jpeg"] and stream["size"] == [640, 480]
    assert stream["packets"]["skipped"] == 0 and stream["undecodable"] == 0
    assert stream["ended"] is None  # the flight closed it, the deck did not drop it
    sent = stream["sim_server"]["frames_sent"]
    # every frame the deck sent arrived (TCP), bar the last few sent while the client closed
    assert sent - 3 <= stream["frames"] <= sent
    assert summary["frames"]["received"] <= stream["returned"] <= stream["frames"]
    assert stream["fps_measured"] > 5.0
    # the stamps: arrival less the configured video latency, as a real camera's frames
    assert summary["loop"]["video_latency_ms"] == pytest.approx(100.0, abs=1.0)
    assert stream["sim_server"]["clients_accepted"] == 1
    saved = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert saved["camera_stream"]["frames"] == stream["frames"]


def test_a_dropped_aideck_connection_lands_for_want_of_frames(tmp_path: Path) -> None:
    summary, rig = run_flight(tmp_path, "aideck-raw", drop=True)
    assert summary["outcome"] == "aborted", summary
    assert summary["reason"].startswith("camera: no frame for"), summary["reason"]
    assert summary["reason"].endswith(": connection closed by the deck)"), summary["reason"]
    assert "aideck://127.0.0.1:" in summary["reason"]
    assert summary["took_off"] and summary["ending"] == "landed_early" and summary["landed"]
    stream = summary["camera_stream"]
    assert stream["ended"] == "connection closed by the deck"
    assert stream["formats"] == ["raw"] and stream["frames"] > 0
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"], truth
    assert 0.0 < truth["touchdown_vertical_mps"] < GENTLE_TOUCHDOWN_MPS, truth
    assert not rig.sim.crashed
    # held where it was, then landed: it came down near where the frames stopped
    at_drop, rest = summary["test_dropped_at"], rig.sim.truth()
    assert math.hypot(rest.x_m - at_drop.x_m, rest.y_m - at_drop.y_m) < HELD_WITHIN_M
    saved = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert saved["camera_stream"]["ended"] == stream["ended"]
    assert saved["reason"] == summary["reason"]
    # a marker being tracked is lost with the frames: hold, then land for want of frames
    *_, to_land, to_done = saved["transitions"]
    assert (to_land["to"], to_done["to"]) == ("land", "done"), saved["transitions"]
    assert to_land["reason"].startswith("camera: no frame for")
    assert to_land["from"] in ("hold", "search"), saved["transitions"]
