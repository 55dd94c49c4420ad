"""The Rerun view (`cfvision fly --view-save`, `cfvision view`, `cfvision detect --view-save`),
read back with Rerun's own .rrd reader.

One lockstep flight of the thesis scenario (the lockstep tests' seed and fixed processing
charge, so it is repeatable) is flown with its view saved; what the view holds is checked
against that flight's own log. A second flight, with the view's worker stuck, must fly the
same and say what the view dropped.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from cfvision import cli
from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import load_config
from cfvision.mission.runner import MissionRunner
from cfvision.sim.world.scenario import Scenario
from cfvision.view import recording as view_recording
from cfvision.view.replay import frame_rows
from cfvision.view.scene import FlightScene
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED

NS = 1e-9
FAR_SIDE_PX = 250.0


@dataclass
class Entity:
    """What an .rrd holds of one entity: its times (seconds, on the timeline asked for; None
    for static rows) and each component's values, row by row."""

    times: list[float | None]
    columns: dict[str, list[Any]]


def read_rrd(path: Path, timeline: str = "mission") -> dict[str, Entity]:
    out: dict[str, Entity] = defaultdict(lambda: Entity([], defaultdict(list)))
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entity = out[chunk.entity_path]
        before, n = len(entity.times), batch.num_rows
        if timeline in batch.schema.names:
            column = batch.column(timeline).cast(pa.int64()).to_pylist()
            entity.times.extend(None if v is None else v * NS for v in column)
        else:
            entity.times.extend([None] * n)
        for name in batch.schema.names:
            if ":" in name:
                values = entity.columns[name]
                values.extend([None] * (before - len(values)))  # rows of chunks without it
                if "Image:" not in name:
                    values.extend(batch.column(name).to_pylist())
                else:
                    values.extend([None] * n)  # pixels: only counted
        for values in entity.columns.values():
            values.extend([None] * (len(entity.times) - len(values)))
    return dict(out)


def flight_rows(log_dir: Path) -> list[dict[str, str]]:
    with open(log_dir / "flight.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def fly(tmp: Path, name: str) -> LockstepFlight:
    return fly_lockstep(
        Scenario(),
        load_config(None),
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp / name,
        view_save=tmp / f"{name}.rrd",
    )


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[LockstepFlight, dict[str, Entity]]:
    tmp = tmp_path_factory.mktemp("view")
    flight = fly(tmp, "flight")
    return flight, read_rrd(tmp / "flight.rrd")


FLIGHT_ENTITIES = {
    "/camera/image",
    "/camera/image/marker",
    "/camera/image/axes",
    "/world",
    "/world/marker",
    "/world/target",
    "/world/vehicle",
    "/world/vehicle/body",
    "/world/trajectory",
    "/errors",
    "/setpoints",
    "/filter/nis",
    "/loop/rate_hz",
    "/loop/latency_ms",
    "/mission/state",
}


def test_the_saved_view_holds_every_entity(flown: tuple[LockstepFlight, dict[str, Entity]]) -> None:
    flight, rrd = flown
    assert flight.result.outcome.value == "landed"
    assert set(rrd) >= FLIGHT_ENTITIES, sorted(FLIGHT_ENTITIES - set(rrd))
    view = flight.summary["view"]
    assert view["file"] and view["uri"] is None and view["error"] is None
    # a lockstep flight waits for its view's worker: nothing dropped, however loaded the machine
    assert view["dropped"] == 0
    assert view["queued"] == view["rows"] + view["frames"]


def test_one_camera_image_per_new_frame(flown: tuple[LockstepFlight, dict[str, Entity]]) -> None:
    flight, rrd = flown
    assert flight.log_dir is not None
    rows = flight_rows(flight.log_dir)
    new_frames = frame_rows([{k: _cell(v) for k, v in r.items()} for r in rows])
    images = rrd["/camera/image"]
    view = flight.summary["view"]
    assert (
        len(images.times)
        == view["frames"]
        == len(new_frames)
        > 0.9 * flight.result.frames["processed"]
    )
    # on the flight's own clock: each image at the t_s of a row that looked at a new frame
    frame_times = np.array([float(rows[i]["t_s"]) for i in new_frames])
    for t in images.times:
        assert t is not None
        assert np.min(np.abs(frame_times - t)) <= 1e-5 * max(1.0, t)
    # the marker is outlined (with its id) on most frames, and its axes drawn
    labels = rrd["/camera/image/marker"].columns["LineStrips2D:labels"]
    assert sum(1 for v in labels if v == ["id 24"]) > 0.5 * len(images.times)
    # the axes start at the outline's centre (the pose from its corners, projected back);
    # a marker of more than FAR_SIDE_PX, at a few decimetres, fills so much of this lens that
    # four corners give its pose only roughly (the flight flies blind there too)
    outlines = rrd["/camera/image/marker"].columns["LineStrips2D:strips"]
    axes = rrd["/camera/image/axes"].columns["LineStrips2D:strips"]
    drawn = [(o[0], a) for o, a in zip(outlines, axes, strict=True) if o and a]
    assert len(drawn) > 0.5 * len(images.times)
    checked = 0
    for outline, strips in drawn:
        centre, side = _centre_and_side(outline)
        if side < FAR_SIDE_PX:
            assert np.linalg.norm(np.asarray(strips[0])[0] - centre) < 0.02 * side + 1.0
            checked += 1
    assert checked > 0.5 * len(drawn)


def _centre_and_side(outline: Any) -> tuple[Any, float]:
    """Where a marker's diagonals cross on the image (its centre, in perspective) and its mean
    side, from its closed outline."""
    c = np.asarray(outline, dtype=np.float64)[:4]
    d1, d2 = c[2] - c[0], c[3] - c[1]
    s, _ = np.linalg.solve(np.column_stack([d1, -d2]), c[1] - c[0])
    side = float(np.mean(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)))
    return c[0] + s * d1, side


def _cell(text: str) -> Any:
    return math.nan if text == "" else (float(text) if _is_number(text) else text)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def test_the_vehicle_pose_is_the_logged_estimate_at_the_same_time(
    flown: tuple[LockstepFlight, dict[str, Entity]],
) -> None:
    flight, rrd = flown
    assert flight.log_dir is not None
    rows = [r for r in flight_rows(flight.log_dir) if r["est_forward_m"] != ""]
    by_time = np.array([float(r["t_s"]) for r in rows])
    vehicle = rrd["/world/vehicle"]
    translations = vehicle.columns["Transform3D:translation"]
    quaternions = vehicle.columns["Transform3D:quaternion"]
    assert len(translations) == len(rows) > 100
    for t, (p,), (q,) in zip(vehicle.times, translations, quaternions, strict=True):
        assert t is not None
        i = int(np.argmin(np.abs(by_time - t)))
        row = rows[i]
        assert abs(by_time[i] - t) <= 1e-5 * max(1.0, t)  # the CSV keeps 6 digits
        expected = [float(row[k]) for k in ("est_forward_m", "est_lateral_m", "est_up_m")]
        assert p == pytest.approx(expected, abs=2e-5)
        yaw = math.atan2(2.0 * q[2] * q[3], 1.0 - 2.0 * q[2] ** 2)  # about z only
        expected_yaw = float(row["est_yaw_rad"]) + math.pi
        assert math.remainder(yaw - expected_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-4)


def test_the_time_series_are_the_logged_values(
    flown: tuple[LockstepFlight, dict[str, Entity]],
) -> None:
    """Each plot's values are its columns of the log's row at the same time (NaN: a gap)."""
    flight, rrd = flown
    assert flight.log_dir is not None
    rows = flight_rows(flight.log_dir)
    times = np.array([float(r["t_s"]) for r in rows])
    standoff = flight.config.approach.standoff_m

    def col(row: dict[str, str], name: str, minus: float = 0.0) -> float:
        return math.nan if row[name] == "" else float(row[name]) - minus

    expected = {
        "/setpoints": lambda r: [
            col(r, "cmd_vx_body_mps"),
            col(r, "cmd_vy_body_mps"),
            col(r, "cmd_yaw_rate_deg_s"),
            col(r, "cmd_z_m"),
        ],
        "/errors": lambda r: [
            col(r, "est_lateral_m"),
            col(r, "est_forward_m", standoff),
            math.degrees(col(r, "est_yaw_rad")),
        ],
        "/filter/nis": lambda r: [col(r, "nis")],
    }
    for entity, of_row in expected.items():
        series = rrd[entity]
        values_of = series.columns["Scalars:scalars"]
        logged = [(t, v) for t, v in zip(series.times, values_of, strict=True) if t is not None]
        assert len(logged) > 100, entity
        for t, values in logged:
            want = of_row(rows[int(np.argmin(np.abs(times - t)))])
            assert values == pytest.approx(want, rel=2e-5, abs=1e-5, nan_ok=True), (entity, t)


def test_the_state_is_logged_as_it_changes(
    flown: tuple[LockstepFlight, dict[str, Entity]],
) -> None:
    flight, rrd = flown
    texts = [v[0] for v in rrd["/mission/state"].columns["TextLog:text"]]
    went_to = [tr["to"] for tr in flight.result.transitions]
    assert len(texts) == len(went_to)
    for text, state in zip(texts, went_to, strict=True):
        assert text.split(" ")[0] == state


def test_a_replay_of_the_log_is_the_live_view(
    flown: tuple[LockstepFlight, dict[str, Entity]], tmp_path: Path
) -> None:
    """`cfvision view LOGDIR --save` on the flight's log, with a video as --record leaves one
    (one frame per new camera frame): the same rows on the same times, and the frames."""
    flight, live = flown
    assert flight.log_dir is not None
    log_dir = tmp_path / "log"
    shutil.copytree(flight.log_dir, log_dir)
    rows = flight_rows(log_dir)
    new_frames = frame_rows([{k: _cell(v) for k, v in r.items()} for r in rows])
    video = cv2.VideoWriter(str(log_dir / "flight.avi"), cv2.VideoWriter.fourcc(*"MJPG"), 30.0,
                            (64, 48))  # fmt: skip
    for k in range(len(new_frames)):
        video.write(np.full((48, 64, 3), k % 256, dtype=np.uint8))
    video.release()
    out = tmp_path / "replay.rrd"
    assert cli.main(["view", str(log_dir), "--save", str(out)]) == 0
    replay = read_rrd(out)
    for entity in FLIGHT_ENTITIES - {"/camera/image", "/camera/image/marker", "/camera/image/axes"}:
        ours, theirs = replay[entity].times, live[entity].times
        assert ours.count(None) == theirs.count(None), entity  # static rows
        a = np.sort([t for t in ours if t is not None])
        b = np.sort([t for t in theirs if t is not None])
        assert a.shape == b.shape and np.all(np.abs(a - b) <= 1e-5 * np.maximum(1.0, b)), entity
    times = replay["/camera/image"].times
    assert times == pytest.approx([float(rows[i]["t_s"]) for i in new_frames])


def test_a_log_folder_that_is_not_one_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["view", str(tmp_path), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cfvision view: ") and "flight.csv" in err and err.count("\n") == 1


def test_detect_view_shows_each_frame_and_its_marker(tmp_path: Path) -> None:
    out = tmp_path / "detect.rrd"
    assert cli.main(["detect", "--sample", "--view-save", str(out)]) == 0
    rrd = read_rrd(out, timeline="frame")
    assert len(rrd["/camera/image"].times) == 9  # the sample image and its 8-frame clip
    labels = rrd["/camera/image/detections/0/marker"].columns["LineStrips2D:labels"]
    assert labels == [["id 24"]] * 9
    axes = rrd["/camera/image/detections/0/axes"].columns["LineStrips2D:strips"]
    outlines = rrd["/camera/image/detections/0/marker"].columns["LineStrips2D:strips"]
    for (outline,), strips in zip(outlines, axes, strict=True):
        # three axes from the marker's centre (its pose, projected back), each about half a
        # side long on the image (the x and y axes lie in the marker's plane)
        centre, side = _centre_and_side(outline)
        assert len(strips) == 3
        for strip in strips[:2]:
            start, end = np.asarray(strip)
            assert np.linalg.norm(start - centre) < 0.02 * side + 1.0
            assert 0.3 * side < np.linalg.norm(end - start) < 0.7 * side


def test_a_served_replay_stays_up_until_ctrl_c(
    flown: tuple[LockstepFlight, dict[str, Entity]],
) -> None:
    flight, _ = flown
    assert flight.log_dir is not None
    proc = subprocess.Popen(
        [sys.executable, "-m", "cfvision.cli", "view", str(flight.log_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        lines = [proc.stderr.readline(), proc.stderr.readline()]
        assert lines[0].startswith("cfvision view: ") and "rows" in lines[0]
        assert re.match(r"cfvision view: view served; open it with `rerun rerun\+http://", lines[1])
        assert proc.poll() is None  # still serving
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        proc.kill()
        proc.communicate()


@pytest.mark.parametrize(
    "argv",
    [
        ["fly", "--view"],
        ["fly", "--view-save", "f.rrd"],
        ["detect", "--sample", "--view"],
        ["view", "LOGDIR"],
    ],
)
def test_without_rerun_the_view_says_how_to_install_it(
    argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(view_recording.importlib.util, "find_spec", lambda name: None)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "install cfvision[view]" in err and err.count("\n") == 1, err
    assert not any(tmp_path.iterdir())  # nothing flew, nothing was written


def test_a_stuck_view_never_holds_up_the_flight(
    flown: tuple[LockstepFlight, dict[str, Entity]],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    """The view's worker blocks on its first row until the mission is over: the lockstep flight
    waits for it once (`mission.sinks.STALL_S`), then flies on exactly as with a working view,
    and the summary counts what the view dropped."""
    reference, _ = flown
    stuck, release = threading.Event(), threading.Event()
    still_stuck_at_the_end: list[bool] = []

    def blocked_tick(self: FlightScene, row: Any) -> None:
        stuck.set()
        release.wait(60.0)

    finish: Callable[[MissionRunner], Any] = MissionRunner.finish

    def finish_then_release(self: MissionRunner) -> Any:
        still_stuck_at_the_end.append(stuck.is_set() and not release.is_set())
        release.set()
        return finish(self)

    monkeypatch.setattr(FlightScene, "tick", blocked_tick)
    monkeypatch.setattr(MissionRunner, "finish", finish_then_release)
    flight = fly(tmp_path, "stuck")
    assert still_stuck_at_the_end == [True]
    assert flight.result.outcome is reference.result.outcome
    assert flight.result.transitions == reference.result.transitions
    assert flight.result.loop == reference.result.loop
    view = flight.summary["view"]
    assert view["dropped"] > 0.5 * reference.summary["view"]["queued"]
    assert view["queued"] == reference.summary["view"]["queued"]


@pytest.mark.slow
def test_a_real_time_flight_serves_and_saves_its_view(tmp_path: Path) -> None:
    """`cfvision fly --view --view-save`, the command as typed, against the built-in simulator:
    the address to open on stderr, the view's counts in --json and summary.json, and the
    saved view holding the flight's frames and estimates."""
    log_dir, rrd_path = tmp_path / "log", tmp_path / "flight.rrd"
    argv = [sys.executable, "-m", "cfvision.cli", "fly", "--json", "--log-dir", str(log_dir)]
    proc = subprocess.run(
        [*argv, "--view", "--view-save", str(rrd_path)],
        capture_output=True, text=True, timeout=300, env={**os.environ, "CFVISION_DEBUG": ""},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    view = summary["view"]
    assert re.search(rf"view: open it with `rerun {re.escape(view['uri'])}`", proc.stderr)
    assert view["uri"].startswith("rerun+http://127.0.0.1:") and view["file"] == str(rrd_path)
    assert view["error"] is None
    assert view["queued"] == view["rows"] + view["frames"] + view["dropped"]
    assert json.loads((log_dir / "summary.json").read_text(encoding="utf-8"))["view"] == view
    rrd = read_rrd(rrd_path)
    assert len(rrd["/camera/image"].times) == view["frames"] > 0.9 * summary["frames"]["processed"]
    estimates = [r for r in flight_rows(log_dir) if r["est_forward_m"] != ""]
    if view["dropped"] == 0:
        assert len(rrd["/world/vehicle"].times) == len(estimates)


@pytest.mark.parametrize("model", ["brown5", "rational", "fisheye"])
def test_the_drawn_marker_pose_comes_through_every_lens_model(model: str) -> None:
    """The view's marker axes: the pose from four corners seen through the calibration's own
    model (not Brown's alone), skew included."""
    from cfvision.view.scene import marker_pose_from_corners
    from cfvision.vision import lens_models
    from cfvision.vision.calibration import CameraCalibration

    if model == "fisheye":
        K = np.array([[250.0, 0.4, 320.5], [0.0, 249.0, 240.2], [0.0, 0.0, 1.0]])
        cal = CameraCalibration(K, [0.03, -0.01, 0.002, -0.0005], (640, 480), "f", "fisheye")
    else:
        name = "thesis" if model == "brown5" else "thesis_whole_frame"
        cal = CameraCalibration.builtin(name)
    assert cal.model == model
    h, length = 0.1, 0.2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    R, _ = cv2.Rodrigues(np.array([0.2, -0.3, 0.1]))
    t = np.array([0.05, -0.03, 0.4])
    px = lens_models.project(cal.model, cal.camera_matrix, cal.dist_coeffs, obj @ R.T + t)
    pose = marker_pose_from_corners(px, cal, length)
    assert pose is not None
    np.testing.assert_allclose(pose[0], R, atol=1e-6)
    np.testing.assert_allclose(pose[1], t, atol=1e-6)
