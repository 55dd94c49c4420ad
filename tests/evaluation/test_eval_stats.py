"""Evaluation statistics, table, diagrams and trial generation, on synthetic trial results."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cfvision.evaluation.report import THESIS_LANDINGS_CM_DEG, landing_diagram, sweep_plot
from cfvision.evaluation.runner import EvalOptions
from cfvision.evaluation.stats import (
    Goal,
    TrialResult,
    check_goal,
    format_table,
    summarise,
)
from cfvision.evaluation.sweep import rate_axis
from cfvision.evaluation.trials import TrialRanges, generate_trials, make_trial, thesis_trial

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
KEYS = {
    "trials", "landed", "aborted", "crashed", "within_5cm", "within_10cm", "error_m", "x_m",
    "y_m", "yaw_deg", "time_to_land_s",
}  # fmt: skip


def landed(i: int, x_m: float, y_m: float, yaw_deg: float = 0.0, t_s: float = 20.0) -> TrialResult:
    return TrialResult(i, i, "landed", "at the stand-off", x_m, y_m, math.hypot(x_m, y_m),
                       yaw_deg, t_s)  # fmt: skip


def thesis_results() -> list[TrialResult]:
    return [
        landed(i, x / 100.0, y / 100.0, yaw) for i, (x, y, yaw) in enumerate(THESIS_LANDINGS_CM_DEG)
    ]


def test_summary_has_exactly_the_issue_fields() -> None:
    s = summarise(thesis_results())
    assert set(s) == KEYS
    assert set(s["error_m"]) == {"mean", "std", "p50", "p95", "max"}
    assert set(s["x_m"]) == set(s["y_m"]) == set(s["yaw_deg"]) == {"mean", "std"}
    assert set(s["time_to_land_s"]) == {"p50", "p95"}
    json.dumps(s, allow_nan=False)  # valid JSON, no NaN


def test_thesis_table_5_5_reproduced() -> None:
    # The thesis's own five landings give its printed means and (population) standard
    # deviations: mu y 0.04 cm, yaw -0.708 deg; sigma y 5.438 cm, yaw 5.301 deg. (Its printed
    # sigma x, 5.644, matches neither ddof; its mean x 0.12 does.)
    s = summarise(thesis_results())
    assert s["x_m"]["mean"] == pytest.approx(0.0012, abs=1e-6)
    assert s["y_m"]["mean"] == pytest.approx(0.0004, abs=1e-6)
    assert s["yaw_deg"]["mean"] == pytest.approx(-0.708, abs=1e-3)
    assert s["y_m"]["std"] == pytest.approx(0.05438, abs=1e-5)
    assert s["yaw_deg"]["std"] == pytest.approx(5.301, abs=1e-3)
    # "within a radius of about 10 cm": P2 is at 10.2 cm, the rest inside; only P3 (4.9 cm)
    # within 5 cm.
    assert s["within_10cm"] == 4
    assert s["within_5cm"] == 1
    errors = [math.hypot(x, y) for x, y, _ in THESIS_LANDINGS_CM_DEG]
    assert s["error_m"]["max"] == pytest.approx(max(errors) / 100.0)


def test_counts_and_statistics_over_landed_trials_only() -> None:
    rng = np.random.default_rng(3)
    xs, ys = rng.normal(0.0, 0.01, 40), rng.normal(0.0, 0.02, 40)
    results = [
        landed(i, float(x), float(y), t_s=10.0 + i)
        for i, (x, y) in enumerate(zip(xs, ys, strict=True))
    ]
    results.append(TrialResult(40, 40, "aborted", "marker not found"))
    results.append(TrialResult(41, 41, "crashed", "hit the stand", 0.5, 0.0, 0.5, 0.0, 3.0))
    s = summarise(results)
    assert (s["trials"], s["landed"], s["aborted"], s["crashed"]) == (42, 40, 1, 1)
    err = np.hypot(xs, ys)
    assert s["within_5cm"] == int(np.sum(err <= 0.05))
    assert s["within_10cm"] == int(np.sum(err <= 0.10))
    assert s["error_m"]["mean"] == pytest.approx(err.mean())
    assert s["error_m"]["p95"] == pytest.approx(np.percentile(err, 95))
    assert s["x_m"]["std"] == pytest.approx(xs.std())
    assert s["time_to_land_s"]["p50"] == pytest.approx(np.percentile(10.0 + np.arange(40), 50))


def test_no_landings_gives_null_statistics() -> None:
    s = summarise([TrialResult(0, 0, "aborted", "link lost")])
    assert s["landed"] == 0 and s["error_m"]["mean"] is None and s["x_m"]["std"] is None
    assert check_goal(s)  # missed


def test_goal_check_names_what_is_missed() -> None:
    good = [landed(i, 0.005 * ((-1) ** i), 0.004) for i in range(100)]
    assert check_goal(summarise(good)) == []
    wide = [landed(i, 0.03 * ((-1) ** i), 0.0) for i in range(100)]
    misses = check_goal(summarise(wide))
    assert len(misses) == 1 and misses[0].startswith("x std 3.00 cm")
    one_abort = [*good[:99], TrialResult(99, 99, "aborted", "timeout")]
    assert any(m.startswith("landed 99/100") for m in check_goal(summarise(one_abort)))
    assert check_goal(summarise(one_abort), Goal(min_landed_fraction=0.99)) == []


def test_table_lists_trials_and_summary_rows() -> None:
    results = [*thesis_results(), TrialResult(5, 5, "aborted", "marker not found")]
    text = format_table(results, thesis={"mean_x_y_yaw": [0.12, 0.04, -0.708],
                                         "std_x_y_yaw": [5.644, 5.438, 5.301]})  # fmt: skip
    lines = text.splitlines()
    assert any(line.split()[:3] == ["1", "7.30", "-7.10"] for line in lines)
    assert any("aborted: marker not found" in line for line in lines)
    sigma = next(line for line in lines if line.strip().startswith("sigma")).split()
    assert float(sigma[2]) == pytest.approx(5.44, abs=0.01)
    assert "thesis 5.6" in text
    short = format_table(results, max_rows=2)
    assert "(4 more trials)" in short


def test_result_round_trips_through_json() -> None:
    r = TrialResult(3, 9, "aborted", "x", spec={"distance_m": 1.2})
    d = json.loads(json.dumps(r.as_dict(), allow_nan=False))
    back = TrialResult.from_dict(d)
    assert back.index == 3 and back.outcome == "aborted" and math.isnan(back.error_m)
    assert back.spec == {"distance_m": 1.2}
    with pytest.raises(ValueError, match="outcome"):
        TrialResult(0, 0, "flew away", "")


def test_trials_are_seeded_per_index_and_within_ranges() -> None:
    a = generate_trials(10, seed=1)
    b = generate_trials(30, seed=1)
    assert a == b[:10]  # trial i does not depend on how many are run
    assert generate_trials(3, seed=2) != generate_trials(3, seed=1)
    r = TrialRanges()
    for t in b:
        assert r.distance_m[0] <= t.distance_m <= r.distance_m[1]
        assert r.angle_deg[0] <= t.angle_deg <= r.angle_deg[1]
        assert r.lateral_offset_m[0] <= t.lateral_offset_m <= r.lateral_offset_m[1]
        assert r.yaw_offset_deg[0] <= t.yaw_offset_deg <= r.yaw_offset_deg[1]
    angles = [t.angle_deg for t in b]
    assert min(angles) < -15.0 and max(angles) > 15.0  # both sides of the marker axis
    with pytest.raises(ValueError, match="trials"):
        generate_trials(0, seed=1)
    with pytest.raises(ValueError, match="seed"):
        make_trial(0, -1)
    with pytest.raises(ValueError, match=r"ranges\.distance_m"):
        TrialRanges(distance_m=(2.0, 1.0))


def test_start_pose_faces_the_marker() -> None:
    t = thesis_trial()
    x, y, yaw = t.start_pose_W()
    assert math.hypot(x, y) == pytest.approx(1.5)
    assert math.degrees(math.atan2(y, x)) == pytest.approx(30.0)
    # body x axis along the direction to the marker's foot point
    assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((-x / 1.5, -y / 1.5))
    shifted = make_trial(4, 1)
    sx, sy, _ = shifted.start_pose_W()
    assert math.hypot(sx, sy) == pytest.approx(
        math.hypot(shifted.distance_m, shifted.lateral_offset_m)
    )


def test_diagrams_are_written(tmp_path: Path) -> None:
    results = [*thesis_results(), TrialResult(5, 5, "aborted", "lost"), landed(6, 0.2, 0.0)]
    png = landing_diagram(results, tmp_path / "landing.png")
    assert png.read_bytes()[:8] == PNG_MAGIC
    sweep = [{"values": {"rate_limit_hz": hz}, "summary": summarise(thesis_results())}
             for hz in (5.0, 10.0, 30.0)]  # fmt: skip
    png2 = sweep_plot(sweep, tmp_path / "sweep.png", keys=["rate_limit_hz"], log_x=True,
                      reference=(10.0, "thesis ~10 Hz"))  # fmt: skip
    assert png2.read_bytes()[:8] == PNG_MAGIC
    # a grid: one line per value of the second key, the first key's values not numbers
    grid = [{"values": {"marker.dictionary": d, "camera.frame_rate_hz": fps},
             "summary": summarise(thesis_results())}
            for d in ("DICT_4X4_50", "DICT_ARUCO_MIP_36H12") for fps in (15, 30)]  # fmt: skip
    keys = ["marker.dictionary", "camera.frame_rate_hz"]
    png3 = sweep_plot(grid, tmp_path / "grid.png", keys=keys)
    assert png3.read_bytes()[:8] == PNG_MAGIC
    # one point, the reference off the axis: still drawn (and no layout warning)
    one = sweep_plot(sweep[2:], tmp_path / "one.png", keys=["rate_limit_hz"], log_x=True,
                     reference=(1.0, "far left"))  # fmt: skip
    assert one.read_bytes()[:8] == PNG_MAGIC
    # a value that is no limit (`--sweep control.integrate_max_speed_mps=0.05,inf`): in order
    limits = [{"values": {"control.integrate_max_speed_mps": v},
               "summary": summarise(thesis_results())} for v in (math.inf, 0.05)]  # fmt: skip
    png4 = sweep_plot(limits, tmp_path / "inf.png", keys=["control.integrate_max_speed_mps"],
                      log_x=True)  # fmt: skip
    assert png4.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(ValueError, match="sweep"):
        sweep_plot([], tmp_path / "none.png", keys=["rate_limit_hz"])


def test_rates_and_options_are_checked() -> None:
    assert rate_axis("5, 10,20").values == (5.0, 10.0, 20.0)
    with pytest.raises(ValueError, match="not a number"):
        rate_axis("5,ten")
    with pytest.raises(ValueError, match="twice"):
        rate_axis("5,5")
    with pytest.raises(ValueError, match="out of range"):
        rate_axis("0.1")
    with pytest.raises(ValueError, match="backend"):
        EvalOptions(backend="c++")
    with pytest.raises(ValueError, match="rate_limit_hz"):
        EvalOptions(rate_limit_hz=0.0)


def test_the_table_shows_the_wind_estimate_when_the_trials_carry_one() -> None:
    calm = [TrialResult(0, 0, "landed", "", x_m=0.0, y_m=0.0, error_m=0.0)]
    assert "wind estimate" not in format_table(calm)
    windy = [
        TrialResult(
            i, 0, "landed", "", error_m=0.01, wind_vx_M_mps=0.03 * i, wind_vy_M_mps=0.04 * i
        )
        for i in (1, 2, 3)
    ]
    line = next(ln for ln in format_table(windy).splitlines() if "wind estimate" in ln)
    assert "p50 10.0 cm/s, max 15.0 cm/s" in line
    back = TrialResult.from_dict(windy[2].as_dict())
    assert (back.wind_vx_M_mps, back.wind_vy_M_mps) == pytest.approx((0.09, 0.12))
