"""`cfvision sim`: serves cflib on the port it prints, stops cleanly on Ctrl-C."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import cflib.crtp
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

pytestmark = pytest.mark.sim


def test_sim_command_serves_until_interrupted() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "cfvision.cli", "sim", "--port", "0", "--status-every", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        match = re.search(r"udp://127\.0\.0\.1:(\d+)", line)
        assert match, line
        cflib.crtp.init_drivers()
        with SyncCrazyflie(match.group(0), cf=Crazyflie()) as scf:
            scf.wait_for_params()
            assert scf.cf.param.get_value("deck.bcFlow2") == "1"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped" in out


def test_sim_command_refuses_a_bad_scenario(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[start]\nx_m = 'far'\n", encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "cfvision.cli", "sim", "--port", "0", "--scenario", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "scenario.start.x_m" in result.stderr
