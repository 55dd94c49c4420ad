"""The simulator in its own process for real-time flights: gone after every ending (a stop, an
exception, a killed flight), a simulator that dies in flight taken as the link and camera lost
(the mission's fault path, not a hang), and a flight over the new path graded by the
simulator's own ground truth."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from cfvision.flights import realtime
from cfvision.flights.realtime import FlightOptions, SimRig, fly
from cfvision.flights.sim_process import SimProcess, SimProcessGoneError
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario

pytestmark = [pytest.mark.sim]

GONE_WITHIN_S = 10.0
MISSION_TIMEOUT_S = 60.0
AIRBORNE_Z_M = 0.2
TOLERANCE_M = 0.05


def gone(pid: int) -> bool:
    """No such process, or only its zombie left (a container's init may not reap orphans)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_gone(pid: int) -> bool:
    deadline = time.monotonic() + GONE_WITHIN_S
    while time.monotonic() < deadline:
        if gone(pid):
            return True
        time.sleep(0.05)
    return False


def test_a_stopped_simulator_s_process_is_gone_and_its_truth_stays_readable() -> None:
    sim = SimProcess(Scenario(), seed=3)
    sim.start()
    assert sim.pid is not None and not gone(sim.pid)
    assert sim.uri.startswith("udp://127.0.0.1:")
    deadline = time.monotonic() + 30.0
    while (before := sim.truth()).t_s < 0.1 and time.monotonic() < deadline:
        time.sleep(0.02)  # a busy machine: until the world has stepped a while
    assert before.on_ground and before.z_m == 0.0 and before.t_s >= 0.1
    report = sim.stop()
    assert gone(sim.pid) and sim.exit_code == 0
    assert sim.truth().t_s >= before.t_s  # the last truth, from the child's report
    assert report["supervisor"]  # the firmware's supervisor states, as it went through them
    with pytest.raises(SimProcessGoneError):
        sim.request("truth")
    sim.close()


def test_the_simulator_s_process_dies_with_a_killed_flight_process(tmp_path: Path) -> None:
    script = tmp_path / "owner.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys, time
            from cfvision.flights.sim_process import SimProcess
            from cfvision.sim.world.scenario import Scenario
            sim = SimProcess(Scenario())
            sim.start()
            print(sim.pid, flush=True)
            time.sleep(120)
            """
        ),
        encoding="utf-8",
    )
    owner = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert owner.stdout is not None
        child = int(owner.stdout.readline())
        assert not gone(child)
        owner.send_signal(signal.SIGKILL)  # no clean-up of its own runs
        owner.wait(10.0)
        assert wait_gone(child), "the simulator outlived the flight's process"
    finally:
        if owner.poll() is None:
            owner.kill()
            owner.wait()
        owner.stdout.close()  # type: ignore[union-attr]


class _StopError(Exception):
    pass


def test_an_exception_in_the_flight_ends_the_simulator_s_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rigs: list[SimRig] = []

    def detector(config: object, calibration: object, backend: str) -> None:
        raise _StopError

    monkeypatch.setattr(realtime, "VisionDetector", detector)
    with pytest.raises(_StopError):
        fly(FlightOptions(log_dir=tmp_path / "log", on_sim_start=rigs.append))
    (rig,) = rigs
    assert rig.sim.pid is not None and gone(rig.sim.pid)


def _when_airborne(rig: SimRig, then: object) -> None:
    def watch() -> None:
        deadline = time.monotonic() + 2 * MISSION_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                truth = rig.sim.truth()
            except SimProcessGoneError:
                return
            if not truth.on_ground and truth.z_m >= AIRBORNE_Z_M:
                then()  # type: ignore[operator]
                return
            time.sleep(0.01)

    threading.Thread(target=watch, daemon=True).start()


@pytest.mark.slow
def test_a_simulator_that_dies_in_flight_is_the_link_and_camera_lost(tmp_path: Path) -> None:
    rigs: list[SimRig] = []

    def kill_it(rig: SimRig) -> None:
        rigs.append(rig)
        assert rig.sim.pid is not None
        _when_airborne(rig, lambda: os.kill(rig.sim.pid, signal.SIGKILL))  # type: ignore[arg-type]

    t0 = time.monotonic()
    out = fly(
        FlightOptions(
            log_dir=tmp_path,
            config=load_config().replace("flight", mission_timeout_s=MISSION_TIMEOUT_S),
            on_sim_start=kill_it,
        )
    )
    summary, result = out["json"], out["result"]
    (rig,) = rigs
    assert summary["took_off"], summary
    assert summary["outcome"] in ("aborted", "crashed"), summary
    assert summary["reason"].startswith(("link lost", "camera")), summary["reason"]
    # it ended on its own fault path, well before the mission's timeout
    assert time.monotonic() - t0 < MISSION_TIMEOUT_S
    assert result.log_rows > 0
    assert rig.sim.exit_code == -signal.SIGKILL
    assert "simulator" in summary["sim"]["truth"]["error"]
    assert summary["landing"] is None


@pytest.mark.slow
def test_a_flight_over_the_video_ring_lands_where_the_simulator_says(tmp_path: Path) -> None:
    rigs: list[SimRig] = []
    out = fly(
        FlightOptions(
            log_dir=tmp_path,
            config=load_config().replace("flight", mission_timeout_s=MISSION_TIMEOUT_S),
            on_sim_start=rigs.append,
        )
    )
    summary = out["json"]
    (rig,) = rigs
    assert summary["outcome"] == "landed", summary
    # graded by the child's ground truth: where the vehicle rests, from the landing spot
    rest = rig.sim.truth()
    assert rest.on_ground
    tx, ty = rig.target_xy_m
    landing = summary["landing"]
    assert landing["x_m"] == pytest.approx(rest.x_m - tx, abs=1e-6)
    assert landing["y_m"] == pytest.approx(rest.y_m - ty, abs=1e-6)
    assert landing["error_m"] == pytest.approx(math.hypot(rest.x_m - tx, rest.y_m - ty), abs=1e-6)
    assert landing["error_m"] < TOLERANCE_M
    assert summary["sim"]["truth"]["on_ground"] and not summary["sim"]["truth"]["crashed"]
    # the frames the mission counted came over the ring, none counted twice
    ring, frames = summary["sim"]["transport"], summary["frames"]
    process = summary["sim"]["process"]
    assert frames["processed"] <= frames["received"] <= ring["read"]
    assert ring["read"] + ring["dropped"] <= ring["written"] <= process["camera"]["rendered"]
    assert process["exit_code"] == 0 and rig.sim.pid is not None and gone(rig.sim.pid)


@pytest.mark.slow
def test_a_terminal_s_ctrl_c_lands_the_flight_and_not_the_simulator(tmp_path: Path) -> None:
    """A terminal sends Ctrl-C to its whole foreground process group: the flight lands on it
    while the simulated vehicle, in a session of its own, flies on to the touchdown."""
    from tests.flights.test_fly_endings import (
        AIRBORNE_STATES,
        GENTLE_TOUCHDOWN_MPS,
        finish,
        start_flight,
        wait_for_state,
    )

    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir, start_new_session=True)  # a terminal's job
    wait_for_state(proc, log_dir, AIRBORNE_STATES)
    os.killpg(proc.pid, signal.SIGINT)
    code, summary, err = finish(proc)
    assert code == 1 and summary["ending"] == "landed_early", (summary, err)
    assert summary["signals"] == ["SIGINT"]
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"], truth
    assert 0.0 < truth["touchdown_vertical_mps"] < GENTLE_TOUCHDOWN_MPS, truth
    process = summary["sim"]["process"]
    assert process["exit_code"] == 0 and gone(process["pid"])


def test_a_file_size_limit_too_small_for_the_ring_is_one_line_naming_the_way_out(
    tmp_path: Path,
) -> None:
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    log_dir = tmp_path / "log"
    proc = subprocess.run(
        [sys.executable, "-m", "cfvision.cli", "fly", "--json", "--log-dir", str(log_dir)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "video ring" in lines[0] and "--sim-in-process" in lines[0], lines
    assert not log_dir.exists()  # nothing flew, nothing left behind
