"""Whole missions in a steady wind (the gust fault held for the whole flight, its components
given): the integral terms hold the vehicle against the push and it lands at the target,
judged on the simulator's ground truth."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from cfvision.flights.lockstep import fly_lockstep
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED


def windy(vx_mps: float, vy_mps: float) -> Scenario:
    return Scenario.from_text(
        f"""
        [[faults]]
        kind = "gust"
        at_s = 0.0
        vx_mps = {vx_mps}
        vy_mps = {vy_mps}
        vz_mps = 0.0
        """
    )


@pytest.mark.parametrize(
    ("vx_mps", "vy_mps"),
    [(0.0, 0.3), (0.3, 0.0)],
    ids=["cross wind 0.3 m/s", "head wind 0.3 m/s"],
)
def test_a_steady_wind_still_lands_within_5cm_of_the_target(
    vx_mps: float, vy_mps: float, tmp_path: Path
) -> None:
    flight = fly_lockstep(
        windy(vx_mps, vy_mps),
        load_config(None),
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path,
    )
    r = flight.result
    assert r.outcome.value == "landed", r.reason
    assert not flight.crashed
    truth = flight.world.truth()
    assert truth.on_ground
    target_x, target_y = flight.target_xy_m
    assert math.hypot(truth.x_m - target_x, truth.y_m - target_y) < 0.05
    assert flight.landing is not None and flight.landing.distance_m < 0.05
    # vision flew to the stand-off (the whole-frame lens sees it there), the odometry its
    # last millimetres against the push
    assert "on odometry onto the stand-off" in " ".join(tr["reason"] for tr in r.transitions)
    # the integral terms' offset opposes the wind's drift (M = W here: the marker faces +x)
    cx, cy = r.wind_comp_M_mps
    wind = (vx_mps, vy_mps)
    assert cx * wind[0] + cy * wind[1] < 0.0
    assert math.hypot(cx, cy) > 0.02
    # the log and the summary say so: the push itself, the offset's opposite
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["wind_estimate"]["vx_M_mps"] == pytest.approx(-cx)
    assert summary["wind_estimate"]["vy_M_mps"] == pytest.approx(-cy)
    with (tmp_path / "flight.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["state"] in ("approach", "final")]
    # every tick that servoed on a new frame, or flew the blind stretch, logs its offset
    logged = [r for r in rows if r["wind_comp_vx_M_mps"] and r["wind_comp_vy_M_mps"]]
    assert len(logged) >= 0.9 * len(rows) > 0
