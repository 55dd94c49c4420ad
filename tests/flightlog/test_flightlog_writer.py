"""The flight log writer: rows reach the disk as they go, video is written off the caller."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.flightlog.writer import (
    COLUMNS,
    FlightLogWriter,
    Overlay,
    VideoRecorder,
    new_log_dir,
    write_summary,
)


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_rows_round_trip_with_all_columns(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path)
    for i in range(100):
        w.write({"tick": i, "t_s": i / 30, "state": "search", "nis": math.nan, "lost": i % 2 == 0})
    w.close()
    rows = read_rows(w.csv_path)
    assert len(rows) == 100 == w.rows_written
    assert list(rows[0]) == list(COLUMNS)
    assert rows[42]["tick"] == "42" and float(rows[42]["t_s"]) == pytest.approx(1.4)
    assert rows[42]["nis"] == "" and rows[42]["lost"] == "1" and rows[43]["lost"] == "0"
    assert rows[0]["battery_v"] == ""


def test_unknown_columns_are_refused_on_the_caller(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path)
    with pytest.raises(ValueError, match=r"unknown flight log columns \['speed'\]"):
        w.write({"tick": 1, "speed": 3})
    w.close()


CRASHER = """
import os, sys
from cfvision.flightlog.writer import FlightLogWriter
w = FlightLogWriter(sys.argv[1])
for i in range(500):
    w.write({"tick": i, "state": "approach"})
import time
deadline = time.monotonic() + 60  # a hang guard only: a busy machine writes slowly
while w.rows_written < 500 and time.monotonic() < deadline:
    time.sleep(0.001)
os._exit(3)  # dies without closing anything
"""


def test_a_crash_leaves_every_row_up_to_the_last_tick(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", CRASHER, str(tmp_path)], check=False)
    assert proc.returncode == 3
    rows = read_rows(tmp_path / "flight.csv")
    assert [int(r["tick"]) for r in rows] == list(range(500))


def test_summary_is_json_and_log_dirs_are_fresh(tmp_path: Path) -> None:
    a = new_log_dir(tmp_path)
    b = new_log_dir(tmp_path)
    assert a != b and a.is_dir() and b.is_dir()
    path = write_summary(a, {"outcome": "landed", "n": np.int64(3), "dir": a})
    assert json.loads(path.read_text()) == {"outcome": "landed", "n": 3, "dir": str(a)}


def test_video_is_annotated_and_readable(tmp_path: Path) -> None:
    rec = VideoRecorder(tmp_path / "v.avi", fps=30.0, max_queue=64)
    corners = np.array([[20.0, 20.0], [60.0, 20.0], [60.0, 60.0], [20.0, 60.0]])
    for i in range(10):
        img = np.full((120, 160), 40, np.uint8)
        rec.submit(img, Overlay("approach", i / 30, corners, 0.5, 2.0, 0.01, 3.9))
    rec.close()
    assert rec.frames_written + rec.frames_skipped == 10 and rec.frames_written > 0
    cap = cv2.VideoCapture(str(tmp_path / "v.avi"))
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (120, 160, 3)
    # the green outline is drawn where the corners are
    assert frame[20, 40, 1] > 150 and frame[20, 40, 2] < 100
