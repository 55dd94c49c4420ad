"""`marker.map_file`: the checks on load (readable, holds the target, same dictionary and
size), and the mission's core adapter localising from every mapped marker it is handed."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision import frames
from cfvision.mission.build import FrameCoreAdapter
from cfvision.mission.config import ConfigError, load_config, load_marker_map
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.marker_map import MapMarker, MarkerMap

CAM = CameraCalibration.thesis_default()


def wall_map(dictionary: str = "ARUCO_MIP_36h12", target_length_m: float = 0.2) -> MarkerMap:
    """Marker 3 is the map's origin; the target 24 sits 40 cm to its left, 26 below it."""
    return MarkerMap(
        dictionary,
        3,
        (
            MapMarker(3, 0.15),
            MapMarker(24, target_length_m, np.eye(3), np.array([-0.4, 0.0, 0.0])),
            MapMarker(26, 0.15, np.eye(3), np.array([-0.4, -0.3, 0.0])),
        ),
    )


def mission(tmp_path: Path, m: MarkerMap | None, extra: str = "") -> Path:
    text = "[marker]\nid = 24\n" + extra
    if m is not None:
        path = tmp_path / "map.yaml"
        m.save(path)
        text += f'map_file = "{path}"\n'
    p = tmp_path / "mission.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_the_map_is_taken_in_the_targets_frame(tmp_path: Path) -> None:
    cfg = load_config(mission(tmp_path, wall_map()))
    mapped = load_marker_map(cfg.marker)
    assert mapped is not None and mapped.origin_id == 24
    np.testing.assert_allclose(mapped.marker(3).t_map_O, [0.4, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(mapped.marker(26).t_map_O, [0.0, -0.3, 0.0], atol=1e-12)
    assert load_marker_map(load_config().marker) is None


@pytest.mark.parametrize(
    ("m", "extra", "message"),
    [
        (wall_map("4X4_50"), "", "is a map of 4X4_50, not of marker.dictionary"),
        (wall_map(), 'dictionary = "DICT_4X4_50"\n', "is a map of ARUCO_MIP_36h12, not of"),
        (wall_map(target_length_m=0.19), "", "gives the target 24 a side of 0.19 m"),
    ],
)
def test_a_map_that_does_not_fit_the_marker_is_refused(
    tmp_path: Path, m: MarkerMap, extra: str, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(mission(tmp_path, m, extra))


def test_a_map_without_the_target_is_refused(tmp_path: Path) -> None:
    p = mission(tmp_path, wall_map())
    p.write_text(p.read_text().replace("id = 24", "id = 25"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"marker.map_file: .* does not hold the target"):
        load_config(p)


def test_a_missing_or_malformed_map_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "mission.toml"
    p.write_text(f'[marker]\nmap_file = "{tmp_path / "none.yaml"}"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"marker\.map_file: marker map file"):
        load_config(p)
    bad = tmp_path / "bad.yaml"
    bad.write_text("dictionary: ARUCO_MIP_36h12\norigin_id: 24\n", encoding="utf-8")
    p.write_text(f'[marker]\nmap_file = "{bad}"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"marker\.map_file: .*missing key 'markers'"):
        load_config(p)


def corners(m: MarkerMap, marker_id: int, R_C_T: np.ndarray, t_C_T: np.ndarray) -> np.ndarray:
    p = m.marker(marker_id).corners_map() @ R_C_T.T + t_C_T
    px, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), CAM.camera_matrix, CAM.dist_coeffs)
    return np.asarray(px, dtype=np.float64).reshape(4, 2)


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_the_adapter_uses_every_mapped_marker_it_is_handed(tmp_path: Path, backend: str) -> None:
    cfg = load_config(mission(tmp_path, wall_map()))
    relative = load_marker_map(cfg.marker)
    assert relative is not None
    core = FrameCoreAdapter(cfg, CAM, backend)
    # A level body 1.2 m in front of the target, 10 cm to its left, facing it.
    mount = frames.CameraMount()
    R_W_B = frames.rotation_zyx(np.pi, 0.0, 0.0)
    R_W_C, p_W_C = frames.camera_in_world(np.array([1.2, 0.1, 0.3]), R_W_B, mount)
    R_C_O, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, 0.3)
    seen = {i: corners(relative, i, R_C_O, t_C_O) for i in (24, 26, 3)}
    out = core.process(seen[24], 0.0, 0.01, True, [(26, seen[26]), (3, seen[3]), (99, seen[3])])
    assert out.markers_used == 3
    assert out.measured is not None
    assert out.measured.forward_m == pytest.approx(1.2, abs=1e-3)
    assert out.measured.lateral_m == pytest.approx(0.1, abs=1e-3)
    # The target out of view: the others alone.
    out = core.process(None, 0.05, 0.06, True, [(26, seen[26]), (3, seen[3])])
    assert out.markers_used == 2
    assert out.measured is not None
    assert out.measured.forward_m == pytest.approx(1.2, abs=1e-3)


def test_the_vision_detector_reports_the_maps_other_markers(tmp_path: Path) -> None:
    from cfvision.mission.build import VisionDetector
    from tests.vision.test_detector_map_ids import board

    three = MarkerMap(
        "ARUCO_MIP_36h12",
        24,
        (
            MapMarker(24, 0.2),
            MapMarker(25, 0.2, np.eye(3), np.array([0.3, 0.0, 0.0])),
            MapMarker(26, 0.2, np.eye(3), np.array([0.6, 0.0, 0.0])),
        ),
    )
    detector = VisionDetector(load_config(mission(tmp_path, three)), CAM, "rust")

    def frame(ids: list[int]) -> np.ndarray:
        # The board in a frame of the calibration's size (640 x 480).
        return np.pad(board(ids)[:, :640], ((90, 90), (0, 0)), constant_values=255)

    seen = detector.locate(frame([24, 25, 26]))
    assert seen is not None and seen.corners_px is not None
    assert [i for i, _ in seen.others] == [25, 26]
    # Marker 40 is not in the map; without the target the sighting has only the others.
    seen = detector.locate(frame([40, 25, 26]))
    assert seen is not None and seen.corners_px is None
    assert [i for i, _ in seen.others] == [25, 26]
    plain = VisionDetector(load_config(mission(tmp_path, None)), CAM, "rust")
    assert plain.locate(frame([40, 25, 26])) is None
