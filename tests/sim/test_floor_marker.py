"""A marker lying on the floor (`[marker] placement = "floor"`) seen by a camera pitched
straight down: the scenario option, the board the renderer draws (detected where the true
corners say), no stand to collide with, and the landing spot at the marker centre."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cfvision import frames
from cfvision.flights.simulated import target_for
from cfvision.sim.camera.render import Renderer
from cfvision.sim.world.scenario import Scenario

FLOOR = """
[marker]
placement = "floor"
floor_x_m = {x}
floor_y_m = {y}
[camera]
mount_pitch_deg = -90
[start]
x_m = 0.9
y_m = 0.3
"""


def scenario(x: float = 0.0, y: float = 0.0) -> Scenario:
    return Scenario.from_text(FLOOR.format(x=x, y=y))


def test_floor_marker_scenario_has_no_stand_and_lands_on_the_centre() -> None:
    sc = scenario(0.2, -0.1)
    assert sc.marker.on_floor
    assert sc.geometry().obstacles == ()  # the vehicle may fly over it and land on it
    assert target_for(sc, 0.15) == (0.2, -0.1)
    assert Scenario().geometry().obstacles  # the wall stand is still there by default
    assert target_for(Scenario(), 0.15) == pytest.approx((0.15, 0.0))
    with pytest.raises(ValueError, match=r"^scenario\.marker\.placement: "):
        Scenario.from_text('[marker]\nplacement = "ceiling"\n')


@pytest.mark.parametrize(
    ("x", "y", "z", "yaw_deg"),
    [(0.4, 0.0, 1.0, 180.0), (0.15, -0.2, 0.8, 30.0), (0.02, 0.01, 0.3, -90.0)],
)
def test_renderer_draws_the_floor_board_where_the_truth_says(
    x: float, y: float, z: float, yaw_deg: float
) -> None:
    """Detected by OpenCV within a pixel of the true corners (OpenCV's own corners, without
    the project's refinement), and the true pose gives the relative pose of the body."""
    mx, my = 0.1, -0.05
    sc = scenario(mx, my)
    renderer = Renderer(scene=sc.scene())
    mount = sc.camera.mount
    R_W_B = frames.rot_z(math.radians(yaw_deg))
    p_W_B = np.array([x, y, z])
    R_W_C, p_W_C = frames.camera_in_world(p_W_B, R_W_B, mount)
    image = renderer.render(R_W_C, p_W_C)
    truth, in_view = renderer.true_corners(R_W_C, p_W_C)
    assert in_view
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(image)
    assert ids is not None and list(ids.ravel()) == [24]
    assert np.abs(corners[0][0] - truth).max() < 1.5
    R_C_O, t_C_O = renderer.marker_in_camera(R_W_C, p_W_C)
    rel = frames.relative_pose_from_marker_pose(R_C_O, t_C_O, mount, "floor")
    expected = [frames.wrap_angle(math.radians(yaw_deg)), y - my, x - mx, z]
    assert rel.as_measurement() == pytest.approx(expected, abs=1e-9)


def test_floor_board_is_not_drawn_with_a_post_and_leaves_the_wall_scene_alone() -> None:
    """Looking straight down at the board from above: white around the black marker, nothing
    of a post; the default scene renders as before (the wall board in front of the camera)."""
    sc = scenario()
    renderer = Renderer(scene=sc.scene())
    R_W_C, p_W_C = frames.camera_in_world(np.array([0.0, 0.0, 0.6]), np.eye(3), sc.camera.mount)
    image = renderer.render(R_W_C, p_W_C)
    truth, _ = renderer.true_corners(R_W_C, p_W_C)
    centre = truth.mean(axis=0)
    side = np.linalg.norm(truth[1] - truth[0])
    # Just outside the marker's black border on each side: the board's white quiet zone.
    for d in ([1, 0], [-1, 0], [0, 1], [0, -1]):
        u, v = (centre + (0.5 + 0.1) * side * np.array(d)).round().astype(int)
        assert image[v, u] > 180
    wall = Renderer()
    R_W_O, p_W_O = wall.marker_pose_W()
    np.testing.assert_array_equal(R_W_O, frames.R_M_O)
    assert p_W_O == pytest.approx([0.0, 0.0, 0.3])
