"""flight.mcap (`cfvision fly --log-format csv,mcap`), read back with mcap's own reader: the
topics and Foxglove schemas, every frame and row, poses that agree with flight.csv, and a
file whose footer is written however the flight ends; bad values and a missing package are
one line, exit 2."""

from __future__ import annotations

import base64
import csv
import json
import math
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import pytest

from cfvision.cli import main
from cfvision.flightlog.mcap_log import MCAP_NAME
from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.frames import yaw_in_marker_from_relative
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from tests.flights.test_fly_endings import (
    AIRBORNE_STATES,
    _config,
    _env,
    finish,
    wait_for_state,
)

# The file's last bytes: the MCAP magic after the footer (mcap spec, "Magic").
MAGIC = b"\x89MCAP0\r\n"
TOPICS = {
    "/camera/image": "foxglove.CompressedImage",
    "/vehicle/pose": "foxglove.PoseInFrame",
    "/marker/pose": "foxglove.PoseInFrame",
    "/tick": "cfvision.Tick",
    "/mission/state": "cfvision.MissionState",
}


def make_reader(f: IO[bytes]) -> Any:
    """mcap's own reader (the flight tests skip without the package; the error tests do not)."""
    return pytest.importorskip("mcap.reader").make_reader(f)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> LockstepFlight:
    pytest.importorskip("mcap")
    return fly_lockstep(
        Scenario(),
        load_config(None),
        seed=7,
        charge_processing=False,
        fixed_processing_s=0.003,
        log_dir=tmp_path_factory.mktemp("mcap") / "log",
        log_formats=("csv", "mcap"),
    )


def rows_of(log_dir: Path) -> list[dict[str, str]]:
    with (log_dir / "flight.csv").open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def messages(path: Path, topic: str) -> Iterator[tuple[int, dict[str, Any]]]:
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[topic]):
            assert message.publish_time == message.log_time
            assert channel.message_encoding == "json"
            yield message.log_time, json.loads(message.data)


def test_topics_schemas_and_counts(flight: LockstepFlight) -> None:
    assert flight.log_dir is not None
    path = flight.log_dir / MCAP_NAME
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert {t: summary.schemas[c.schema_id].name for t, c in channels.items()} == TOPICS
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in channels.items()}
    rows = rows_of(flight.log_dir)
    frames = {r["frame_seq"] for r in rows if r["frame_seq"]}
    assert counts["/camera/image"] == len(frames) > 100
    assert counts["/tick"] == len(rows) == flight.result.log_rows
    assert counts["/marker/pose"] == 1
    assert counts["/vehicle/pose"] == sum(1 for r in rows if r["est_yaw_rad"])
    states = [
        r["state"] for i, r in enumerate(rows) if i == 0 or r["state"] != rows[i - 1]["state"]
    ]
    assert [m["state"] for _, m in messages(path, "/mission/state")] == states
    saved = json.loads((flight.log_dir / "summary.json").read_text(encoding="utf-8"))
    assert saved["mcap"]["messages"] == summary.statistics.message_count == sum(counts.values())
    assert saved["mcap"]["dropped"] == 0 and saved["mcap"]["complete"] is True
    assert saved["mcap"]["file"] == str(path)


def test_images_are_jpeg_on_the_mission_clock(flight: LockstepFlight) -> None:
    assert flight.log_dir is not None
    first = next(messages(flight.log_dir / MCAP_NAME, "/camera/image"))
    t_ns, image = first
    assert image["format"] == "jpeg"
    assert image["timestamp"] == {"sec": t_ns // 10**9, "nsec": t_ns % 10**9}
    assert base64.b64decode(image["data"])[:2] == b"\xff\xd8"  # a JPEG's start of image


def test_vehicle_pose_matches_the_csv_row_of_its_time(flight: LockstepFlight) -> None:
    assert flight.log_dir is not None
    rows = [r for r in rows_of(flight.log_dir) if r["est_yaw_rad"]]
    poses = list(messages(flight.log_dir / MCAP_NAME, "/vehicle/pose"))
    assert len(poses) == len(rows)
    for row in (rows[0], rows[len(rows) // 2], rows[-1]):
        # flight.csv keeps 6 digits; ticks are milliseconds apart, so the nearest is the one
        t_ns, pose = min(poses, key=lambda p: abs(p[0] - float(row["t_s"]) * 1e9))
        assert abs(t_ns / 1e9 - float(row["t_s"])) < 1e-4
        assert pose["frame_id"] == "marker"
        p, q = pose["pose"]["position"], pose["pose"]["orientation"]
        for axis, column in (("x", "est_forward_m"), ("y", "est_lateral_m"), ("z", "est_up_m")):
            assert p[axis] == pytest.approx(float(row[column]), rel=1e-5, abs=1e-6)
        yaw = yaw_in_marker_from_relative(float(row["est_yaw_rad"]))
        assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(yaw, abs=1e-5)


def test_the_file_is_whole(flight: LockstepFlight) -> None:
    assert flight.log_dir is not None
    assert (flight.log_dir / MCAP_NAME).read_bytes()[-len(MAGIC) :] == MAGIC


@pytest.mark.sim
@pytest.mark.slow
def test_ctrl_c_mid_flight_leaves_a_whole_file(tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    log_dir = tmp_path / "log"
    argv = [sys.executable, "-m", "cfvision.cli", "fly", "--json", "--log-dir", str(log_dir)]
    argv += ["--config", str(_config(tmp_path)), "--log-format", "csv,mcap"]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
    )
    wait_for_state(proc, log_dir, AIRBORNE_STATES)
    proc.send_signal(signal.SIGINT)
    code, summary, _ = finish(proc)
    assert code == 1 and summary["ending"] == "landed_early", summary
    path = log_dir / MCAP_NAME
    assert path.read_bytes()[-len(MAGIC) :] == MAGIC
    with path.open("rb") as f:
        stats = make_reader(f).get_summary()
    assert stats is not None and stats.statistics is not None
    assert summary["mcap"]["messages"] == stats.statistics.message_count > 0
    assert summary["mcap"]["complete"] is True


@pytest.mark.parametrize("value", ["bogus", "csv,", "csv,mp4", ""])
def test_a_bad_log_format_is_one_line_exit_2(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["fly", "--log-format", value, "--log-dir", str(tmp_path / "log")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2
    assert err == [f"cfvision fly: --log-format: expected csv, mcap or csv,mcap, got {value!r}"]
    assert not (tmp_path / "log").exists()


def test_without_the_package_mcap_says_how_to_install_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "mcap", None)  # find_spec answers None, as if missing
    code = main(["fly", "--log-format", "mcap", "--log-dir", str(tmp_path / "log")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("cfvision fly: --log-format: mcap needs the mcap package")
    assert "cfvision[mcap]" in err[0]
    assert not (tmp_path / "log").exists()
    # csv alone needs nothing more
    from cfvision.commands.inputs import log_format_arg

    assert log_format_arg("csv") == ("csv",)
