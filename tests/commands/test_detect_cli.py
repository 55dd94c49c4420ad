"""`cfvision detect`: JSON lines per frame for images and videos, annotation, and per-input
errors that do not stop the run."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision import cli
from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.vision.calibration import CameraCalibration

CAM = CameraCalibration.thesis_default()


def main(argv: list[str]) -> int:
    """`cfvision detect ...` in this process, through the command line's error handling."""
    assert argv[0] == "detect"
    return cli.main(argv)


FX = Effects(noise_sigma=2.0, blur_sigma_px=0.7)


@pytest.fixture
def scene_files(tmp_path: Path) -> dict[str, Path]:
    R, t = marker_pose_facing(0.8, yaw_deg=20)
    img, truth = render_marker_view(R, t, CAM, effects=FX, seed=1)
    files = {"image": tmp_path / "marker.png"}
    cv2.imwrite(str(files["image"]), img)
    np.save(tmp_path / "truth.npy", truth)
    files["calib"] = tmp_path / "calib.yaml"
    CAM.save(files["calib"])
    files["video"] = tmp_path / "flight.avi"
    writer = cv2.VideoWriter(str(files["video"]), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (640, 480))
    for k in range(3):
        R, t = marker_pose_facing(1.0 + 0.1 * k, yaw_deg=10)
        frame, _ = render_marker_view(R, t, CAM, effects=FX, seed=2 + k)
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()
    files["broken"] = tmp_path / "broken.png"
    files["broken"].write_bytes(b"not an image at all")
    files["deep"] = tmp_path / "deep.png"
    cv2.imwrite(str(files["deep"]), (img.astype(np.uint16) * 256))
    files["empty"] = tmp_path / "empty.png"
    cv2.imwrite(str(files["empty"]), np.zeros((480, 640), np.uint8))
    return files


def lines(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def test_image_with_calibration_gives_corners_and_pose(
    scene_files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        ["detect", str(scene_files["image"]), "--calib", str(scene_files["calib"]), "--json"]
    )
    assert code == 0
    (rec,) = lines(capsys.readouterr().out)
    assert rec["path"] == str(scene_files["image"]) and rec["frame"] == 0
    (det,) = rec["detections"]
    assert det["id"] == 24
    truth = np.load(scene_files["image"].parent / "truth.npy")
    assert np.abs(np.array(det["corners"]) - truth).max() < 0.3
    assert det["refined"] and det["refine_method"] == "lines"
    assert abs(det["pose"]["distance_m"] - 0.8) < 0.01


def test_video_gives_one_line_per_frame_and_annotations(
    scene_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "annotated"
    code = main(
        [
            "detect",
            str(scene_files["video"]),
            "--calib",
            str(scene_files["calib"]),
            "--json",
            "--annotate",
            str(out),
        ]
    )
    assert code == 0
    recs = lines(capsys.readouterr().out)
    assert [r["frame"] for r in recs] == [0, 1, 2]
    for k, r in enumerate(recs):
        (det,) = r["detections"]
        assert abs(det["pose"]["distance_m"] - (1.0 + 0.1 * k)) < 0.03
    cap = cv2.VideoCapture(str(out / "flight_annotated.avi"))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 3


def test_without_calibration_no_pose_and_human_output(
    scene_files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["detect", str(scene_files["image"]), "--json"]) == 0
    (rec,) = lines(capsys.readouterr().out)
    assert "pose" not in rec["detections"][0]
    assert main(["detect", str(scene_files["image"])]) == 0
    assert "id 24" in capsys.readouterr().out


def test_bad_inputs_are_reported_and_the_rest_still_runs(
    scene_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "missing.png"
    paths = [
        scene_files["broken"],
        missing,
        scene_files["deep"],
        scene_files["empty"],
        scene_files["image"],
    ]
    code = main(["detect", *map(str, paths), "--json"])
    assert code == 2
    cap = capsys.readouterr()
    recs = lines(cap.out)
    assert [Path(r["path"]).name for r in recs] == ["empty.png", "marker.png"]
    assert recs[0]["detections"] == []
    assert [d["id"] for d in recs[1]["detections"]] == [24]
    assert "broken.png: not a readable image" in cap.err
    assert "missing.png: no such file" in cap.err
    assert "deep.png frame 0: unsupported pixel type uint16" in cap.err


def test_bad_options(scene_files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", str(scene_files["image"]), "--dict", "NOPE"]) == 2
    assert "dictionary" in capsys.readouterr().err
    assert main(["detect", str(scene_files["image"]), "--calib", str(scene_files["broken"])]) == 2
    assert "--calib" in capsys.readouterr().err
