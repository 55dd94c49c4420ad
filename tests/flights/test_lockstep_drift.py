"""The flow deck's drift: a still marker's apparent motion on the odometry is the odometry's
own drift; the blind stretch's aim moves with it, and the landing lands where the marker says,
not where the drifting odometry says. Judged on the simulator's ground truth."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED

DRIFT_M_PER_MIN = 0.8  # the worst of the thesis's flights


def fly(compensate: bool, log_dir: Path | None = None) -> LockstepFlight:
    scenario = Scenario.from_text(f"[vehicle]\nflow_drift_m_per_min = {DRIFT_M_PER_MIN}\n")
    config = load_config(None).replace("approach", drift_compensation=compensate)
    return fly_lockstep(
        scenario,
        config,
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=log_dir,
    )


def test_the_blind_stretch_flies_out_the_odometry_drift(tmp_path: Path) -> None:
    on, off = fly(True, tmp_path), fly(False)
    for flight in (on, off):
        assert flight.result.outcome.value == "landed", flight.result.reason
        assert flight.landing is not None and not flight.crashed
    assert on.landing is not None and off.landing is not None
    # uncompensated, the drift over the stretch and the descent (some 3 s at 1.3 cm/s)
    # carries the landing off; compensated, it lands where the marker says
    assert off.landing.distance_m > 0.025
    assert on.landing.distance_m < 0.015
    assert on.landing.distance_m < off.landing.distance_m - 0.015
    # what it moved with is the drift the simulator gave the flow deck, as fast
    drift = on.summary["marker_motion"]["drift_compensated"]
    assert drift["m_per_min"] == pytest.approx(DRIFT_M_PER_MIN, rel=0.3)
    assert off.summary["marker_motion"]["drift_compensated"] is None
    # and the log has the estimate on the ticks before the stretch
    with open(tmp_path / "flight.csv", newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["state"] == "approach" and r["drift_vx_O_mps"]]
    assert rows
    last = rows[-1]
    speed = math.hypot(float(last["drift_vx_O_mps"]), float(last["drift_vy_O_mps"]))
    assert 60.0 * speed == pytest.approx(DRIFT_M_PER_MIN, rel=0.3)
