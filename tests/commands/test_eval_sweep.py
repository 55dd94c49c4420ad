"""`cfvision eval --sweep`: a grid over a mission key and a scenario key whose values reach the
simulated flights, its JSON and files, the provenance of every eval, and bad sweeps refused
before any trial. Short trials only: the mission times out before it approaches."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

import cfvision
from cfvision import cli
from cfvision.commands import eval as eval_command
from cfvision.evaluation.overrides import mission_config, scenario, with_value
from cfvision.evaluation.provenance import git_state, jsonable
from cfvision.evaluation.sweep import grid, point_options, resolve_key, split_sweep

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {"trials", "landed", "aborted", "crashed", "within_5cm", "within_10cm",
                "error_m", "x_m", "y_m", "yaw_deg", "time_to_land_s"}  # fmt: skip
PROVENANCE_KEYS = {"cfvision_version", "git_commit", "git_dirty", "command_line", "argv",
                   "engine", "workers", "seed", "trial_seeds", "config", "scenario",
                   "sweep", "mission", "cycles"}  # fmt: skip
QUICK = ["--trials", "1", "--seed", "2", "--workers", "1", "--fixed-processing-ms", "3"]


def main(argv: list[str]) -> int:
    return cli.main(["eval", *argv])


def test_grid_of_a_mission_key_and_a_scenario_key_reaches_the_flights(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """2 x 2 points of the same trial: each flight timed out at its own mission timeout
    (the simulator's clock says so) and ran at its own camera frame rate."""
    out = tmp_path / "grid"
    args = [*QUICK, "--sweep", "flight.mission_timeout_s=5,7",
            "--sweep", "camera.frame_rate_hz=15,30", "--json", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    keys = ["flight.mission_timeout_s", "camera.frame_rate_hz"]
    assert doc["keys"] == keys
    assert [(a["target"], a["values"]) for a in doc["axes"]] == [
        ("config", [5, 7]),
        ("scenario", [15, 30]),
    ]
    values = [tuple(e["values"][k] for k in keys) for e in doc["sweep"]]
    assert values == [(5, 15), (5, 30), (7, 15), (7, 30)]  # the first key slowest
    for e in doc["sweep"]:
        assert set(e["summary"]) == SUMMARY_KEYS and e["summary"]["trials"] == 1
        assert "rate_hz" not in e  # only a loop-rate sweep has it
    assert json.loads((out / "sweep.json").read_text(encoding="utf-8")) == doc
    per_point = json.loads((out / "sweep_trials.json").read_text(encoding="utf-8"))
    assert [p["values"] for p in per_point] == [e["values"] for e in doc["sweep"]]
    sim_time = {}
    for p in per_point:
        (trial,) = p["trials"]
        timeout, fps = p["values"]["flight.mission_timeout_s"], p["values"]["camera.frame_rate_hz"]
        assert trial["spec"] == per_point[0]["trials"][0]["spec"]  # the same trial everywhere
        assert trial["outcome"] == "aborted" and f"mission timeout: {timeout} s" in trial["reason"]
        assert trial["rate_hz_mean"] == pytest.approx(fps, rel=0.03)
        # simulated time: the timeout, then the landing; never the other point's timeout
        assert timeout < trial["sim_time_s"] < timeout + 4.0
        sim_time[timeout, fps] = trial["sim_time_s"]
    for fps in (15, 30):
        assert sim_time[7, fps] - sim_time[5, fps] == pytest.approx(2.0, abs=0.2)
    prov = doc["provenance"]
    assert set(prov) == PROVENANCE_KEYS
    assert [a["key"] for a in prov["sweep"]] == keys
    # the base inputs: the defaults, with the sweep's keys set only per point
    assert prov["config"]["flight"]["mission_timeout_s"] == 120.0
    assert prov["scenario"]["camera"]["frame_rate_hz"] == 30.0
    table = (out / "sweep.txt").read_text(encoding="utf-8")
    rows = [line for line in table.splitlines() if re.match(r"\s+[57]\s+(15|30)\s", line)]
    assert len(rows) == 4 and all(" 0% " in row for row in rows)  # none landed: timed out
    assert (out / "sweep.png").read_bytes()[:8] == PNG_MAGIC
    landings = sorted(p.name for p in out.glob("landing_*.png"))
    assert landings[0] == "landing_flight.mission_timeout_s=5_camera.frame_rate_hz=15.png"
    assert len(landings) == 4


def test_every_eval_records_its_provenance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "short.toml"
    config.write_text("[flight]\nmission_timeout_s = 5.0\n", encoding="utf-8")
    args = [*QUICK, "--config", str(config), "--json", "--out", str(tmp_path / "run")]
    assert main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "run" / "summary.json").read_text(encoding="utf-8"))
    assert set(printed) == SUMMARY_KEYS | {"goal", "provenance"}
    prov = printed["provenance"]
    assert saved["provenance"] == prov and saved["meta"]["seed"] == 2
    assert set(prov) == PROVENANCE_KEYS
    assert prov["argv"] == ["eval", *args]
    assert prov["command_line"].startswith("cfvision eval --trials 1 --seed 2")
    assert (prov["engine"], prov["workers"], prov["seed"]) == ("in process", 1, 2)
    trials = json.loads((tmp_path / "run" / "trials.json").read_text(encoding="utf-8"))
    assert prov["trial_seeds"] == [t["seed"] for t in trials]
    assert prov["config"]["flight"]["mission_timeout_s"] == 5.0
    assert "flight.mission_timeout_s" in prov["config"]["explicit"]
    assert prov["scenario"]["name"] == "thesis" and prov["sweep"] == []
    assert prov["mission"] is None and prov["cycles"] == 1  # a plain landing: no route, once
    assert prov["cfvision_version"] == cfvision.__version__
    commit, _ = git_state()
    assert prov["git_commit"] == commit


def test_the_git_commit_only_from_a_checkout(tmp_path: Path) -> None:
    here = Path(__file__).resolve().parents[2] / "python" / "cfvision"
    head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=False)  # fmt: skip
    if head.returncode == 0:
        assert git_state(here)[0] == head.stdout.strip()
    # a folder that is no checkout, and a package folder inside a repository that does not
    # track it (a venv under a project): no commit, no failure
    assert git_state(tmp_path) == (None, None)
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("", encoding="utf-8")
    assert git_state(tmp_path / "pkg") == (None, None)


def test_git_absent_is_no_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "")
    assert git_state() == (None, None)


def test_provenance_dicts_are_json() -> None:
    doc = jsonable({"inf": float("inf"), "keys": frozenset({"b", "a"}), "p": Path("x/y")})
    assert doc == {"inf": "inf", "keys": ["a", "b"], "p": "x/y"}
    json.dumps(jsonable(scenario(None)), allow_nan=False)
    json.dumps(jsonable(mission_config(None)), allow_nan=False)


def test_keys_resolve_to_their_file() -> None:
    assert resolve_key("approach.standoff_m") == ("config", "approach.standoff_m")
    assert resolve_key("control.forward_kp") == ("config", "control.forward_kp")
    assert resolve_key("camera.frame_rate_hz") == ("scenario", "camera.frame_rate_hz")
    assert resolve_key("marker.length_m") == ("config", "marker.length_m")
    assert resolve_key("marker.size_m") == ("scenario", "marker.size_m")
    assert resolve_key("scenario.marker.id") == ("scenario", "marker.id")
    assert resolve_key("config.marker.id") == ("config", "marker.id")
    assert resolve_key("physics_rate_hz") == ("scenario", "physics_rate_hz")
    assert resolve_key("rate_limit_hz") == ("eval", "rate_limit_hz")
    assert split_sweep("a.b = 1, 2.5,true, x ,'y'") == ("a.b", [1, 2.5, True, "x", "y"])
    assert split_sweep("a.b=2024-01-01,inf") == ("a.b", ["2024-01-01", float("inf")])


def test_overrides_go_through_the_files_readers(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('name = "mine"\n[camera]\nframe_rate_hz = 60\n', encoding="utf-8")
    s = scenario(path, [("vehicle.max_speed_xy_mps", 0.5)])
    assert (s.name, s.camera.frame_rate_hz, s.vehicle.max_speed_xy_mps) == ("mine", 60, 0.5)
    assert s.source_dir == tmp_path
    c = mission_config(None, [("approach.standoff_m", 0.2), ("control.forward_kp", 2.0)])
    assert c.approach.standoff_m == 0.2 and c.control["forward_kp"] == 2.0
    assert "approach.standoff_m" in c.explicit
    with pytest.raises(ValueError, match=r"is a value, not a table"):
        with_value({"name": "x"}, "name.y", 1)


def test_sweep_rate_is_the_rate_limit_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--sweep-rate is --sweep rate_limit_hz: the same point options, the loop-rate study's
    own fields kept; both together are refused."""
    config = tmp_path / "x.toml"
    config.write_text("[flight]\nmission_timeout_s = 5.0\n", encoding="utf-8")
    args = [*QUICK, "--config", str(config), "--json"]
    parser = cli.build_parser()
    plans = [
        eval_command.validate(parser.parse_args(["eval", *args, *sweep]))
        for sweep in (["--sweep-rate", "15,20"], ["--sweep", "rate_limit_hz=15,20"])
    ]
    points = [[point_options(p.options, p.axes, point) for point in grid(p.axes)] for p in plans]
    assert points[0] == points[1]
    assert [o.rate_limit_hz for o in points[0]] == [15.0, 20.0]
    assert main([*args, "--sweep-rate", "15", "--out", str(tmp_path / "flag")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["thesis_rate_hz"] == 10.0 and doc["keys"] == ["rate_limit_hz"]
    (entry,) = doc["sweep"]
    assert entry["rate_hz"] == 15.0 and entry["values"] == {"rate_limit_hz": 15.0}
    assert set(entry["summary"]) == SUMMARY_KEYS
    assert (tmp_path / "flag" / "landing_15hz.png").is_file()
    both = [*args, "--sweep-rate", "15", "--sweep", "rate_limit_hz=10", "--out", str(tmp_path)]
    assert main(both) == 2
    assert "swept twice" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        (["--sweep", "approach.nokey=1"], "approach.nokey: unknown key; known keys:"),
        (["--sweep", "nosection.x=1"], "nosection: unknown section"),
        (["--sweep", "vehicle.nokey=1"], "scenario.vehicle.nokey: unknown key"),
        (["--sweep", "marker.id=1,2"], "write config.marker.id or scenario.marker.id"),
        (["--sweep", "approach.standoff_m=0.1,abc"], "approach.standoff_m: expected a number"),
        (["--sweep", "approach.standoff_m=5"], "approach.standoff_m: 5.0 is out of range"),
        (["--sweep", "camera.frame_rate_hz=0"], "scenario.camera.frame_rate_hz: must be in"),
        (["--sweep", "approach.standoff_m="], "approach.standoff_m: no values given"),
        (["--sweep", "approach.standoff_m=0.1,,0.2"], "an empty value"),
        (["--sweep", "approach.standoff_m=0.1,0.1"], "0.1 given twice"),
        (["--sweep", "standoff"], "expected KEY=VALUE,VALUE,..."),
        (["--sweep", "start.x_m=1.0,1.2"], "every trial draws its own"),
        (["--sweep", "rate_limit_hz=2000"], "rate_limit_hz: 2000 Hz is out of range"),
        # each value is fine alone, one combination is not (safety.min_forward_m < 0.2 + 0.1)
        (["--sweep", "approach.standoff_m=0.3,0.1", "--sweep", "safety.min_forward_m=0.22"],
         "--sweep approach.standoff_m = 0.1, safety.min_forward_m = 0.22 (with the defaults)"),
        (["--sweep", "a.b=1", "--sweep", "a.b=2"], "a: unknown section"),
        (["--sweep", "search.timeout_s=5", "--sweep", "config.search.timeout_s=6"],
         "swept twice"),
        (["--trials", "60000", "--sweep", "search.timeout_s=5,6"], "at most 100000"),
    ],
)  # fmt: skip
def test_bad_sweeps_are_refused_before_any_trial(
    sweep: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    assert main([*sweep, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
