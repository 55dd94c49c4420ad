"""Lockstep against real time: the same seeded thesis scenario flown once in lockstep and once
through unmodified cflib over UDP to the real-time simulator land within 2 cm of each other.
The UDP flight takes its real ~25 s."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfvision.flights.realtime import FlightOptions, fly
from lockstep_flights import THESIS_SEED, thesis_flight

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


def fly_transitions(log_dir: Path) -> list[dict[str, object]]:
    import json

    summary = json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))
    return list(summary["transitions"])
