"""`cfvision eval --mission` (a route in every trial) and `--cycles` (recharge cycles in every
trial): each trial's per-waypoint and per-cycle records are the simulator's ground truth of
that flight (its lockstep summary, kept with --logs), their statistics are over the trials,
and options that cannot go together are refused before anything flies."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cfvision import cli
from cfvision.evaluation.route_cycles import cycles_record
from cfvision.evaluation.stats import TrialResult, summarise
from cfvision.mission.config import load_config

ROOT = Path(__file__).resolve().parents[2]
MARKERS = ROOT / "scenarios" / "markers.toml"
QI_PAD = ROOT / "scenarios" / "qi-pad.toml"
ROUTE = ROOT / "missions" / "markers-route.toml"


def main(argv: list[str]) -> int:
    return cli.main(["eval", *argv])


def short_route(tmp_path: Path) -> Path:
    """One waypoint (marker 7, no hold), then the landing at 24: a route, kept short."""
    path = tmp_path / "route.toml"
    path.write_text(
        f'map_file = "{ROOT / "missions" / "markers-map.yaml"}"\n'
        "[[waypoints]]\nmarker = 7\noffset_m = 0.5\nheight_m = 0.35\nhold_s = 0.0\n"
        "[land_at]\nmarker = 24\n",
        encoding="utf-8",
    )
    return path


def read(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def flight_summary(out: Path, index: int) -> dict[str, Any]:
    """The lockstep flight's own summary.json of trial `index` (--logs)."""
    summary: dict[str, Any] = read(out / "logs" / f"trial_{index:04d}" / "summary.json")
    return summary


def null_is_nan(value: Any) -> float:
    return math.nan if value is None else float(value)


@pytest.mark.sim
@pytest.mark.slow
def test_a_route_eval_records_each_waypoints_true_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    route = short_route(tmp_path)
    out = tmp_path / "out"
    args = ["--trials", "2", "--seed", "3", "--workers", "1", "--scenario", str(MARKERS),
            "--mission", str(route), "--fixed-processing-ms", "3", "--logs", "--json",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    trials = read(out / "trials.json")
    tol = load_config(None).approach
    errors = []
    for trial in trials:
        assert trial["outcome"] == "landed", trial["reason"]
        flown = flight_summary(out, trial["index"])
        # the final landing: the simulator's, against the spot in front of marker 24
        assert trial["error_m"] == pytest.approx(flown["route"]["landing"]["truth"]["error_m"])
        rec = trial["route"]
        assert rec["waypoints_planned"] == rec["waypoints_reached"] == 1
        (w,) = rec["waypoints"]
        (truth_w,) = flown["route"]["waypoints"]
        assert (w["leg"], w["marker"], w["reached"]) == (0, 7, True)
        for key in ("error_m", "forward_m", "lateral_m", "z_m", "yaw_error_deg"):
            assert w[key] == pytest.approx(truth_w["truth"][key]), key
        assert w["error_m"] == pytest.approx(math.hypot(w["forward_m"], w["lateral_m"]))
        assert w["within_tolerance"] == (
            abs(w["forward_m"]) <= tol.arrive_forward_tol_m
            and abs(w["lateral_m"]) <= tol.arrive_lateral_tol_m
        )
        # the legs' times: to the waypoint from the mission's start, then to touchdown
        assert w["t_s"] == pytest.approx(truth_w["t_s"]) and w["leg_s"] == w["t_s"]
        assert rec["landing_leg_s"] == pytest.approx(trial["time_to_land_s"] - w["t_s"])
        assert 0.0 < rec["landing_leg_s"] < trial["time_to_land_s"]
        errors.append(w["error_m"])
    s = summary["route"]
    assert s["trials"] == 2 and s["waypoints_planned"] == 1 and s["all_reached"] == 2
    (ws,) = s["waypoints"]
    assert ws["marker"] == 7 and ws["reached"] == 2
    assert ws["error_m"]["max"] == pytest.approx(max(errors))
    assert ws["error_m"]["p50"] == pytest.approx(float(np.median(errors)))
    assert ws["within_tolerance"] == sum(t["route"]["waypoints"][0]["within_tolerance"]
                                         for t in trials)  # fmt: skip
    # the landing's statistics are the plain eval's fields, unchanged
    assert summary["landed"] == 2 and summary["error_m"]["max"] == pytest.approx(
        max(t["error_m"] for t in trials)
    )
    prov = summary["provenance"]
    assert prov["mission"]["file"] == str(route) and prov["cycles"] == 1
    assert prov["mission"]["route"]["land_at"]["marker"] == 24
    table = (out / "table.txt").read_text(encoding="utf-8")
    assert "route: 1 waypoints" in table and "land" in table


@pytest.mark.sim
@pytest.mark.slow
def test_a_cycles_eval_records_each_cycles_true_landing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    args = ["--trials", "2", "--seed", "1", "--workers", "1", "--scenario", str(QI_PAD),
            "--cycles", "2", "--fixed-processing-ms", "3", "--logs", "--json",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    trials = read(out / "trials.json")
    pad_tol = load_config(None).recharge.pad_tolerance_m
    for trial in trials:
        rec = trial["cycles"]
        flown = flight_summary(out, trial["index"])["cycles"]
        assert rec["planned"] == 2 and rec["pad_tolerance_m"] == pad_tol
        assert [c["cycle"] for c in rec["cycles"]] == sorted({c["cycle"] for c in flown})
        for c in rec["cycles"]:
            attempts = [a for a in flown if a["cycle"] == c["cycle"]]
            last = attempts[-1]
            assert c["attempts"] == len(attempts) and c["retries"] == last["retries"]
            # the simulator's truth of that landing at rest, not the mission's own estimate
            assert c["landing_error_m"] == pytest.approx(last["sim"]["landing_error_m"])
            assert c["pad_distance_m"] == pytest.approx(last["sim"]["pad_distance_m"])
            assert c["within_pad_tolerance"] == (last["sim"]["pad_distance_m"] <= pad_tol)
            assert c["mission_landing_error_m"] == pytest.approx(last["landing_error_m"])
            assert null_is_nan(c["charge_s"]) == pytest.approx(
                null_is_nan(last["charge_s"]), nan_ok=True
            )
        first = rec["cycles"][0]
        assert first["outcome"] == "landed" and first["on_pad"]
        assert first["charged"] == (len(rec["cycles"]) == 2)  # the second flew after charging
        if first["charged"]:
            assert first["charge_s"] > 60.0  # minutes of simulated charging at 500 mA
        if trial["outcome"] == "landed":
            assert rec["completed"] == 2
            # the trial's landing fields are the last cycle's landing
            assert trial["error_m"] == pytest.approx(rec["cycles"][-1]["landing_error_m"])
    s = summary["cycles"]
    assert s["planned"] == 2 and s["trials"] == 2
    assert s["all_completed"] == sum(t["cycles"]["completed"] == 2 for t in trials)
    c1 = s["per_cycle"][0]
    errs = [t["cycles"]["cycles"][0]["landing_error_m"] for t in trials]
    assert c1["landing_error_m"]["max"] == pytest.approx(max(errs))
    assert c1["within_pad_tolerance"] == sum(
        t["cycles"]["cycles"][0]["within_pad_tolerance"] for t in trials
    )
    assert summary["provenance"]["cycles"] == 2 and summary["provenance"]["mission"] is None
    assert "cycles: 2 planned" in (out / "table.txt").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--mission", str(ROUTE), "--scenario", str(MARKERS), "--cycles", "2"],
         "--mission with --cycles 2"),
        (["--mission", str(ROUTE), "--scenario", str(MARKERS), "--sweep-rate", "10,20"],
         "--mission with --sweep-rate"),
        (["--cycles", "2", "--scenario", str(QI_PAD), "--sweep", "approach.standoff_m=0.2"],
         "--cycles 2 with --sweep"),
        (["--cycles", "2"], "--cycles 2: the thesis scenario has no charging pad"),
        (["--cycles", "0"], "--cycles: must be in [1,"),
        # the thesis scenario has none of the route's other markers: no truth for them
        (["--mission", str(ROUTE)], "--mission"),
    ],
)  # fmt: skip
def test_options_that_do_not_go_together_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], words: str
) -> None:
    out = tmp_path / "out"
    assert main(["--trials", "1", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert words in err, err
    assert not (out / "summary.json").exists()


def test_a_route_missing_from_the_scenario_names_the_marker(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["--trials", "1", "--mission", str(ROUTE), "--out", str(tmp_path)]) == 2
    assert "marker: 7 is not in scenario" in capsys.readouterr().err


def test_records_round_trip_through_json_with_nan_as_null() -> None:
    """An unreached waypoint's NaN errors are null in trials.json and NaN again when read."""
    route = {"waypoints_planned": 1, "waypoints_reached": 0, "tolerance_forward_m": 0.015,
             "tolerance_lateral_m": 0.015, "landing_marker": 24, "landing_leg_s": math.nan,
             "waypoints": [{"leg": 0, "marker": 7, "reached": False, "t_s": math.nan,
                            "leg_s": math.nan, "error_m": math.nan, "forward_m": math.nan,
                            "lateral_m": math.nan, "z_m": math.nan,
                            "yaw_error_deg": math.nan, "within_tolerance": False}]}  # fmt: skip
    r = TrialResult(index=0, seed=1, outcome="aborted", reason="timeout", route=route)
    d = json.loads(json.dumps(r.as_dict(), allow_nan=False))
    assert d["route"]["waypoints"][0]["error_m"] is None and "cycles" not in d
    back = TrialResult.from_dict(d)
    assert back.route is not None and math.isnan(back.route["waypoints"][0]["error_m"])
    s = summarise([back, TrialResult(index=1, seed=2, outcome="aborted", reason="x")])
    (w,) = s["route"]["waypoints"]
    assert (w["reached"], w["within_tolerance"], w["error_m"]["max"]) == (0, 0, None)
    assert s["route"]["all_reached"] == 0 and s["route"]["trials"] == 2
    assert "cycles" not in s
    plain = summarise([TrialResult(index=0, seed=1, outcome="aborted", reason="x")])
    assert "route" not in plain and "cycles" not in plain


def test_a_landing_on_the_pad_that_never_charged_completes_no_cycle() -> None:
    """The mission judged the landing on the pad, but the vehicle rested beside the coils:
    pm.state never said charging and the flight ended after a 5 s wait."""
    flown = [{"cycle": 1, "attempt": 1, "retries": 0, "outcome": "landed", "on_pad": True,
              "landing_error_m": 0.001, "charge_s": 5.0,
              "sim": {"landing_error_m": 0.032, "pad_distance_m": 0.032}}]  # fmt: skip
    rec = cycles_record(flown, 2, load_config(None))
    (c,) = rec["cycles"]
    assert rec["completed"] == 0 and not c["charged"] and not c["completed"]
    assert c["on_pad"] and not c["within_pad_tolerance"]  # the mission's check, the truth's
    assert c["landing_error_m"] == 0.032 and c["mission_landing_error_m"] == 0.001
    r = TrialResult(index=0, seed=1, outcome="aborted", reason="not charging", cycles=rec)
    (c1, c2) = summarise([r])["cycles"]["per_cycle"]
    assert (c1["completed"], c1["charged"], c1["on_pad"], c1["within_pad_tolerance"]) == (
        0,
        0,
        1,
        0,
    )
    assert c1["charge_s"]["p50"] is None  # the failed wait is no charge time
    assert (c2["flown"], c2["landed"]) == (0, 0)
