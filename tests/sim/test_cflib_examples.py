"""cflib's own examples, unmodified (tests/sim/cflib_examples, GPLv3), run against the simulated
Crazyflie as a user runs them against a real one: `CFLIB_URI=udp://...`, no other change.

Each example passes when it exits cleanly (or, for those that run until Ctrl-C, prints what it
is for and stops on SIGINT), prints no traceback, and, for those that fly, the simulator's
ground truth saw it take off and come down on the floor without a crash."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from cfvision.sim.drivers.simulator import Simulator
from tests.helpers.sim_fixtures import running_simulator

pytestmark = [pytest.mark.sim, pytest.mark.slow]

EXAMPLES = Path(__file__).parent / "cflib_examples"
# cflib scans udp 19850..19859; radio/scan.py finds the simulator only there.
SCAN_PORT = 19850
# Height the ground truth must pass for a flying example to count as having flown.
FLEW_ABOVE_M = 0.15

_PARAM_FILE = """\
params:
  pid_attitude.roll_kp:
    default_value: 250.0
    is_stored: true
    stored_value: 200.0
type: persistent_param_state
version: '1'
"""


@dataclass(frozen=True)
class Example:
    path: str
    expect: str = ""  # a regular expression the output must match
    flies: bool = False
    endless: bool = False  # runs until Ctrl-C: interrupted after `run_s`
    run_s: float = 8.0
    stdin: str = ""
    args: tuple[str, ...] = ()
    port: int = 0


CASES = (
    Example("autonomy/autonomous_sequence.py", r"pos: \(", flies=True),
    Example("autonomy/autonomous_sequence_high_level.py", flies=True),
    Example("autonomy/autonomous_sequence_high_level_compressed.py", flies=True),
    Example("autonomy/full_state_setpoint_demo.py", r"land", flies=True),
    Example("autonomy/motion_commander_demo.py", r"Doing other work", flies=True),
    Example("autonomy/position_commander_demo.py", flies=True),
    Example("console/console.py", r"Connected", endless=True),
    Example("link_quality/latency.py", r"Latency: \d", endless=True),
    Example("logging/basiclog.py", r"stateEstimate\.z: "),
    Example("logging/basiclog_sync.py", r"'stabilizer\.roll'"),
    Example("memory/read_eeprom.py", r"Found 1 EEPOM\(s\)[\s\S]*Valid     : True"),
    Example("memory/write_eeprom.py", r"Data written, reading back[\s\S]*Valid     : True"),
    Example("memory/read_ow.py", r"Found 1 1-wire memories"),
    Example("memory/write_ow.py", r"Found 1 1-wire memories"),
    Example("memory/erase_ow.py", r"Found 1 1-wire memories", stdin="\n"),
    # The flow deck's driver maps no deck memory, so a real one prints this too.
    Example("memory/read_deck_mem.py", r"No memories to read"),
    Example("motors/ramp.py", r"Disconnected"),
    Example("parameters/basicparam.py", r"stabilizer\.estimator"),
    Example("parameters/persistent_params.py", r"The new state is"),
    Example(
        "parameters/persistent_params_from_file.py", args=("--file", "params.yaml"), run_s=20.0
    ),
    Example("positioning/flowsequence_sync.py", r"success", flies=True),
    Example("positioning/initial_position.py", r"Setting position", flies=True),
    Example("radio/scan.py", rf"udp://127\.0\.0\.1:{SCAN_PORT}", port=SCAN_PORT),
    Example("step-by-step/sbs_connect_log_param.py", r"stabilizer\.estimator set at number"),
    Example("step-by-step/sbs_motion_commander.py", r"stateEstimate\.x", flies=True),
    Example("supervisor/flying_with_supervisor.py", r"landing", flies=True),
    Example("supervisor/reading_supervisor.py", r"[Ss]upervisor", endless=True),
)


class Watch:
    """Samples the simulator's ground truth while an example runs."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.max_z_m = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.max_z_m = max(self.max_z_m, self.sim.truth().z_m)

    def __enter__(self) -> Watch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.fixture
def workdir(tmp_path: Path) -> Iterator[Path]:
    (tmp_path / "params.yaml").write_text(_PARAM_FILE)
    yield tmp_path


def _run(example: Example, uri: str, cwd: Path) -> tuple[int | str, str]:
    env = dict(os.environ, CFLIB_URI=uri, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, str(EXAMPLES / example.path), *example.args]
    with subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    ) as proc:
        try:
            out, _ = proc.communicate(
                example.stdin, timeout=example.run_s if example.endless else 150
            )
            return proc.returncode, out
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            try:
                out, _ = proc.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
                return "hung after SIGINT", out
            return ("interrupted" if example.endless else "timed out"), out


@pytest.mark.parametrize("example", CASES, ids=[c.path for c in CASES])
def test_cflib_example_runs_unmodified(example: Example, workdir: Path) -> None:
    if example.port and not _port_free(example.port):
        pytest.skip(f"udp port {example.port} is taken on this machine")
    (workdir / "cache").mkdir()  # several examples keep cflib's TOC cache in ./cache
    with running_simulator(seed=7, port=example.port) as sim, Watch(sim) as watch:
        status, out = _run(example, sim.uri, workdir)
        time.sleep(0.2)
        truth = sim.truth()
    tail = "\n".join(out.splitlines()[-15:])
    if example.endless:
        assert status in ("interrupted", 0), f"{status}:\n{tail}"
    else:
        assert status == 0, f"exit {status}:\n{tail}"
    if example.endless:  # Ctrl-C ends these with a KeyboardInterrupt traceback, as on hardware
        out = re.sub(r"Traceback \(most recent call last\):[\s\S]*KeyboardInterrupt\s*$", "", out)
    assert "Traceback" not in out, tail
    if example.expect:
        assert re.search(example.expect, out), f"no {example.expect!r} in:\n{tail}"
    assert not sim.crashed, sim.crash_reason
    if example.flies:
        assert watch.max_z_m > FLEW_ABOVE_M, f"never took off (max z {watch.max_z_m:.2f} m)"
        assert truth.on_ground or truth.z_m < 0.05, f"still in the air: z={truth.z_m:.2f} m"
