"""Trials on a Dask cluster started by the test (a scheduler and two workers, each its own
process): the same results as this process flies for the same seeds, bit for bit with a fixed
processing time (a route's too); a worker killed mid-evaluation loses no trial and counts none
twice."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")

from cfvision.cli import main
from cfvision.evaluation.dask_engine import DaskEngine
from cfvision.evaluation.runner import EvalOptions, run_trials
from cfvision.evaluation.stats import TrialResult
from cfvision.evaluation.trials import generate_trials

# A near start, so that each trial is a short flight.
NEAR = """
name = "near"
[start]
x_m = 0.8
y_m = 0.05
yaw_deg = 180.0
"""
SCHEDULER = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--no-dashboard"]
WORKER = [sys.executable, "-m", "distributed.cli.dask_worker", "--no-dashboard", "--no-nanny"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def stop(self) -> None:
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait(10)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = subprocess.DEVNULL
    host = ["--host", "127.0.0.1"]
    scheduler = subprocess.Popen(
        [*SCHEDULER, *host, "--port", str(port)], stdout=quiet, stderr=quiet
    )
    c = Cluster(address, scheduler)
    try:
        for name in ("w1", "w2"):
            one = ["--nworkers", "1", "--nthreads", "1", "--name", name]
            c.workers.append(subprocess.Popen([*WORKER, address, *one], stdout=quiet, stderr=quiet))
        with DaskEngine(address) as engine:
            deadline = time.monotonic() + 60.0
            while engine.workers() < 2:
                assert time.monotonic() < deadline, "the workers never joined"
                time.sleep(0.2)
        yield c
    finally:
        c.stop()


def _options(tmp_path: Path) -> EvalOptions:
    scenario = tmp_path / "near.toml"
    scenario.write_text(NEAR, encoding="utf-8")
    return EvalOptions(
        scenario=str(scenario),
        start="scenario",
        charge_processing=False,
        fixed_processing_s=0.004,
    )


def _comparable(results: list[TrialResult]) -> list[dict[str, Any]]:
    # All but the wall-clock time a trial took where it ran.
    return [{k: v for k, v in r.as_dict().items() if k != "wall_time_s"} for r in results]


def test_a_cluster_flies_the_same_trials_as_this_process(cluster: Cluster, tmp_path: Path) -> None:
    options = _options(tmp_path)
    specs = generate_trials(2, seed=5)
    here = run_trials(specs, options, workers=1)
    with DaskEngine(cluster.address) as engine:
        there = run_trials(specs, options, engine=engine)
    assert [r.index for r in there] == [0, 1]
    assert _comparable(there) == _comparable(here)
    assert any(r.landed for r in here)


def test_a_cluster_flies_a_route_as_this_process_does(cluster: Cluster, tmp_path: Path) -> None:
    """`--mission` on the cluster: the route travels in the options, the waypoints' truth
    comes back in the result (the same code path, runner.run_trial, on the workers)."""
    root = Path(__file__).resolve().parents[2]
    route = tmp_path / "route.toml"
    route.write_text(
        f'map_file = "{root / "missions" / "markers-map.yaml"}"\n'
        "[[waypoints]]\nmarker = 7\noffset_m = 0.5\nheight_m = 0.35\nhold_s = 0.0\n"
        "[land_at]\nmarker = 24\n",
        encoding="utf-8",
    )
    options = EvalOptions(
        scenario=str(root / "scenarios" / "markers.toml"),
        mission=str(route),
        charge_processing=False,
        fixed_processing_s=0.004,
    )
    specs = generate_trials(1, seed=4)
    here = run_trials(specs, options, workers=1)
    with DaskEngine(cluster.address) as engine:
        there = run_trials(specs, options, engine=engine)
    assert _comparable(there) == _comparable(here)
    assert there[0].route is not None and there[0].route["waypoints_reached"] == 1


def test_a_lost_worker_loses_no_trial_and_counts_none_twice(
    cluster: Cluster, tmp_path: Path
) -> None:
    options = _options(tmp_path)
    specs = generate_trials(3, seed=6)
    seen: list[int] = []
    victim = cluster.workers[0]

    def on_result(r: TrialResult) -> None:
        seen.append(r.index)
        if len(seen) == 1 and victim.poll() is None:
            os.kill(victim.pid, signal.SIGKILL)  # mid-evaluation: it holds the next trial

    with DaskEngine(cluster.address) as engine:
        results = run_trials(specs, options, on_result=on_result, engine=engine)
        assert engine.workers() == 1
    assert victim.poll() is not None
    assert sorted(seen) == [0, 1, 2] and [r.index for r in results] == [0, 1, 2]
    assert _comparable(results) == _comparable(run_trials(specs, options, workers=1))


def test_eval_on_the_cluster_names_it_in_its_provenance(
    cluster: Cluster, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if sum(w.poll() is None for w in cluster.workers) == 0:
        pytest.skip("no worker left")
    scenario = tmp_path / "near.toml"
    scenario.write_text(NEAR, encoding="utf-8")
    argv = ["eval", "--engine", "dask", "--address", cluster.address, "--trials", "2",
            "--seed", "3", "--scenario", str(scenario), "--start", "scenario",
            "--fixed-processing-ms", "4", "--json", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["provenance"]["engine"] == f"dask {cluster.address}"
    assert out["trials"] == 2


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--address", "tcp://127.0.0.1:1"], "--address: only with --engine dask"),
        (["--engine", "dask", "--address", "127.0.0.1:1"], "expected tcp://HOST:PORT"),
        (["--engine", "dask", "--address", "tcp://127.0.0.1:1"], "cannot reach the scheduler"),
    ],
)
def test_bad_engine_arguments_are_refused(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "--trials", "1", "--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err
