"""Several markers in the simulated room (`[[markers]]`): read and checked by name, each on its
own stand the vehicle collides with, every board drawn (nearer boards over farther ones), and
the renderer's true corners of every marker are where the detector finds them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cfvision.frames import rot_z
from cfvision.sim.camera.render import Renderer
from cfvision.sim.world.map_views import look_at
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.detector import MarkerDetector
from tests.helpers.physics_probe import hit_at

MARKERS_TOML = Path(__file__).resolve().parents[2] / "scenarios" / "markers.toml"


def _one(extra: str, marker: str = "") -> Scenario:
    return Scenario.from_text(f"{marker}\n[[markers]]\n{extra}")


def test_the_markers_scenario_holds_four_markers_of_different_ids_sizes_and_turns() -> None:
    s = Scenario.from_file(MARKERS_TOML)
    assert s.marker.id == 24
    ids = [s.marker.id] + [m.id for m in s.markers]
    assert len(ids) == len(set(ids)) == 4
    assert len({m.size_m for m in s.markers} | {s.marker.size_m}) == 4
    assert len({m.yaw_deg for m in s.markers}) == 3
    # each stand is an obstacle: the physics crashes a vehicle just in front of marker 7's
    # board, and not one in the open
    geometry = s.geometry()
    assert len(geometry.obstacles) == 4
    m7 = next(m for m in s.markers if m.id == 7)
    assert hit_at(geometry, (m7.x_m, m7.y_m, 0.3), 0.05) == "hit the marker stand 7"
    assert hit_at(geometry, (1.0, 0.0, 0.5), 0.05) == ""


def test_true_marker_poses_are_in_the_main_markers_frame() -> None:
    s = _one("id = 5\nx_m = -0.3\ny_m = 0.8\nheight_m = 0.6\nyaw_deg = 90")
    R, t = s.true_marker_poses()[5]
    # O's axes: x along +y of W, y up, z out of the face (+x of W). The marker sits 0.8 m to
    # O's right, 0.3 m up, 0.3 m behind, facing +y of W = O's +x.
    assert np.allclose(t, [0.8, 0.3, -0.3])
    assert np.allclose(R @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-12)
    assert np.allclose(R @ [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    R0, t0 = s.true_marker_poses()[24]
    assert np.allclose(R0, np.eye(3)) and np.allclose(t0, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("markers = 3", r"scenario\.markers: must be an array of tables"),
        ("[[markers]]\nx_m = 0.0\ny_m = 1.0", r"scenario\.markers\[0\]\.id: missing"),
        ("[[markers]]\nid = 5\ny_m = 1.0", r"scenario\.markers\[0\]\.x_m: missing"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 1\ncolour = 1", r"markers\[0\]\.colour: unknown"),
        ("[[markers]]\nid = 5\nx_m = 'a'\ny_m = 1", r"scenario\.markers\[0\]\.x_m: must be a num"),
        ("[[markers]]\nid = 24\nx_m = 0\ny_m = 1", r"markers\[0\]\.id: 24 is already .*\[marker\]"),
        (
            "[[markers]]\nid = 5\nx_m = 0\ny_m = 1\n[[markers]]\nid = 5\nx_m = 0\ny_m = -1",
            r"scenario\.markers\[1\]\.id: 5 is already the id of markers\[0\]",
        ),
        ("[[markers]]\nid = 5000\nx_m = 0\ny_m = 1", r"scenario\.markers\[0\]\.id: must be an"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 1\nsize_m = 0", r"markers\[0\]\.size_m"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 1\nyaw_deg = 200", r"markers\[0\]\.yaw_deg"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 1\nheight_m = 0.1", r"\.height_m: .*clear the fl"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 1\nheight_m = 2.4", r"\.height_m: .*ceiling"),
        ("[[markers]]\nid = 5\nx_m = -1.48\ny_m = 1", r"markers\[0\]\.x_m: .*inside the room"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 2.95", r"markers\[0\]\.y_m: .*inside the room"),
        ("[[markers]]\nid = 5\nx_m = 0\ny_m = 0.2", r"markers\[0\]: .*overlaps .*\[marker\] 24"),
        (
            "[[markers]]\nid = 5\nx_m = 0\ny_m = 1\n[[markers]]\nid = 6\nx_m = 0.1\ny_m = 1.1"
            "\nyaw_deg = 45",
            r"scenario\.markers\[1\]: its stand overlaps the stand of markers\[0\] \(id 5\)",
        ),
        (
            "[start]\nx_m = 0.6\ny_m = 1.0\n[[markers]]\nid = 5\nx_m = 0.6\ny_m = 1.0",
            r"scenario\.start\.x_m: .*inside the marker stand 5",
        ),
    ],
)
def test_bad_markers_are_refused_by_name(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Scenario.from_text(text)


def test_turned_stands_side_by_side_are_accepted() -> None:
    s = Scenario.from_text(
        "[[markers]]\nid = 5\nx_m = 0\ny_m = 0.5\nyaw_deg = -30\n"
        "[[markers]]\nid = 6\nx_m = 0\ny_m = -0.5\nyaw_deg = 30\nsize_m = 0.1"
    )
    assert [m.id for m in s.markers] == [5, 6] and s.markers[1].size_m == 0.1


def test_every_board_is_drawn_where_its_true_corners_are() -> None:
    s = Scenario.from_file(MARKERS_TOML)
    renderer = Renderer(s.camera.calibration(), s.scene())
    detector = MarkerDetector(s.marker.dictionary, 0.2, camera=renderer.calibration)
    p = np.array([1.6, -0.2, 0.6])
    R = look_at(p, np.array([0.0, 0.0, 0.5]))
    truth = renderer.all_true_corners(R, p)
    assert sorted(truth) == [3, 7, 12, 24] and all(ok for _, ok in truth.values())
    found = {d.id: d.corners for d in detector.detect(renderer.render(R, p))}
    assert sorted(found) == sorted(truth)
    for marker_id, (corners, _) in truth.items():
        # the renderer puts edges to a few hundredths of a pixel; the detector refines to ~0.1
        assert np.abs(found[marker_id] - corners).max() < 0.3, marker_id


def test_a_nearer_board_hides_the_one_behind_it_whichever_is_the_main_marker() -> None:
    # marker 5 stands 0.5 m in front of the main marker at its height, the same size
    s = _one("id = 5\nx_m = 0.5\ny_m = 0.0\nheight_m = 0.3")
    renderer = Renderer(s.camera.calibration(), s.scene())
    detector = MarkerDetector(s.marker.dictionary, 0.2, camera=renderer.calibration)
    centre = np.array([0.0, 0.0, 0.3])
    front = np.array([1.5, 0.0, 0.3])
    seen = {d.id for d in detector.detect(renderer.render(look_at(front, centre), front))}
    assert seen == {5}
    # from behind the main marker's wall side the main board is the nearer one
    back = np.array([-1.2, 0.0, 0.3])
    image = renderer.render(look_at(back, centre), back)
    assert {d.id for d in detector.detect(image)} == set()  # both show their backs
    # and from the side both are seen, side by side
    side = np.array([1.0, 1.6, 0.5])
    seen = {d.id for d in detector.detect(renderer.render(look_at(side, centre), side))}
    assert seen == {5, 24}


def test_an_extra_marker_out_of_the_way_leaves_the_main_markers_pixels_as_they_were() -> None:
    plain = Scenario()
    more = _one("id = 5\nx_m = -0.2\ny_m = 1.2\nyaw_deg = -30")
    p = np.array([1.5, 0.0, 0.4])
    R = look_at(p, np.array([0.0, 0.0, 0.3]))
    a = Renderer(plain.camera.calibration(), plain.scene()).render_linear(R, p)
    b = Renderer(more.camera.calibration(), more.scene()).render_linear(R, p)
    corners, _ = Renderer(plain.camera.calibration(), plain.scene()).true_corners(R, p)
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 10
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 10
    assert np.array_equal(a[y0:y1, x0:x1], b[y0:y1, x0:x1])
    assert not np.array_equal(a, b)  # and marker 5's stand is drawn elsewhere


def test_a_turned_marker_is_drawn_turned() -> None:
    s = _one("id = 5\nx_m = 0.0\ny_m = 1.0\nheight_m = 0.4\nyaw_deg = 40")
    renderer = Renderer(s.camera.calibration(), s.scene())
    R_W_O, p_W_O = renderer.marker_poses_W()[5]
    assert np.allclose(R_W_O[:, 2], rot_z(math.radians(40.0)) @ [1.0, 0.0, 0.0])
    # seen face-on along its own axis, its image is a square
    p = p_W_O + 1.2 * R_W_O[:, 2]
    R = look_at(p, p_W_O)
    corners, ok = renderer.all_true_corners(R, p)[5]
    assert ok
    sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    assert sides.max() / sides.min() < 1.02
    detector = MarkerDetector(s.marker.dictionary, 0.2, camera=renderer.calibration)
    found = {d.id: d.corners for d in detector.detect(renderer.render(R, p))}
    assert np.abs(found[5] - corners).max() < 0.3
