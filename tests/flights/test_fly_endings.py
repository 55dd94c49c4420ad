"""Every way a `cfvision fly` ends is a safe one.

Signals, a missing radio, a bad URI, a log folder that cannot be used and a log that stops
writing mid-flight, each driven through the real command in a subprocess against the built-in
simulator, and judged by the simulator's own ground truth (the summary's `sim.truth`), the exit
code and a one-line stderr.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from cfvision.commands.fly import _human_summary
from cfvision.flightlog.writer import COLUMNS, FlightLogWriter, LogDirError, prepare_log_dir
from cfvision.flights.signals import FlightInterrupt, FlightSignals
from cfvision.mission.config import load_config
from cfvision.mission.states import Mission, State

# Under a second of flight after take-off: enough to be airborne and servoing.
AIRBORNE_STATES = {"search", "align", "lock", "approach", "hold", "research"}
# Bounds for a starved machine: a flight that hangs fails its test instead of the suite.
WAIT_S = 60.0
FLIGHT_TIMEOUT_S = 120.0
# A controlled landing touches down at about 0.2 m/s (the firmware's landing trajectory); a
# vehicle whose motors are cut at hover height (0.3 m) falls at about 2.4 m/s.
GENTLE_TOUCHDOWN_MPS = 0.6


def _env() -> dict[str, str]:
    # No byte-code writes: a file size limit must only meet the flight log.
    return {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "CFVISION_DEBUG": ""}


def _fly_argv(log_dir: Path) -> list[str]:
    return [sys.executable, "-m", "cfvision.cli", "fly", "--json", "--log-dir", str(log_dir)]


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text("[flight]\nmission_timeout_s = 40.0\n", encoding="utf-8")
    return path


def start_flight(tmp_path: Path, log_dir: Path, *args: str, **popen: Any) -> subprocess.Popen[str]:
    argv = [*_fly_argv(log_dir), "--config", str(_config(tmp_path)), *args]
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), **popen
    )


def csv_rows(log_dir: Path) -> list[dict[str, str]]:
    path = log_dir / "flight.csv"
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def wait_for_state(proc: subprocess.Popen[str], log_dir: Path, states: set[str]) -> None:
    """Until the log's newest row is in one of `states` (the log is written as it flies)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        rows = csv_rows(log_dir)
        if rows and rows[-1]["state"] in states:
            return
        time.sleep(0.02)
    proc.kill()
    raise AssertionError(f"the flight never reached {states}")


def finish(proc: subprocess.Popen[str]) -> tuple[int, dict[str, Any], list[str]]:
    out, err = proc.communicate(timeout=FLIGHT_TIMEOUT_S)
    lines = err.splitlines()
    assert "Traceback" not in err, err
    return proc.returncode, json.loads(out), lines


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_land_as_ctrl_c_does(tmp_path: Path, sig: signal.Signals) -> None:
    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir)
    wait_for_state(proc, log_dir, AIRBORNE_STATES)
    proc.send_signal(sig)
    code, summary, err = finish(proc)
    assert code == 1, (summary, err)  # aborted: ended early, on the ground
    assert summary["outcome"] == "aborted" and summary["ending"] == "landed_early"
    assert summary["reason"] == f"interrupted by {sig.name}"
    assert summary["landed"] is True and summary["took_off"] is True
    assert summary["signals"] == [sig.name]
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"], truth
    assert 0.0 < truth["touchdown_vertical_mps"] < GENTLE_TOUCHDOWN_MPS, truth
    # one line: what it does and what a second signal would do
    assert err == [
        f"cfvision fly: {sig.name}: landing; press Ctrl-C again to cut the motors (it drops)"
    ]
    saved = json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))
    assert saved["log"]["complete"] and saved["reason"] == summary["reason"]
    rows = csv_rows(log_dir)
    assert rows[-1]["state"] == "done" and "land" in {r["state"] for r in rows}


@pytest.mark.sim
@pytest.mark.slow
def test_second_ctrl_c_cuts_the_motors(tmp_path: Path) -> None:
    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir)
    wait_for_state(proc, log_dir, AIRBORNE_STATES)
    proc.send_signal(signal.SIGINT)
    wait_for_state(proc, log_dir, {"land"})
    proc.send_signal(signal.SIGINT)
    code, summary, err = finish(proc)
    assert err == [
        "cfvision fly: Ctrl-C: landing; press Ctrl-C again to cut the motors (it drops)",
        "cfvision fly: Ctrl-C again: cutting the motors",
    ]
    assert summary["ending"] in ("motors_stopped", "crashed"), summary
    assert summary["landed"] is False and summary["signals"] == ["SIGINT", "SIGINT"]
    assert "interrupted by the user (Ctrl-C) again" in summary["reason"], summary["reason"]
    assert code in (1, 3)
    # ground truth: it came down, and faster than any controlled landing does
    truth = summary["sim"]["truth"]
    assert truth["on_ground"], truth
    assert truth["touchdown_vertical_mps"] > GENTLE_TOUCHDOWN_MPS, truth


# A file size limit limits the video ring's shared memory too (a memfd is a file): these
# flights keep the simulator in their own process.
IN_PROCESS = "--sim-in-process"


def _limit_file_size(limit: int) -> Any:
    def preexec() -> None:
        # Left at its default, SIGXFSZ kills: cfvision fly must ignore it itself.
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def _check_whole_rows(log_dir: Path, limit: int) -> list[dict[str, str]]:
    data = (log_dir / "flight.csv").read_bytes()
    assert 0 < len(data) <= limit and data.endswith(b"\n")
    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    assert rows[0] == list(COLUMNS)
    assert all(len(r) == len(COLUMNS) for r in rows[1:])
    ticks = [int(r[0]) for r in rows[1:]]
    assert ticks == list(range(1, len(ticks) + 1))
    return rows


@pytest.mark.sim
@pytest.mark.slow
def test_file_size_limit_mid_flight_lands_and_keeps_whole_rows(tmp_path: Path) -> None:
    limit = 40_000  # about a hundred rows: the limit is met in flight; summary.json fits
    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir, IN_PROCESS, preexec_fn=_limit_file_size(limit))
    code, summary, err = finish(proc)
    assert code == 1, (summary, err)
    assert summary["reason"].startswith("flight log: flight.csv write: OSError:"), summary
    assert "File too large" in summary["reason"]
    assert summary["ending"] == "landed_early" and summary["took_off"]
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"], truth
    log = summary["log"]
    assert log["complete"] is False and "File too large" in log["error"]
    assert log["summary_written"] is True and log["rows_lost"] > 0
    rows = _check_whole_rows(log_dir, limit)
    assert log["rows"] == len(rows) - 1
    saved = json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))
    assert saved["log"] == {**log, "summary_written": True}
    assert len(err) == 1 and err[0].startswith(f"cfvision fly: the flight log in {log_dir}")


@pytest.mark.sim
@pytest.mark.slow
def test_a_full_disk_that_also_refuses_the_summary_says_so_on_stdout(tmp_path: Path) -> None:
    limit = 3_000  # the header and a few rows; summary.json (some 5 kB) cannot be written
    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir, IN_PROCESS, preexec_fn=_limit_file_size(limit))
    code, summary, err = finish(proc)
    assert code == 1, (summary, err)
    assert summary["reason"].startswith("flight log:"), summary["reason"]
    truth = summary["sim"]["truth"]
    assert truth["on_ground"] and not truth["crashed"], truth
    log = summary["log"]
    assert log["complete"] is False and log["summary_written"] is False
    assert "summary.json" in log["summary_error"]
    assert not (log_dir / "summary.json").exists()
    assert [p.name for p in log_dir.iterdir()] == ["flight.csv"]  # no temporary left behind
    _check_whole_rows(log_dir, limit)
    assert len(err) == 1 and "summary.json not written" in err[0], err


def run_fly(*args: str, cwd: Path) -> tuple[int, list[str], str]:
    proc = subprocess.run(
        [sys.executable, "-m", "cfvision.cli", "fly", *args],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=cwd,
        timeout=FLIGHT_TIMEOUT_S,
        check=False,
    )
    assert "Traceback" not in proc.stderr and "terminate called" not in proc.stderr
    return proc.returncode, proc.stderr.splitlines(), proc.stdout


@pytest.fixture
def clip(tmp_path: Path) -> Path:
    """A short video to stand in for the video receiver."""
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (640, 480))
    for i in range(30):
        img = np.full((480, 640, 3), 90, np.uint8)
        cv2.circle(img, (100 + 5 * i, 240), 40, (220, 220, 220), -1)
        writer.write(img)
    writer.release()
    return path


def textured_clip(path: Path, frames: int) -> Path:
    """A video that passes the mission's frame checks (not blank, not noise, no flat rows) and
    shows no marker: a camera whose picture is fine until it ends."""
    yy, xx = np.mgrid[0:480, 0:640]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (640, 480))
    for i in range(frames):
        gray = (60 + 0.2 * xx + 0.1 * yy + 10 * np.sin((xx + 3 * i) / 20.0)).astype(np.uint8)
        writer.write(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.mark.sim
@pytest.mark.slow
def test_a_camera_that_ends_mid_flight_lands_a_cflib_vehicle(tmp_path: Path) -> None:
    # The real-vehicle path: cflib to a separate simulator process (`cfvision sim`, as a
    # Crazyflie would be) and frames from a capture device (a video file) that stops.
    clip = textured_clip(tmp_path / "clip.avi", frames=240)
    sim = subprocess.Popen(
        [sys.executable, "-m", "cfvision.cli", "sim", "--port", "0", "--status-every", "0.25"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
    )
    try:
        assert sim.stdout is not None
        first = sim.stdout.readline()
        uri = first.split(" at ")[1].split()[0]
        assert uri.startswith("udp://127.0.0.1:"), first
        log_dir = tmp_path / "log"
        code, err, out = run_fly(
            "--uri", uri, "--camera", str(clip), "--json", "--log-dir", str(log_dir), cwd=tmp_path
        )
    finally:
        sim.send_signal(signal.SIGTERM)
        status, _ = sim.communicate(timeout=WAIT_S)
    summary = json.loads(out)
    assert code == 1 and err == [], (summary, err)
    assert summary["reason"].startswith("camera: no frame for"), summary["reason"]
    assert summary["took_off"] and summary["ending"] == "landed_early" and summary["landed"]
    # a closed camera does not spin the loop: about one tick per setpoint period after it
    rows = csv_rows(log_dir)
    assert len(rows) < 40 * summary["duration_s"], len(rows)
    # the simulator's own status lines: it flew, and rests on the ground uncrashed
    lines = [ln for ln in status.splitlines() if ln.startswith("t=")]
    heights = [float(ln.split(" z=")[1].split()[0]) for ln in lines]
    assert max(heights) > 0.2 and heights[-1] == 0.0, lines[-3:]
    assert not any("crashed" in ln for ln in lines), lines[-3:]


def test_no_radio_is_one_line_naming_the_link(tmp_path: Path, clip: Path) -> None:
    log_dir = tmp_path / "log"
    code, err, out = run_fly(
        "--uri", "radio://0/80/2M", "--camera", str(clip), "--log-dir", str(log_dir), cwd=tmp_path
    )
    assert code == 1
    assert len(err) == 1 and err[0].startswith("cfvision fly: not flown: preflight: connect to")
    assert "radio://0/80/2M" in err[0]
    assert "did not take off" in out and " cm from" not in out
    saved = json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))
    assert saved["ending"] == "not_flown" and saved["landing"] is None


def test_a_bogus_uri_is_one_line_and_nothing_is_left(tmp_path: Path, clip: Path) -> None:
    code, err, _ = run_fly(
        "--uri", "bogus://x", "--camera", str(clip), "--log-dir", "log", cwd=tmp_path
    )
    assert code == 2 and len(err) == 1 and "--uri" in err[0] and "bogus://x" in err[0]
    assert not (tmp_path / "log").exists()


def test_a_log_dir_in_use_is_refused_and_left_alone(tmp_path: Path) -> None:
    used = tmp_path / "used"
    used.mkdir()
    (used / "flight.csv").write_text("an earlier flight\n", encoding="utf-8")
    code, err, _ = run_fly("--log-dir", str(used), cwd=tmp_path)
    assert code == 2 and len(err) == 1
    assert "--log-dir" in err[0] and "not empty" in err[0] and str(used) in err[0]
    assert (used / "flight.csv").read_text(encoding="utf-8") == "an earlier flight\n"
    assert [p.name for p in used.iterdir()] == ["flight.csv"]


def test_a_log_dir_under_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    code, err, _ = run_fly("--log-dir", str(tmp_path / "afile" / "log"), cwd=tmp_path)
    assert code == 2 and len(err) == 1 and "--log-dir" in err[0] and "afile" in err[0]
    code, err, _ = run_fly("--log-dir", str(tmp_path / "afile"), cwd=tmp_path)
    assert code == 2 and len(err) == 1 and "not a folder" in err[0]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_an_unwritable_log_dir_is_refused(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(LogDirError, match="cannot"):
        prepare_log_dir(locked / "log")
    with pytest.raises(LogDirError, match="cannot write"):
        prepare_log_dir(locked)


def test_prepare_log_dir_makes_new_folders_and_accepts_empty_ones(tmp_path: Path) -> None:
    made, created = prepare_log_dir(tmp_path / "a" / "b")
    assert made.is_dir() and created
    again, created = prepare_log_dir(made)  # still empty: fine
    assert again == made and not created
    fresh, created = prepare_log_dir(None, root=tmp_path / "flights")
    assert fresh.parent == tmp_path / "flights" and created


class FullDisk(io.RawIOBase):
    """A raw file that takes `room` bytes, writes part of the write that overflows, then fails
    with ENOSPC, as a full disk does."""

    def __init__(self, room: int) -> None:
        self.data = bytearray()
        self.room = room

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        free = self.room - len(self.data)
        if free <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        chunk = bytes(b[:free])
        self.data += chunk
        return len(chunk)

    def truncate(self, size: int | None = None) -> int:
        assert size is not None
        del self.data[size:]
        return size

    def seek(self, offset: int, whence: int = 0) -> int:
        return offset


def test_a_full_disk_keeps_whole_rows_and_close_does_not_raise(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path)
    header = (tmp_path / "flight.csv").read_bytes()
    disk = FullDisk(room=len(header) + 1000)  # a few rows, then a row cut part-way
    disk.data += header
    w._file.close()
    w._file = disk
    for i in range(1, 201):
        w.write({"tick": i, "t_s": i / 30, "state": "approach", "battery_v": 3.9})
    w.close()  # never raises on this path
    w.close()
    text = disk.data.decode("utf-8")
    assert text.endswith("\n")
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == list(COLUMNS) and all(len(r) == len(COLUMNS) for r in rows[1:])
    assert [int(r[0]) for r in rows[1:]] == list(range(1, len(rows)))
    status = w.status()
    assert not status.complete and "No space left on device" in status.error
    assert status.rows == len(rows) - 1 > 0 and status.rows + status.rows_lost == 200


def test_the_summary_never_speaks_of_a_landing_that_did_not_happen() -> None:
    base: dict[str, Any] = {
        "outcome": "aborted",
        "reason": "preflight: connect to radio://0/80/2M: no dongle",
        "duration_s": 0.4,
        "loop": dict.fromkeys(
            ("rate_hz_mean", "rate_hz_p5", "latency_ms_p50", "latency_ms_p99", "video_latency_ms")
        ),
        "frames": {"received": 0, "processed": 0, "detected": 0, "dropped": 0},
        "landing": None,
        "log_dir": "flights/x",
        "ending": "not_flown",
        "log": {"complete": True},
    }
    out = io.StringIO()
    _human_summary(base, out)  # None everywhere: no TypeError
    assert "did not take off" in out.getvalue() and "landed" not in out.getvalue()
    landing = {"x_m": 1.1, "y_m": 0.3, "error_m": 1.166, "yaw_error_deg": 3.0}
    texts = {}
    for ending in ("landed", "landed_early", "motors_stopped", "crashed"):
        out = io.StringIO()
        _human_summary({**base, "ending": ending, "landing": landing, "duration_s": 9.0}, out)
        texts[ending] = out.getvalue()
    assert "  landed 116.6 cm from the target spot (x" in texts["landed"]
    assert "landed early 116.6 cm from the target spot (not reached: x" in texts["landed_early"]
    assert "motors stopped; came down 116.6 cm" in texts["motors_stopped"]
    assert "crashed; came down 116.6 cm" in texts["crashed"]
    for ending in ("landed_early", "motors_stopped", "crashed"):
        assert "  landed 116.6 cm from the target spot (x" not in texts[ending]
    out = io.StringIO()  # a measurement that was not finite (None in the JSON)
    _human_summary({**base, "ending": "landed", "landing": dict.fromkeys(landing)}, out)
    assert "landed -- from the target spot (x --, y --, yaw --)" in out.getvalue()


def _signals_at(state: State) -> tuple[FlightSignals, list[str]]:
    notices: list[str] = []
    signals = FlightSignals(notices.append)
    signals.mission = Mission(load_config())
    signals.mission.state = state
    return signals, notices


def test_signals_in_flight_land_first_then_cut_at_a_tick_boundary() -> None:
    signals, notices = _signals_at(State.ALIGN)
    signals._handle(signal.SIGTERM, None)  # the handler itself never raises in flight
    with pytest.raises(FlightInterrupt, match=r"^interrupted by SIGTERM$"):
        signals.deliver()
    signals.deliver()  # delivered once only
    assert signals.mission is not None
    signals.mission.state = State.LAND
    signals._handle(signal.SIGINT, None)
    with pytest.raises(FlightInterrupt, match=r"^interrupted by the user \(Ctrl-C\) again$"):
        signals.deliver()
    assert notices == [
        "SIGTERM: landing; press Ctrl-C again to cut the motors (it drops)",
        "Ctrl-C again: cutting the motors",
    ]


def test_a_first_signal_while_already_landing_does_not_cut() -> None:
    signals, notices = _signals_at(State.LAND)
    signals._handle(signal.SIGHUP, None)
    signals.deliver()  # nothing: the landing goes on
    assert notices == ["SIGHUP: already landing; press Ctrl-C again to cut the motors (it drops)"]


def test_a_signal_before_take_off_stops_at_once_and_after_the_end_is_ignored() -> None:
    signals, notices = _signals_at(State.PREFLIGHT)
    with pytest.raises(FlightInterrupt, match=r"^interrupted by SIGTERM$"):
        signals._handle(signal.SIGTERM, None)
    assert notices == ["SIGTERM: stopping before take-off"]
    signals, notices = _signals_at(State.DONE)
    signals._handle(signal.SIGINT, None)
    signals.deliver()
    assert notices == ["Ctrl-C: the flight is over; finishing its log"]


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_a_log_dir_that_cannot_be_made_is_one_line(tmp_path: Path) -> None:
    # /proc refuses new folders, even to root
    code, err, _ = run_fly("--log-dir", "/proc/cfvision-flight-log", cwd=tmp_path)
    assert code == 2 and len(err) == 1
    assert err[0].startswith("cfvision fly: --log-dir: cannot create '/proc/cfvision-flight-log'")


@pytest.mark.sim
def test_sigterm_before_take_off_flies_nothing(tmp_path: Path) -> None:
    log_dir = tmp_path / "log"
    proc = start_flight(tmp_path, log_dir)
    deadline = time.monotonic() + WAIT_S
    while not (log_dir / "flight.csv").exists():  # the log is made first, then the simulator
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=FLIGHT_TIMEOUT_S)
    lines = err.splitlines()
    assert "Traceback" not in err and lines[0] == "cfvision fly: SIGTERM: stopping before take-off"
    if proc.returncode == 130:  # still starting up: stopped, and the log folder not left
        assert lines == lines[:1] and out == "" and not log_dir.exists()
    else:  # in the preflight: refused, and the simulator never left the ground
        summary = json.loads(out)
        assert proc.returncode == 1, (summary, lines)
        assert lines[1:] == ["cfvision fly: not flown: preflight: interrupted by SIGTERM"]
        assert summary["ending"] == "not_flown" and not summary["took_off"]
        truth = summary["sim"]["truth"]
        assert truth["touchdowns"] == 0 and truth["z_m"] == 0.0, truth


@pytest.mark.sim
def test_sigterm_in_the_preflight_refuses_the_flight(tmp_path: Path) -> None:
    from cfvision.flights.realtime import FlightOptions, SimRig, fly

    def when_cflib_connects(rig: SimRig) -> None:
        def watch() -> None:
            deadline = time.monotonic() + WAIT_S
            while rig.sim.server.packets_in == 0 and time.monotonic() < deadline:
                time.sleep(0.001)
            os.kill(os.getpid(), signal.SIGTERM)  # the preflight's connect is under way

        threading.Thread(target=watch, daemon=True).start()

    before = signal.getsignal(signal.SIGTERM)
    notices: list[str] = []
    out = fly(
        FlightOptions(
            log_dir=tmp_path / "log",
            handle_signals=True,
            on_notice=notices.append,
            on_sim_start=when_cflib_connects,
        )
    )
    summary = out["json"]
    assert summary["reason"] == "preflight: interrupted by SIGTERM", summary["reason"]
    assert summary["ending"] == "not_flown" and summary["signals"] == ["SIGTERM"]
    assert notices == ["SIGTERM: stopping before take-off"]
    truth = summary["sim"]["truth"]
    assert truth["touchdowns"] == 0 and truth["z_m"] == 0.0, truth
    assert signal.getsignal(signal.SIGTERM) is before  # the handlers are put back
