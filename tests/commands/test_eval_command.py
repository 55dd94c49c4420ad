"""`cfvision eval` end to end: lockstep trials, its JSON summary, the files it
writes, and the loop-rate sweep. A few short trials only (each is a whole simulated flight)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from cfvision import cli

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {"trials", "landed", "aborted", "crashed", "within_5cm", "within_10cm",
                "error_m", "x_m", "y_m", "yaw_deg", "time_to_land_s"}  # fmt: skip


def main(argv: list[str]) -> int:
    """`cfvision eval ARGV` in this process, through the command line's error handling."""
    return cli.main(["eval", *argv])


def test_one_trial_lands_and_is_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--trials", "1", "--seed", "1", "--workers", "1", "--start", "scenario",
            "--fixed-processing-ms", "3", "--json", "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    # a plain eval adds its goal (tests/test_eval_sweep.py reads SUMMARY_KEYS too)
    assert set(summary) == SUMMARY_KEYS | {"goal", "provenance"}
    assert (summary["trials"], summary["landed"], summary["within_5cm"]) == (1, 1, 1)
    # the thesis scenario's goal, the still-air one (one trial has no spread to hold to it)
    goal = summary["goal"]
    assert (goal["min_within_5cm_fraction"], goal["max_axis_std_m"]) == (0.99, 0.015)
    assert goal["met"] is not bool(goal["misses"])
    assert "trial 0 started" in captured.err and "1/1 done" in captured.err  # progress
    trials = json.loads((tmp_path / "trials.json").read_text(encoding="utf-8"))
    (trial,) = trials
    assert trial["outcome"] == "landed"
    assert summary["error_m"]["mean"] == pytest.approx(trial["error_m"])
    assert summary["x_m"]["mean"] == pytest.approx(trial["x_m"])
    assert trial["error_m"] == pytest.approx(math.hypot(trial["x_m"], trial["y_m"]))
    assert 5.0 < trial["time_to_land_s"] < trial["sim_time_s"]
    # the thesis scenario's own start, with this trial's lighting, noise and drift
    assert trial["spec"]["index"] == 0
    assert trial["rate_hz_mean"] == pytest.approx(30.0, rel=0.02)
    saved = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert saved["meta"]["start"] == "scenario" and saved["trials"] == 1
    table = (tmp_path / "table.txt").read_text(encoding="utf-8")
    assert "sigma" in table and "thesis 5.6" in table
    assert (tmp_path / "landing.png").read_bytes()[:8] == PNG_MAGIC


def test_the_scenarios_goal_is_the_one_checked_and_printed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Two landings held to a scenario's own goal: a loose one they meet, then one no landing
    # can (a spread under a micrometre).
    for std_m, met in ((0.5, True), (1e-6, False)):
        scenario = tmp_path / f"goal-{std_m}.toml"
        scenario.write_text(
            f"[goal]\nmin_within_5cm_fraction = 0.5\nmax_axis_std_m = {std_m}\n", encoding="utf-8"
        )
        args = ["--trials", "2", "--seed", "1", "--workers", "1", "--start", "scenario",
                "--scenario", str(scenario), "--fixed-processing-ms", "3",
                "--out", str(tmp_path / f"out-{std_m}")]  # fmt: skip
        assert main(args) == 0
        out = capsys.readouterr().out
        line = next(line for line in out.splitlines() if line.startswith("goal ("))
        words = f"goal (all land, >= 50 % within 5 cm, std <= {100 * std_m:g} cm per axis): "
        assert line.startswith(words + ("met" if met else "missed: x std"))
        saved = json.loads((tmp_path / f"out-{std_m}" / "summary.json").read_text("utf-8"))
        assert saved["goal"]["met"] is met and saved["goal"]["max_axis_std_m"] == std_m
        assert saved["landed"] == 2


def test_sweep_runs_the_same_trials_at_each_rate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two rates on one short trial (the mission times out and lands before approaching):
    each rate's trials are flown at that loop rate and the sweep is plotted."""
    config = tmp_path / "short.toml"
    config.write_text("[flight]\nmission_timeout_s = 6.0\n", encoding="utf-8")
    out = tmp_path / "sweep"
    args = ["--trials", "1", "--seed", "2", "--workers", "1", "--sweep-rate", "10,30",
            "--config", str(config), "--fixed-processing-ms", "3", "--json",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["thesis_rate_hz"] == 10.0
    assert [e["rate_hz"] for e in doc["sweep"]] == [10.0, 30.0]
    for e in doc["sweep"]:
        assert set(e["summary"]) == SUMMARY_KEYS
        assert e["summary"]["trials"] == 1
    per_rate = json.loads((out / "sweep_trials.json").read_text(encoding="utf-8"))
    assert [entry["rate_hz"] for entry in per_rate] == [10.0, 30.0]
    for entry in per_rate:
        (trial,) = entry["trials"]
        assert trial["outcome"] == "aborted" and "timeout" in trial["reason"]
        assert trial["rate_hz_mean"] == pytest.approx(entry["rate_hz"], rel=0.03)
        assert trial["spec"] == per_rate[0]["trials"][0]["spec"]  # the same trial
    assert (out / "sweep.png").read_bytes()[:8] == PNG_MAGIC
    assert (out / "landing_10hz.png").is_file() and (out / "landing_30hz.png").is_file()


def test_bad_arguments_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--trials", "0", "--out", str(tmp_path)]) == 2
    assert "--trials" in capsys.readouterr().err
    assert main(["--sweep-rate", "5,abc", "--out", str(tmp_path)]) == 2
    assert "'abc' is not a number" in capsys.readouterr().err
    assert main(["--scenario", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert "missing.toml: no such file" in capsys.readouterr().err
