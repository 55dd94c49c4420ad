"""`cfvision map`: the map built from views the simulator renders of scenarios/markers.toml
(by the command itself with --sim, and from the same views saved as an image folder and as a
video) matches the scenario's true marker poses to 1 cm and 1 degree, with a small
reprojection RMS and a 1-sigma that covers the error; the file it writes is a `MarkerMap`;
bad input is refused with a clear message and the usage exit code."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from cfvision.cli import main
from cfvision.commands.errors import EXIT_OK, EXIT_USAGE
from cfvision.sim.world.map_views import map_views
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.mapping import MappingError, View, build_map
from cfvision.vision.marker_map import MarkerMap

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "markers.toml"
LENGTHS = ["--marker-length", "0.2", "--length", "7=0.15", "--length", "12=0.25",
           "--length", "3=0.16"]  # fmt: skip
FOLDER_VIEWS = 24


def cfvision_map(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["map", *args])
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return Scenario.from_file(SCENARIO)


def errors_against_truth(scenario: Scenario, markers: list[dict[str, Any]]) -> dict[int, tuple]:
    """(position error m, angle error deg, sigma_t_m, sigma_angle_deg) of each mapped marker."""
    truth = scenario.true_marker_poses()
    out = {}
    for m in markers:
        R_true, t_true = truth[m["id"]]
        R, _ = cv2.Rodrigues(np.array(m["rvec"], dtype=np.float64))
        dR = R_true.T @ R
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1.0) / 2.0))))
        error = float(np.linalg.norm(np.array(m["t_m"]) - t_true))
        out[m["id"]] = (error, angle, np.array(m["sigma_t_m"]), m["sigma_angle_deg"])
    return out


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("map") / "map.yaml"
    code, stdout, stderr = cfvision_map(
        "--sim", str(SCENARIO), "--views", "40", "--out", str(out), "--json"
    )
    assert code == EXIT_OK, stderr
    return {"summary": json.loads(stdout), "out": out}


def test_the_sim_map_matches_the_scenarios_marker_poses(
    sim_run: dict[str, Any], scenario: Scenario
) -> None:
    s = sim_run["summary"]
    assert s["origin_id"] == 24 and sorted(m["id"] for m in s["markers"]) == [3, 7, 12, 24]
    assert s["views"] == 40 and 30 <= s["views_used"] <= 40
    assert 0.0 < s["reprojection_rms_px"] < 0.3
    for marker_id, (error_m, angle_deg, sigma_t, sigma_angle) in errors_against_truth(
        scenario, s["markers"]
    ).items():
        assert error_m < 0.01 and angle_deg < 1.0, marker_id
        if marker_id == 24:
            assert error_m == 0.0 and angle_deg == 0.0 and sigma_angle == 0.0
            continue
        # a sub-millimetre 1-sigma, and the error within a few of them
        assert np.all(sigma_t > 0.0) and np.all(sigma_t < 0.003), marker_id
        assert 0.0 < sigma_angle < 0.5, marker_id
        assert error_m < 5.0 * float(np.linalg.norm(sigma_t)), marker_id
        assert angle_deg < 5.0 * sigma_angle, marker_id


def test_the_written_map_is_the_printed_one(sim_run: dict[str, Any]) -> None:
    m = MarkerMap.load(sim_run["out"])
    s = sim_run["summary"]
    assert m.origin_id == 24 and m.dictionary == "ARUCO_MIP_36h12"
    assert m.views == s["views_used"]
    assert m.reprojection_rms_px == pytest.approx(s["reprojection_rms_px"], abs=1e-3)
    for printed in s["markers"]:
        marker = m.marker(printed["id"])
        assert np.allclose(marker.t_map_O, printed["t_m"], atol=1e-6)
        assert np.allclose(marker.sigma_t_m, printed["sigma_t_m"], atol=1e-6)
        assert marker.length_m == pytest.approx(printed["length_m"])


def test_the_text_summary_names_every_marker(tmp_path: Path) -> None:
    code, stdout, stderr = cfvision_map(
        "--sim", str(SCENARIO), "--views", "12", "--out", str(tmp_path / "m.yml")
    )
    assert code == EXIT_OK, stderr
    assert "map of 4 markers" in stdout and "reprojection RMS" in stdout
    for marker_id in (3, 7, 12, 24):
        assert f"id {marker_id:>4}" in stdout
    assert (tmp_path / "m.yml").is_file()


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory, scenario: Scenario) -> dict[str, Path]:
    """The views as a folder of PNGs and as an MJPG video (what a user records)."""
    base = tmp_path_factory.mktemp("views")
    folder = base / "views"
    folder.mkdir()
    video = base / "walk.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (640, 480))
    for k, (_, image, _, _) in enumerate(map_views(scenario, FOLDER_VIEWS, seed=3)):
        cv2.imwrite(str(folder / f"view_{k:03d}.png"), image)
        writer.write(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    writer.release()
    return {"folder": folder, "video": video}


@pytest.mark.parametrize("kind", ["folder", "video"])
def test_a_folder_or_video_of_views_maps_the_markers(
    kind: str, rendered: dict[str, Path], scenario: Scenario, tmp_path: Path
) -> None:
    code, stdout, stderr = cfvision_map(
        str(rendered[kind]), "--dict", "ARUCO_MIP_36h12", *LENGTHS, "--calib", "thesis",
        "--origin", "24", "--out", str(tmp_path / "map.yaml"), "--json",
    )  # fmt: skip
    assert code == EXIT_OK, stderr
    s = json.loads(stdout)
    assert s["views"] == FOLDER_VIEWS
    assert s["reprojection_rms_px"] < (0.3 if kind == "folder" else 0.6)
    errors = errors_against_truth(scenario, s["markers"])
    assert sorted(errors) == [3, 7, 12, 24]
    for marker_id, (error_m, angle_deg, _, _) in errors.items():
        assert error_m < 0.01 and angle_deg < 1.0, (marker_id, error_m, angle_deg)


def test_the_default_origin_is_the_marker_seen_most(
    rendered: dict[str, Path], tmp_path: Path
) -> None:
    code, stdout, stderr = cfvision_map(
        str(rendered["folder"]), "--dict", "ARUCO_MIP_36h12", *LENGTHS, "--calib", "thesis",
        "--out", str(tmp_path / "map.yaml"), "--json",
    )  # fmt: skip
    assert code == EXIT_OK, stderr
    # every marker is in every view: the tie goes to the smallest id
    assert json.loads(stdout)["origin_id"] == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--calib", "thesis", *LENGTHS, "--dict", "ARUCO_MIP_36h12"], "SOURCE: give a video"),
        (["nowhere", "--calib", "thesis", *LENGTHS, "--dict", "ARUCO_MIP_36h12"],
         "SOURCE: no such file or folder 'nowhere'"),
        (["--sim", "nope.toml"], "--sim nope.toml"),
        (["--sim", str(SCENARIO), "--out", "map.txt"], "--out: a .yaml, .yml file"),
        (["--sim", str(SCENARIO), "--views", "1"], "--views: must be"),
        (["--sim", str(SCENARIO), "--length", "7"], "--length: expected ID=L"),
        (["--sim", str(SCENARIO), "--length", "7=-1"], "--length 7: must be"),
        (["--sim", str(SCENARIO), "--views", "4", "--origin", "99"],
         "--origin: marker 99 is never seen"),
        (["--sim", str(SCENARIO), "--calib", "nope.yaml"], "--calib"),
    ],
)  # fmt: skip
def test_bad_arguments_are_refused_clearly(
    args: list[str], message: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, stderr = cfvision_map(*args)
    assert code == EXIT_USAGE
    assert message in stderr and "Traceback" not in stderr
    assert stderr.startswith("cfvision map: ") and stderr.count("\n") == 1
    assert not (tmp_path / "map.yaml").exists()


def test_a_folder_without_markers_or_images_is_refused(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    common = ["--dict", "ARUCO_MIP_36h12", "--marker-length", "0.2", "--calib", "thesis"]
    code, _, stderr = cfvision_map(str(empty), *common)
    assert code == EXIT_USAGE and "directory has no images or videos" in stderr
    blank = tmp_path / "blank"
    blank.mkdir()
    cv2.imwrite(str(blank / "a.png"), np.full((480, 640), 128, np.uint8))
    code, _, stderr = cfvision_map(str(blank), *common)
    assert code == EXIT_USAGE and "no marker found in any of the 1 views" in stderr
    (blank / "b.png").write_bytes(b"not a png")
    code, _, stderr = cfvision_map(str(blank), *common)
    assert code == EXIT_USAGE and "b.png" in stderr
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    cv2.imwrite(str(wrong / "a.png"), np.full((240, 320), 128, np.uint8))
    code, _, stderr = cfvision_map(str(wrong), *common)
    assert code == EXIT_USAGE and "is 320x240, the calibration 640x480" in stderr


# --- vision.mapping on its own ------------------------------------------------------------
def _views_of(scenario: Scenario, n: int, cal: CameraCalibration) -> list[View]:
    """The scenario's markers seen through the lens `cal` from `n` views."""
    from cfvision.sim.camera.render import Renderer

    renderer = Renderer(cal, scenario.scene())
    views = []
    for k, (_, _, R, p) in enumerate(map_views(scenario, n, seed=5)):
        # the true corners, exactly: the adjustment alone must then be exact
        corners = {i: c for i, (c, ok) in renderer.all_true_corners(R, p).items() if ok}
        views.append(View(f"v{k}", corners))
    return views


def test_exact_corners_give_the_exact_map(scenario: Scenario) -> None:
    cal = CameraCalibration.thesis_default()
    lengths = {24: 0.2, 7: 0.15, 12: 0.25, 3: 0.16}
    result = build_map(_views_of(scenario, 10, cal), lengths, 24, cal, "ARUCO_MIP_36h12")
    assert result.bundle.rms_px < 1e-4
    truth = scenario.true_marker_poses()
    for m in result.marker_map.markers:
        R, t = truth[m.marker_id]
        assert np.abs(m.t_map_O - t).max() < 1e-6 and np.abs(m.R_map_O - R).max() < 1e-6


def test_a_fisheye_calibration_gives_the_exact_map_too(scenario: Scenario) -> None:
    """OpenCV's pinhole solvers take no fisheye coefficients: the corners are undistorted
    once, and the map solved on them is as exact as through the other models."""
    K = np.array([[250.0, 0.0, 320.5], [0.0, 249.0, 240.2], [0.0, 0.0, 1.0]])
    cal = CameraCalibration(K, [0.03, -0.01, 0.002, -0.0005], (640, 480), "f", "fisheye")
    lengths = {24: 0.2, 7: 0.15, 12: 0.25, 3: 0.16}
    result = build_map(_views_of(scenario, 10, cal), lengths, 24, cal, "ARUCO_MIP_36h12")
    assert result.bundle.rms_px < 1e-4
    truth = scenario.true_marker_poses()
    assert {m.marker_id for m in result.marker_map.markers} == set(lengths)
    for m in result.marker_map.markers:
        R, t = truth[m.marker_id]
        assert np.abs(m.t_map_O - t).max() < 1e-6 and np.abs(m.R_map_O - R).max() < 1e-6


def test_a_marker_not_joined_to_the_origin_is_refused(scenario: Scenario) -> None:
    cal = CameraCalibration.thesis_default()
    lengths = {24: 0.2, 7: 0.15, 12: 0.25, 3: 0.16}
    views = _views_of(scenario, 4, cal)
    # marker 12 only ever alone in its views; 3 never seen at all
    cut = [View(v.label, {i: c for i, c in v.corners.items() if i in (24, 7)}) for v in views]
    cut.append(View("alone", {12: views[0].corners[12]}))
    with pytest.raises(MappingError, match=r"markers \[12\] are never seen together"):
        build_map(cut, lengths, 24, cal, "ARUCO_MIP_36h12")
    with pytest.raises(MappingError, match="no views"):
        build_map([], lengths, 24, cal, "ARUCO_MIP_36h12")


def test_a_marker_with_a_corner_where_the_model_has_no_ray_is_left_out(
    scenario: Scenario,
) -> None:
    cal = CameraCalibration.thesis_default()
    lengths = {24: 0.2, 7: 0.15, 12: 0.25, 3: 0.16}
    views = _views_of(scenario, 10, cal)
    # marker 7's corners in one view moved into the image's corner, where the thesis
    # calibration's polynomial has folded back: no ray gives those pixels
    edge = views[3].corners[7] - views[3].corners[7].min(axis=0) + 2.0
    assert not cal.normalized_from_pixels(edge)[1].all()
    views[3] = View(views[3].label, {**views[3].corners, 7: edge})
    result = build_map(views, lengths, 24, cal, "ARUCO_MIP_36h12")
    assert result.observations_unmodelled == 1
    assert result.observations_dropped == 0
    assert result.bundle.rms_px < 1e-4
    truth = scenario.true_marker_poses()
    for m in result.marker_map.markers:
        assert np.abs(m.t_map_O - truth[m.marker_id][1]).max() < 1e-6


def test_a_detection_far_off_is_dropped_and_the_map_stays_exact(scenario: Scenario) -> None:
    cal = CameraCalibration.thesis_default()
    lengths = {24: 0.2, 7: 0.15, 12: 0.25, 3: 0.16}
    views = _views_of(scenario, 10, cal)
    # two corners of marker 3 in two views 15 px off (a wrong corner, as a partly hidden
    # marker gives): enough to lift the RMS of the whole map above the old 5 x RMS rule's
    for k in (2, 6):
        bad = views[k].corners[3].copy()
        bad[:2] += 15.0
        views[k] = View(views[k].label, {**views[k].corners, 3: bad})
    result = build_map(views, lengths, 24, cal, "ARUCO_MIP_36h12")
    assert result.observations_dropped == 2
    assert result.bundle.rms_px < 1e-4
    truth = scenario.true_marker_poses()
    for m in result.marker_map.markers:
        assert np.abs(m.t_map_O - truth[m.marker_id][1]).max() < 1e-5
