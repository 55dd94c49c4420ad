"""The floor marker geometry (docs/frames.md, "A marker on the floor"): a downward camera over
a marker lying face up. The relative pose against frames.py and the ground truth, the
command toward the centre, and Rust/Python parity on descents over the marker."""

from __future__ import annotations

import dataclasses
import math
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from cfvision import frames
from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig, make_frame_core

RUST = load_backend("rust")
PY = load_backend("python")

K = np.array([[248.1442, -0.263, 308.4223], [0.0, 244.0496, 255.108], [0.0, 0.0, 1.0]])
DIST = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
L = 0.19
DOWN = -math.pi / 2
FLOOR_CFG = FrameCoreConfig(marker_geometry="floor", mount_pitch_up_rad=DOWN)


def build(core: ModuleType, config: FrameCoreConfig = FLOOR_CFG, **kw: Any) -> Any:
    cfg = dataclasses.replace(config, **kw)
    return make_frame_core(cfg, core, camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)


def floor_view(
    forward_m: float,
    lateral_m: float,
    up_m: float,
    yaw_rel_rad: float,
    mount: frames.CameraMount,
    pitch_rad: float = 0.0,
    roll_rad: float = 0.0,
) -> tuple[np.ndarray, frames.RelativePose]:
    """Corner pixels of the floor marker (world = its M, centre at the origin) for a body at
    this pose, and the true relative pose from the body's own pose in M."""
    R_W_B = frames.rotation_zyx(yaw_rel_rad, pitch_rad, roll_rad)
    p_W_B = np.array([forward_m, lateral_m, up_m])
    R_W_C, p_W_C = frames.camera_in_world(p_W_B, R_W_B, mount)
    R_C_O = R_W_C.T @ frames.R_M_O_FLOOR
    t_C_O = R_W_C.T @ (np.zeros(3) - p_W_C)
    h = L / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    p_C = obj @ R_C_O.T + t_C_O
    norm = p_C[:, :2] / p_C[:, 2:3]
    corners = PY.distort_points(np.ascontiguousarray(norm), K, DIST)
    if not (np.all(p_C[:, 2] > 0.0) and np.max(np.hypot(norm[:, 0], norm[:, 1])) < 0.8):
        corners = np.full((4, 2), np.nan)
    truth = frames.relative_pose_from_body_in_marker(R_W_B, p_W_B, "floor")
    return corners, truth


def test_floor_geometry_axes() -> None:
    """Above the marker, its top edge ahead: yaw 0, offsets along x_M and y_M, height up."""
    mount = frames.CameraMount(DOWN)
    R_C_O = mount.R_B_C.T @ frames.R_M_O_FLOOR  # body level at yaw 0 in M
    p_W_C = np.array([0.2, -0.1, 0.8])
    rel = frames.relative_pose_from_marker_pose(R_C_O, mount.R_B_C.T @ -p_W_C, mount, "floor")
    assert rel.as_measurement() == pytest.approx([0.0, -0.1, 0.2, 0.8], abs=1e-12)
    # The optical axis points down and the marker's face up, toward the camera.
    assert pytest.approx([0.0, 0.0, -1.0], abs=1e-12) == (mount.R_B_C @ [0.0, 0.0, 1.0])
    assert frames.R_M_O_FLOOR[:, 2] == pytest.approx([0.0, 0.0, 1.0])
    # Body velocity: on the floor the body yaw in M is the relative yaw itself.
    assert frames.body_velocity_from_marker_velocity(1.0, 0.0, 0.0, "floor") == pytest.approx(
        (1.0, 0.0)
    )
    assert frames.body_velocity_from_marker_velocity(1.0, 0.0, 0.0) == pytest.approx((-1.0, 0.0))
    with pytest.raises(ValueError, match=r"^marker_geometry: "):
        frames.marker_geometry("ceiling")


@pytest.mark.parametrize("core", [RUST, PY], ids=["rust", "python"])
def test_floor_pose_matches_frames_py_and_truth(core: ModuleType) -> None:
    rng = np.random.default_rng(5)
    mount = frames.CameraMount(DOWN, (0.01, -0.01, -0.01))
    cfg = dataclasses.replace(FLOOR_CFG, t_B_C_x_m=0.01, t_B_C_y_m=-0.01, t_B_C_z_m=-0.01)
    checked = 0
    for _ in range(60):
        up = rng.uniform(0.2, 1.2)
        corners, truth = floor_view(
            rng.uniform(-0.4, 0.4) * up,
            rng.uniform(-0.4, 0.4) * up,
            up,
            rng.uniform(-3.0, 3.0),
            mount,
            pitch_rad=rng.uniform(-0.05, 0.05),
            roll_rad=rng.uniform(-0.05, 0.05),
        )
        if np.isnan(corners).any():
            continue
        checked += 1
        out = build(core, cfg).process(corners, 0.0, 0.0)
        assert out.has_measurement and out.accepted
        best = RUST.solve_square_pose(corners, K, DIST, L)[0]
        ref = frames.relative_pose_from_marker_pose(best.rotation, best.tvec, mount, "floor")
        np.testing.assert_allclose(out.measured, ref.as_measurement(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.measured, truth.as_measurement(), atol=1e-6)
    assert checked > 40


@pytest.mark.parametrize("core", [RUST, PY], ids=["rust", "python"])
def test_floor_command_flies_toward_the_centre_not_the_standoff(core: ModuleType) -> None:
    """Offset ahead and to the right in M (x > 0, y < 0), turned: the command in M points back
    to the centre, and in the body it is that command turned by the body's yaw."""
    mount = frames.CameraMount(DOWN)
    fc = build(core, max_accel_mps2=math.inf)
    yaw = 0.4
    corners, _ = floor_view(0.05, -0.04, 0.6, yaw, mount)
    out = fc.process(corners, 0.0, 0.0)
    assert out.vx_marker_mps < 0.0 and out.vy_marker_mps > 0.0
    # kp 0.8 forward on 5 cm, kp 1 lateral on 4 cm: no speed clamp
    assert out.vx_marker_mps == pytest.approx(-0.8 * 0.05, rel=1e-3)
    c, s = math.cos(yaw), math.sin(yaw)
    vx_b = c * out.vx_marker_mps + s * out.vy_marker_mps
    vy_b = -s * out.vx_marker_mps + c * out.vy_marker_mps
    assert (out.vx_body_mps, out.vy_body_mps) == pytest.approx((vx_b, vy_b), rel=1e-6)
    assert out.yaw_rate_rad_s < 0.0  # turning the yaw back to 0


def test_bad_geometry_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"^marker_geometry: "):
        FrameCoreConfig(marker_geometry="ceiling")
    bad = dataclasses.replace(FLOOR_CFG)
    object.__setattr__(bad, "marker_geometry", "ceiling")  # past the dataclass's own check
    for core in (RUST, PY):
        with pytest.raises(ValueError, match=r"^marker_geometry: "):
            core.FrameCore(bad, camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)


@pytest.mark.parametrize("seed", range(12))
def test_parity_rust_python_on_floor_descents(seed: int) -> None:
    """Both backends on the same noisy descent over the marker (frames missing, a jump)."""
    rng = np.random.default_rng(seed)
    cfg = dataclasses.replace(
        FLOOR_CFG,
        meas_noise_model=str(rng.choice(["distance", "constant"])),
        gate_nis=float(rng.choice([math.inf, 16.0])),
        max_accel_mps2=float(rng.choice([math.inf, 0.5])),
    )
    rust, py = build(RUST, cfg), build(PY, cfg)
    mount = frames.CameraMount(DOWN)
    pose = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 1.0, rng.uniform(-1.0, 1.0)]
    t = 0.0
    for k in range(40):
        t += 1.0 / 30.0
        pose[2] = max(0.2, pose[2] - 0.02)
        corners, _ = floor_view(pose[0], pose[1], pose[2], pose[3], mount)
        if np.isnan(corners).any() or k % 9 == 4:
            corners = None
        else:
            corners = corners + rng.normal(0.0, 0.3, corners.shape)
            if k == 20:
                corners = corners + 15.0
        a = rust.process(corners, t, t + 0.05, True)
        b = py.process(corners, t, t + 0.05, True)
        for name in ("has_measurement", "accepted", "forced", "ambiguous", "lost"):
            assert getattr(a, name) == getattr(b, name), name
        np.testing.assert_allclose(a.measured, b.measured, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.state, b.state, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.pid, b.pid, rtol=1e-9, atol=1e-12)
        for name in ("vx_body_mps", "vy_body_mps", "yaw_rate_rad_s"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9, abs=1e-12)
