"""Lockstep against real time: the same seeded thesis scenario flown once in lockstep and once
through unmodified cflib over UDP to the real-time simulator land within 2 cm of each other.
The UDP flight takes its real ~25 s."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from cfvision.flights.realtime import FlightOptions, fly
from tests.helpers.lockstep_flights import THESIS_SEED, thesis_flight

pytestmark = pytest.mark.sim

AGREEMENT_M = 0.02


def test_lockstep_and_udp_land_within_2cm(tmp_path: Path) -> None:
    lockstep = thesis_flight()
    assert lockstep.result.outcome.value == "landed", lockstep.result.reason
    assert lockstep.landing is not None
    udp = fly(FlightOptions(seed=THESIS_SEED, backend="rust", log_dir=tmp_path))["json"]
    assert udp["outcome"] == "landed", udp["reason"]
    assert udp["uri"].startswith("udp://127.0.0.1:")
    landing = udp["landing"]
    gap = math.hypot(landing["x_m"] - lockstep.landing.dx_m, landing["y_m"] - lockstep.landing.dy_m)
    assert gap < AGREEMENT_M, (landing, lockstep.landing)
    # Both fly the same mission: the same states, ending the same way. The real-time run may
    # drop out of lock and align again where lockstep did not (its timing is the machine's),
    # so the exact sequence is not compared.
    states_udp = [tr["to"] for tr in fly_transitions(tmp_path)]
    states_lockstep = [tr["to"] for tr in lockstep.result.transitions]
    assert set(states_udp) == set(states_lockstep)
    assert states_udp[-3:] == states_lockstep[-3:] == ["final", "land", "done"]
    # One summary for both kinds of flight: the same fields, the same ending; the link's
    # setpoint counts are cflib's alone, the lockstep marker lockstep's alone.
    assert lockstep.log_dir is not None
    saved_udp = read_summary(tmp_path)
    saved_lockstep = read_summary(lockstep.log_dir)
    cflib_only = {"link_max_setpoint_gap_s", "link_keepalives_sent"}
    assert set(saved_lockstep) == set(saved_udp) - cflib_only
    # the simulator's process and the video ring between it and the mission are real time's
    separate_process_only = {"process", "transport"}
    assert set(saved_udp["sim"]) >= separate_process_only
    assert set(saved_lockstep["sim"]) == (set(saved_udp["sim"]) - separate_process_only) | {
        "lockstep"
    }
    assert saved_lockstep["ending"] == saved_udp["ending"] == "landed"
    assert saved_lockstep["config"] == saved_udp["config"]
    assert lockstep.summary["log"]["summary_written"] and udp["log"]["summary_written"]


def read_summary(log_dir: Path) -> dict[str, Any]:
    summary: dict[str, Any] = json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))
    return summary


def fly_transitions(log_dir: Path) -> list[dict[str, object]]:
    return list(read_summary(log_dir)["transitions"])
