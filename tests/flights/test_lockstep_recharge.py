"""Land on the charging pad, recharge, fly again (`cfvision fly --cycles`), in lockstep:
judged on the simulator's ground truth (where the vehicle rests against the pad, its state of
charge) and on what the mission saw over cflib's log (pm.state, pm.vbat)."""

from __future__ import annotations

import csv
import functools
import math
from pathlib import Path

import numpy as np
import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import MissionConfig, load_config
from cfvision.sim.physics.battery import resting_voltage
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED

pytestmark = [pytest.mark.sim, pytest.mark.slow]

# Partly charged, and a resume level a little above: the charge takes minutes at 500 mA.
INITIAL_CHARGE = 0.6
RESUME_V = 4.08
PAD = f"[battery]\ninitial_charge = {INITIAL_CHARGE}\n[charger]\nenabled = true\n"
CHARGE_CURRENT_A = 0.5  # the firmware's charge500mA
CAPACITY_C = 250.0 * 3.6


def fly(scenario: str, config: MissionConfig, tmp: Path, cycles: int = 2) -> LockstepFlight:
    return fly_lockstep(
        Scenario.from_text(scenario),
        config,
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp,
        cycles=cycles,
    )


@functools.cache
def two_cycles() -> tuple[LockstepFlight, Path]:
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="cfvision-recharge-"))
    config = load_config(None).replace("recharge", resume_v=RESUME_V)
    return fly(PAD, config, tmp), tmp


def soc_at_resting_v(v: float) -> float:
    """The state of charge whose resting voltage is `v` (the battery model's curve)."""
    socs = np.linspace(0.0, 1.0, 100001)
    return float(np.interp(v, [resting_voltage(s) for s in socs], socs))


def test_two_cycles_land_on_the_pad_and_charge_between() -> None:
    flight, _ = two_cycles()
    r = flight.result
    assert r.outcome.value == "landed", r.reason
    assert "2 cycles flown" in r.reason
    assert not flight.crashed
    assert [(c["cycle"], c["attempt"]) for c in r.cycles] == [(1, 1), (2, 1)]
    tol = flight.config.recharge.pad_tolerance_m
    for c in r.cycles:
        assert c["outcome"] == "landed"
        assert c["on_pad"], c  # the mission's own check (vision and odometry)
        # the ground truth: at rest within the pad's tolerance
        assert c["sim"]["pad_distance_m"] <= flight.world.scenario.charger.tolerance_m
        assert c["landing_error_m"] <= tol
    assert len(flight.world.vehicle.touchdowns) >= 2
    assert flight.world.truth().on_ground
    takeoffs = [tr for tr in r.transitions if tr["to"] == "takeoff"]
    assert [tr["cycle"] for tr in takeoffs] == [1, 2]


def test_the_charge_runs_at_the_chargers_real_rate() -> None:
    flight, _ = two_cycles()
    first = flight.result.cycles[0]
    assert first["pm_states"] == ["charging"]  # read by the mission over cflib's log
    assert first["battery_end_v"] >= RESUME_V - 0.01 > first["battery_start_v"]
    # read while charging, pm.vbat is the resting voltage plus the current through the cell
    target_soc = soc_at_resting_v(RESUME_V - CHARGE_CURRENT_A * 0.2)
    expected_s = (target_soc - first["sim"]["battery_charge"]) * CAPACITY_C / CHARGE_CURRENT_A
    assert 120.0 < expected_s < 600.0  # minutes of simulated time, not a faked rate
    assert first["charge_s"] == pytest.approx(expected_s, rel=0.03, abs=2.0)


def test_the_wait_renders_no_frames_and_the_log_covers_both_cycles() -> None:
    flight, log_dir = two_cycles()
    r = flight.result
    charge_s = r.cycles[0]["charge_s"]
    flying_s = r.duration_s - charge_s
    # 30 fps while flying only (and the second's first frames start afresh)
    assert r.frames["received"] <= 30.0 * flying_s + 30
    assert r.frames["received"] < 30.0 * charge_s  # none of the wait's
    with (log_dir / "flight.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    cycles = {row["cycle"] for row in rows}
    assert cycles == {"1", "2"}
    waiting = [row for row in rows if row["state"] == "charge"]
    assert waiting and all(row["cycle"] == "1" for row in waiting)
    assert {float(row["pm_state"]) for row in waiting} == {1.0}  # charging
    volts = [float(row["battery_v"]) for row in waiting]
    assert volts[-1] > volts[0] + 0.03  # the charge curve's voltage rising
    ticks = [int(row["tick"]) for row in rows]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    assert "cycles" in flight.summary and len(flight.summary["cycles"]) == 2


def test_a_landing_off_the_pad_lifts_and_tries_again(tmp_path: Path) -> None:
    """The blind stretch allowed to stop up to 5 cm short of its aim, and a pad tolerance of
    2 mm: each landing is judged off the pad, the vehicle takes off, re-aligns and lands
    again, then gives up after max_retries."""
    config = (
        load_config(None)
        .replace("recharge", resume_v=RESUME_V, pad_tolerance_m=0.002, max_retries=1)
        .replace("approach", final_tol_m=0.05)
    )
    flight = fly(PAD, config, tmp_path)
    r = flight.result
    assert r.outcome.value == "aborted"
    assert "from the pad centre" in r.reason and "after 1 retries" in r.reason, r.reason
    assert [(c["cycle"], c["attempt"]) for c in r.cycles] == [(1, 1), (1, 2)]
    for c in r.cycles:
        assert c["outcome"] == "landed" and not c["on_pad"]
        assert c["landing_error_m"] > 0.002
        assert math.isnan(c["charge_s"])  # no charging between attempts
    # it really flew twice: two take-offs, two touchdowns
    assert [tr["attempt"] for tr in r.transitions if tr["to"] == "takeoff"] == [1, 2]
    assert len(flight.world.vehicle.touchdowns) >= 2
    assert not flight.crashed


def test_no_pad_stops_with_a_clear_reason(tmp_path: Path) -> None:
    config = load_config(None).replace("recharge", resume_v=RESUME_V)
    flight = fly("[battery]\ninitial_charge = 0.6\n", config, tmp_path)
    r = flight.result
    assert r.outcome.value == "aborted"
    assert "not charging: pm.state battery" in r.reason, r.reason
    assert len(r.cycles) == 1 and r.cycles[0]["pm_states"] == ["battery"]
    assert r.cycles[0]["on_pad"]  # it landed where the pad should have been
    assert flight.world.battery.charge < INITIAL_CHARGE  # nothing charged it
