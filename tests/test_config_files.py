"""The one reader of config, scenario and calibration files: what it refuses, and that it
never blocks or reads without bound."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from cfvision.config_files import (
    MAX_FILE_BYTES,
    FileInputError,
    load_toml,
    read_bytes,
    read_text,
)
from cfvision.mission.config import ConfigError, load_config
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.calibration import CalibrationError, CameraCalibration


def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    errors: list[BaseException] = []

    def read() -> None:
        try:
            read_text(fifo)
        except BaseException as exc:
            errors.append(exc)

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout=30.0)
    assert not t.is_alive(), "reading a FIFO blocked"
    (err,) = errors
    assert isinstance(err, FileInputError)
    assert str(err) == f"{fifo}: is a FIFO, not a regular file"


@pytest.mark.parametrize(
    ("name", "message"),
    [("missing.toml", "no such file"), ("folder", "is a directory, not a regular file")],
)
def test_missing_and_folder(tmp_path: Path, name: str, message: str) -> None:
    (tmp_path / "folder").mkdir()
    with pytest.raises(FileInputError, match=f"{name}: {message}"):
        read_text(tmp_path / name)


def test_under_a_file(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileInputError, match="a parent is not a directory"):
        read_text(tmp_path / "file" / "x.toml")


def test_devices_and_links_to_them(tmp_path: Path) -> None:
    with pytest.raises(FileInputError, match="/dev/zero: is a device"):
        read_bytes("/dev/zero")
    link = tmp_path / "zero.toml"
    link.symlink_to("/dev/zero")
    with pytest.raises(FileInputError, match=r"zero\.toml: is a device"):
        read_bytes(link)
    good = tmp_path / "good.toml"
    good.write_text("a = 1\n")
    (tmp_path / "link.toml").symlink_to(good)
    assert load_toml(tmp_path / "link.toml") == {"a": 1}


def test_size_cap(tmp_path: Path) -> None:
    path = tmp_path / "f.toml"
    path.write_bytes(b"#" * 100)
    assert len(read_bytes(path, max_bytes=100)) == 100
    with pytest.raises(FileInputError, match=r"too large \(100 bytes; at most 99\)"):
        read_bytes(path, max_bytes=99)
    assert MAX_FILE_BYTES == 1 << 20


def test_utf8_with_and_without_bom(tmp_path: Path) -> None:
    path = tmp_path / "f.toml"
    path.write_bytes(b"\xef\xbb\xbfname = 'caf\xc3\xa9'\n")
    assert load_toml(path) == {"name": "café"}
    path.write_bytes(b"name = 'caf\xe9'\n")
    with pytest.raises(FileInputError, match=r"f\.toml: not UTF-8 text \(byte 11 is 0xe9\)"):
        read_text(path)


@pytest.mark.parametrize(
    "text",
    ["a = " + "[" * 3000 + "]" * 3000, "a = " + "{b = " * 3000 + "1" + "}" * 3000],
)
def test_deep_nesting_is_an_error_not_a_recursion_error(tmp_path: Path, text: str) -> None:
    path = tmp_path / "deep.toml"
    path.write_text(text + "\n")
    with pytest.raises(FileInputError, match=r"deep\.toml: not valid TOML: nested too deeply"):
        load_toml(path)


def test_every_loader_uses_it(tmp_path: Path) -> None:
    """Config, scenario and calibration files are refused the same way, naming the file."""
    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(ConfigError, match="pipe: is a FIFO"):
        load_config(tmp_path / "pipe")
    with pytest.raises(ValueError, match="pipe: is a FIFO"):
        Scenario.from_file(tmp_path / "pipe")
    with pytest.raises(CalibrationError, match="pipe: is a FIFO"):
        CameraCalibration.load(tmp_path / "pipe")
    bad = tmp_path / "bad.toml"
    bad.write_text("[start]\nx_m = 'a'\n")
    with pytest.raises(ValueError, match=r"bad\.toml: scenario\.start\.x_m: must be a number"):
        Scenario.from_file(bad)
    with pytest.raises(ConfigError, match=r"bad\.toml: start: unknown section"):
        load_config(bad)


def test_a_scenario_calibration_file_is_read_with_the_scenario(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text("[camera]\ncalibration_file = 'cam.yaml'\n")
    with pytest.raises(ValueError, match=r"scenario\.camera\.calibration_file: .*cam\.yaml"):
        Scenario.from_file(tmp_path / "s.toml")
    CameraCalibration.thesis_default().save(tmp_path / "cam.yaml")
    scenario = Scenario.from_file(tmp_path / "s.toml")  # relative to the scenario's folder
    assert scenario.camera.calibration(scenario.source_dir) == CameraCalibration.thesis_default()


def test_builtin_calibrations() -> None:
    assert CameraCalibration.from_name_or_file("thesis") == CameraCalibration.thesis_default()
    with pytest.raises(CalibrationError, match=r"no built-in calibration 'nope'; one of"):
        CameraCalibration.builtin("nope")
