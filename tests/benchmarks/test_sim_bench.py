"""`cfvision bench --only sim`: one lockstep trial per backend, timed by stage. Speeds are
measured, not asserted; the report's shape, the shares and the unwrapping are."""

from __future__ import annotations

import argparse
import itertools
import json

import pytest

from cfvision.benchmarks import sim as sim_bench
from cfvision.commands import bench as bench_command

FIELDS = {
    "outcome", "sim_s", "wall_s", "setup_s", "flight_wall_s", "sim_s_per_wall_s",
    "frames_rendered", "frames_per_s", "stage_s", "stage_share", "cpu_s", "sim_s_per_cpu_s",
}  # fmt: skip


def _originals() -> list[tuple[type, str, object]]:
    return [(owner, name, owner.__dict__[name]) for owner, name, _ in sim_bench._stage_methods()]


def test_bench_only_sim_json(capsys: pytest.CaptureFixture[str]) -> None:
    before = _originals()
    parser = argparse.ArgumentParser()
    bench_command.add_arguments(parser)
    assert bench_command.run(parser.parse_args(["--only", "sim", "--quick", "--json"])) == 0
    report = json.loads(capsys.readouterr().out)
    sim = report["sim"]
    assert sim["scenario"] == "thesis"
    assert sim["mission_timeout_s"] == sim_bench.QUICK_MISSION_TIMEOUT_S
    for backend in ("rust", "python", sim_bench.TWIN_RENDER):
        entry = sim[backend]
        assert set(entry) == FIELDS
        assert entry["sim_s_per_wall_s"] > 0.0
        assert entry["cpu_s"] > 0.0 and entry["sim_s_per_cpu_s"] == pytest.approx(
            entry["sim_s"] / entry["cpu_s"]
        )
        assert entry["frames_rendered"] > 0 and entry["frames_per_s"] > 0.0
        assert 0.0 < entry["setup_s"] < entry["wall_s"]
        assert set(entry["stage_share"]) == set(sim_bench.STAGES)
        assert all(share > 0.0 for share in entry["stage_share"].values())
        assert sum(entry["stage_share"].values()) == pytest.approx(1.0, abs=0.05)
    # the same seed and no processing charge: both backends fly the same simulated flight
    assert sim["rust"]["sim_s"] == sim["python"]["sim_s"]
    assert sim["rust"]["frames_rendered"] == sim["python"]["frames_rendered"]
    # the wrapping leaves no trace
    assert [(o, n, o.__dict__[n]) for o, n, _ in sim_bench._stage_methods()] == before


def test_wrapping_is_undone_when_the_trial_fails() -> None:
    before = _originals()
    timer = sim_bench.StageTimer()
    with pytest.raises(RuntimeError), sim_bench.timed_stages(timer):
        owner, name, _ = before[0]
        assert owner.__dict__[name] is not before[0][2]
        raise RuntimeError("trial failed")
    assert _originals() == before


def test_stage_timer_charges_exclusive_time() -> None:
    ticks = itertools.count()
    timer = sim_bench.StageTimer(counter=lambda: float(next(ticks)))
    timer.enter("mission")  # t 0
    timer.enter("render")  # t 1: mission charged 1
    timer.leave()  # t 2: render charged 1
    timer.enter("physics")  # t 3: mission charged 1 more
    timer.enter("render")  # t 4: physics charged 1
    timer.leave()  # t 5: render 1 more
    timer.leave()  # t 6: physics 1 more
    timer.leave()  # t 7: mission 1 more
    assert timer.seconds == {
        "physics": 2.0, "render": 2.0, "detection": 0.0, "core": 0.0, "mission": 3.0,
    }  # fmt: skip
    assert timer.calls["render"] == 2 and timer.first_entry["mission"] == 0.0
