"""The frame conversions of docs/frames.md, checked against geometry worked by hand."""

import math

import numpy as np
import pytest

from cfvision import frames


def test_level_camera_axes_map_to_body() -> None:
    R = frames.CameraMount().R_B_C
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0])  # optical axis = body forward
    np.testing.assert_allclose(R @ [1, 0, 0], [0, -1, 0])  # image right = body right
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, -1])  # image down = body down


def test_vehicle_facing_marker_on_axis() -> None:
    # Body 1.2 m in front of the marker, at marker height, looking at it.
    R_W_B = frames.rotation_zyx(math.pi)
    p_W_B = np.array([1.2, 0.0, 0.5])
    R_W_C, p_W_C = frames.camera_in_world(p_W_B, R_W_B)
    R_C_O, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, marker_height_m=0.5)
    np.testing.assert_allclose(t_C_O, [0.0, 0.0, 1.2], atol=1e-12)
    # The marker's face normal (z_O) points back at the camera (-z_C).
    np.testing.assert_allclose(R_C_O[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    rel = frames.relative_pose_from_marker_pose(R_C_O, t_C_O)
    assert rel.yaw_rel_rad == pytest.approx(0.0, abs=1e-12)
    assert rel.forward_m == pytest.approx(1.2)
    assert rel.lateral_m == pytest.approx(0.0, abs=1e-12)
    assert rel.up_m == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("pitch_up_deg", [0.0, 10.0])
def test_round_trip_world_to_relative(pitch_up_deg: float) -> None:
    rng = np.random.default_rng(3)
    mount = frames.CameraMount(pitch_up_rad=math.radians(pitch_up_deg), t_B_C=(0.02, 0.0, 0.01))
    for _ in range(50):
        yaw = math.pi + rng.uniform(-0.8, 0.8)
        R_W_B = frames.rotation_zyx(yaw, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
        p_W_B = np.array([rng.uniform(0.2, 3.0), rng.uniform(-1, 1), rng.uniform(0, 1)])
        R_W_C, p_W_C = frames.camera_in_world(p_W_B, R_W_B, mount)
        R_C_O, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, marker_height_m=0.3)
        rel = frames.relative_pose_from_marker_pose(R_C_O, t_C_O, mount)
        assert rel.forward_m == pytest.approx(p_W_B[0], abs=1e-12)
        assert rel.lateral_m == pytest.approx(p_W_B[1], abs=1e-12)
        assert rel.up_m == pytest.approx(p_W_B[2] - 0.3, abs=1e-12)
        assert rel.yaw_rel_rad == pytest.approx(frames.wrap_angle(yaw - math.pi), abs=1e-9)


def test_marker_to_viewer_right_is_positive_lateral() -> None:
    # From behind the vehicle looking at the marker, +y_M is to the right; a vehicle there sees
    # the marker to its left, i.e. at negative image x.
    R_W_B = frames.rotation_zyx(math.pi)
    R_W_C, p_W_C = frames.camera_in_world(np.array([1.0, 0.3, 0.5]), R_W_B)
    _, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, 0.5)
    assert t_C_O[0] < 0


def test_body_velocity_from_marker_velocity() -> None:
    # Facing the marker: moving toward it (-x_M) is body forward; +y_M is body right.
    vx_b, vy_b = frames.body_velocity_from_marker_velocity(-0.1, 0.0, 0.0)
    assert (vx_b, vy_b) == pytest.approx((0.1, 0.0))
    vx_b, vy_b = frames.body_velocity_from_marker_velocity(0.0, 0.1, 0.0)
    assert (vx_b, vy_b) == pytest.approx((0.0, -0.1))
