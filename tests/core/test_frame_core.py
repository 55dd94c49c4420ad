"""FrameCore on both backends: the relative pose against frames.py and ground truth, latency
compensation, ambiguity, coasting and loss, the control outputs, errors, configuration, and
Rust/Python parity on random frame sequences."""

from __future__ import annotations

import dataclasses
import math
from types import ModuleType, SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cfvision import frames
from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig, make_frame_core

RUST = load_backend("rust")
PY = load_backend("python")

# Thesis calibration (5.1, cy as corrected in thesis-figures.json), marker 19 cm.
K = np.array([[248.1442, -0.263, 308.4223], [0.0, 244.0496, 255.108], [0.0, 0.0, 1.0]])
DIST = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
L = 0.19
MARKER_H = 0.3


def build(core: ModuleType, config: FrameCoreConfig | None = None, **kw: Any) -> Any:
    cfg = dataclasses.replace(config or FrameCoreConfig(), **kw)
    return make_frame_core(cfg, core, camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)


def view(
    forward_m: float,
    lateral_m: float,
    up_m: float,
    yaw_rel_rad: float,
    mount: frames.CameraMount | None = None,
    pitch_rad: float = 0.0,
    roll_rad: float = 0.0,
) -> tuple[np.ndarray, frames.RelativePose]:
    """Distorted corner pixels of the marker for a body at this relative pose (world = M),
    projected with the twin's lens model, and the true relative pose."""
    mount = mount or frames.CameraMount()
    R_W_B = frames.rotation_zyx(yaw_rel_rad + math.pi, pitch_rad, roll_rad)
    p_W_B = np.array([forward_m, lateral_m, MARKER_H + up_m])
    R_W_C, p_W_C = frames.camera_in_world(p_W_B, R_W_B, mount)
    R_C_O, t_C_O = frames.marker_in_camera(R_W_C, p_W_C, MARKER_H)
    h = L / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    p_C = obj @ R_C_O.T + t_C_O
    norm = p_C[:, :2] / p_C[:, 2:3]
    corners = PY.distort_points(np.ascontiguousarray(norm), K, DIST)
    # Inside the lens model's valid area (this lens folds beyond ~43 deg off-axis)?
    in_view = bool(np.all(p_C[:, 2] > 0.0) and np.max(np.hypot(norm[:, 0], norm[:, 1])) < 0.8)
    if not in_view:
        corners = np.full((4, 2), np.nan)
    truth = frames.relative_pose_from_body_in_marker(*frames.body_in_marker(R_C_O, t_C_O, mount))
    return corners, truth


@pytest.mark.parametrize("pitch_up_deg", [0.0, 12.0])
def test_rust_relative_pose_matches_frames_py(pitch_up_deg: float) -> None:
    """The Rust mirror of the frame conversion against frames.py on the same IPPE solution,
    and both against the ground truth of the rendered view."""
    rng = np.random.default_rng(11)
    mount = frames.CameraMount(math.radians(pitch_up_deg), (0.02, -0.01, 0.015))
    cfg = FrameCoreConfig(
        mount_pitch_up_rad=mount.pitch_up_rad, t_B_C_x_m=0.02, t_B_C_y_m=-0.01, t_B_C_z_m=0.015
    )
    checked = 0
    for _ in range(60):
        fwd = rng.uniform(0.4, 2.0)
        corners, truth = view(
            fwd,
            rng.uniform(-0.3, 0.3) * fwd,
            rng.uniform(-0.1, 0.1),
            rng.uniform(-0.5, 0.5),
            mount,
            pitch_rad=rng.uniform(-0.05, 0.05),
            roll_rad=rng.uniform(-0.05, 0.05),
        )
        if np.isnan(corners).any():
            continue  # out of view
        checked += 1
        core = build(RUST, cfg)
        out = core.process(corners, 0.0, 0.0)
        assert out.has_measurement and out.accepted
        best = RUST.solve_square_pose(corners, K, DIST, L)[0]  # first frame: lowest error
        ref = frames.relative_pose_from_marker_pose(best.rotation, best.tvec, mount)
        np.testing.assert_allclose(out.measured, ref.as_measurement(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.measured, truth.as_measurement(), atol=1e-7)
    assert checked > 40


def test_latency_compensation_predicts_to_the_send_time(core: ModuleType) -> None:
    """A vehicle drifting at constant velocity: after convergence the state at t_now is where
    the vehicle is at t_now, not where it was at capture, 100 ms earlier."""
    fc = build(core, gate_nis=math.inf)
    v = np.array([0.0, 0.05, -0.1, 0.0])  # yaw rate, lateral and forward speed
    start = np.array([0.2, 0.1, 1.5, 0.0])
    latency = 0.1
    for k in range(90):
        t = k / 30
        pose = start + v * t
        corners, _ = view(pose[2], pose[1], pose[3], pose[0])
        out = fc.process(corners, t, t + latency, enable_forward=False)
    truth_now = start + v * (t + latency)
    state = out.state
    np.testing.assert_allclose(state[0::2], truth_now, atol=2e-3)
    np.testing.assert_allclose(state[1::2], v, atol=1e-2)
    # Without compensation the forward error would be |v| * latency = 1 cm.
    assert abs(state[4] - truth_now[2]) < 0.3 * abs(v[2]) * latency


def test_ambiguity_is_resolved_with_the_prediction(core: ModuleType) -> None:
    """Far away with noisy corners the two IPPE solutions are often ambiguous; then the one
    nearest (geodesic angle) the pose a level body at the predicted yaw would see is used,
    otherwise the lower reprojection error."""
    rng = np.random.default_rng(5)
    fc = build(core, gate_nis=math.inf)
    mount = frames.CameraMount()
    corners, _ = view(2.4, 0.05, 0.0, 0.15)
    prev = None
    counts = {"ambiguous": 0, "reference_changed_choice": 0}
    for k in range(150):
        t = k / 30
        noisy = corners + rng.normal(0.0, 0.5, corners.shape)
        out = fc.process(noisy, t, t)
        sols = PY.solve_square_pose(noisy, K, DIST, L)  # the reference solver, lowest first
        rels = [
            frames.relative_pose_from_marker_pose(s.rotation, s.tvec).as_measurement() for s in sols
        ]
        chosen = int(np.argmin([np.max(np.abs(out.measured - r)) for r in rels]))
        np.testing.assert_allclose(out.measured, rels[chosen], rtol=1e-9, atol=1e-12)
        if prev is not None and out.ambiguous:
            counts["ambiguous"] += 1
            yaw_pred = prev.state[0] + prev.state[1] * (1 / 30)
            R_ref = (frames.rot_z(yaw_pred + math.pi) @ mount.R_B_C).T @ frames.R_M_O
            angles = [geodesic(R_ref, s.rotation) for s in sols]
            assert chosen == int(np.argmin(angles))
            counts["reference_changed_choice"] += chosen != 0
        elif prev is not None:
            assert chosen == 0
        prev = out
    assert counts["ambiguous"] > 30 and counts["reference_changed_choice"] > 5, counts


def geodesic(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0)))


def test_missing_frames_coast_then_lose_and_reacquire(core: ModuleType) -> None:
    fc = build(core, n_max=3, decay_alpha=0.5)
    corners, _ = view(1.0, 0.1, 0.0, 0.1)
    for k in range(10):
        out = fc.process(corners, k * 0.1, k * 0.1 + 0.02)
    assert not out.lost
    for k in range(10, 13):
        out = fc.process(None, k * 0.1, k * 0.1 + 0.02)
        assert not out.has_measurement and not out.lost
        assert out.vy_marker_mps < 0.0  # still servoing on the coasting estimate
        assert np.all(np.isnan(out.measured))
    out = fc.process(None, 1.3, 1.32)
    assert out.lost
    assert (out.vx_body_mps, out.vy_body_mps, out.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(out.pid, np.zeros((3, 4)))
    # Re-acquired at a new place: the filter restarts from the measurement.
    corners, truth = view(0.7, -0.1, 0.0, -0.2)
    out = fc.process(corners, 1.4, 1.42)
    assert out.accepted and not out.lost and math.isnan(out.nis)
    np.testing.assert_allclose(out.state[0::2], truth.as_measurement(), atol=1e-6)


def test_outlier_is_gated_then_forced(core: ModuleType) -> None:
    fc = build(core, max_rejections=2)
    good, _ = view(1.0, 0.0, 0.0, 0.0)
    for k in range(5):
        fc.process(good, k * 0.05, k * 0.05)
    jump, _ = view(1.0, 0.4, 0.0, 0.0)  # 40 cm sideways in one frame
    results = [fc.process(jump, (5 + k) * 0.05, (5 + k) * 0.05) for k in range(3)]
    expected = [(False, False), (False, False), (True, True)]
    assert [(r.accepted, r.forced) for r in results] == expected
    assert results[0].nis > 16.0


def test_commands_limits_and_frames(core: ModuleType) -> None:
    cfg = FrameCoreConfig(yaw_kp=5.0, max_accel_mps2=math.inf, max_yaw_accel_rad_s2=math.inf)
    fc = build(core, cfg)
    corners, _ = view(1.5, 0.2, 0.0, 0.4)  # far off: every loop saturates
    out = fc.process(corners, 0.0, 0.0)
    assert math.hypot(out.vx_marker_mps, out.vy_marker_mps) == pytest.approx(cfg.max_speed_mps)
    assert out.yaw_rate_rad_s == pytest.approx(-cfg.max_yaw_rate_rad_s)
    assert out.vx_marker_mps < 0.0 and out.vy_marker_mps < 0.0  # toward the stand-off, centre
    vx_b, vy_b = frames.body_velocity_from_marker_velocity(
        out.vx_marker_mps, out.vy_marker_mps, out.state[0]
    )
    assert (out.vx_body_mps, out.vy_body_mps) == pytest.approx((vx_b, vy_b), abs=1e-12)
    # PID rows: yaw P = -kp * yaw_rel, lateral P = -kp * lateral, forward P on error.
    assert out.pid[0, 0] == pytest.approx(-cfg.yaw_kp * out.state[0])
    assert out.pid[1, 0] == pytest.approx(-cfg.lateral_kp * out.state[2])
    assert out.pid[2, 0] == pytest.approx(cfg.forward_kp * (cfg.standoff_m - out.state[4]))


def test_forward_loop_off_outputs_zero_and_holds_its_integrator(core: ModuleType) -> None:
    fc = build(core, forward_ki=0.5, forward_beta=0.0, max_speed_mps=1.0, max_accel_mps2=math.inf)
    corners, _ = view(0.6, 0.0, 0.0, 0.0)
    for k in range(5):
        out = fc.process(corners, k * 0.1, k * 0.1)
    held = out.pid[2, 1]
    assert held < 0.0  # forward 0.6 > stand-off: integrating toward the marker
    for k in range(5, 10):
        out = fc.process(corners, k * 0.1, k * 0.1, enable_forward=False)
        assert out.vx_marker_mps == 0.0
        np.testing.assert_array_equal(out.pid[2], np.zeros(4))
    out = fc.process(corners, 1.0, 1.0, enable_forward=True)
    e = fc.config.standoff_m - out.state[4]
    assert out.pid[2, 1] == pytest.approx(held + 0.5 * e * 0.1, rel=1e-6)


def test_servo_off_commands_nothing_and_winds_no_integrator_up(core: ModuleType) -> None:
    """The mission's take-off and search: the estimate tracks, the loops are held. A yaw
    error 0.3 rad and a lateral one 0.1 m seen for 2 s must not be in the integrals when the
    servo starts, or the yaw settles off for seconds."""
    fc = build(core, max_accel_mps2=math.inf, max_yaw_accel_rad_s2=math.inf)
    corners, _ = view(1.2, 0.1, 0.0, 0.3)
    for k in range(20):
        out = fc.process(corners, k * 0.1, k * 0.1, servo=False)
        assert not out.lost
        assert (out.vx_body_mps, out.vy_body_mps, out.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
        np.testing.assert_array_equal(out.pid, np.zeros((3, 4)))
    out = fc.process(corners, 2.0, 2.0)
    # one step of integration (dt 0.1) on top of an empty integrator
    yaw, lateral = out.state[0], out.state[2]
    assert out.pid[0, 1] == pytest.approx(-fc.config.yaw_ki * yaw * 0.1, rel=1e-6)
    assert out.pid[1, 1] == pytest.approx(-fc.config.lateral_ki * lateral * 0.1, rel=1e-6)
    assert out.yaw_rate_rad_s != 0.0


def test_set_standoff_moves_the_forward_setpoint(core: ModuleType) -> None:
    fc = build(core, max_accel_mps2=math.inf)
    corners, _ = view(0.5, 0.0, 0.0, 0.0)
    assert fc.standoff_m == fc.config.standoff_m
    out = fc.process(corners, 0.0, 0.0)
    assert out.pid[2, 0] == pytest.approx(fc.config.forward_kp * (fc.standoff_m - out.state[4]))
    for bad in (0.0, -0.2, math.nan, math.inf):
        with pytest.raises(ValueError, match="standoff_m"):
            fc.set_standoff(bad)
    with pytest.raises(TypeError, match="standoff_m"):
        fc.set_standoff("far")
    assert fc.standoff_m == fc.config.standoff_m  # unchanged by the refusals
    fc.set_standoff(0.7)
    assert fc.standoff_m == 0.7
    out = fc.process(corners, 0.1, 0.1)
    assert out.pid[2, 0] == pytest.approx(fc.config.forward_kp * (0.7 - out.state[4]))
    assert out.vx_marker_mps > 0.0  # inside the new stand-off: back off


def test_the_translation_loops_integrate_only_when_nearly_still(core: ModuleType) -> None:
    """A decelerating approach (or a sideways move) winds no integral up; a vehicle held still
    off its setpoints (by a push) does integrate."""
    fc = build(
        core, forward_ki=0.5, lateral_ki=0.5, integrate_max_speed_mps=0.05, max_speed_mps=1.0,
        max_accel_mps2=math.inf,
    )  # fmt: skip

    def where(t: float) -> tuple[float, float]:  # closing at 0.2 m/s, sliding at 0.1 m/s
        return 0.9 - 0.2 * t, 0.2 - 0.1 * t

    t, integrals = 0.0, []
    for k in range(45):
        t = k / 30.0
        corners, _ = view(*where(t), 0.0, 0.0)
        out = fc.process(corners, t, t)
        if math.hypot(out.state[3], out.state[5]) > 0.1:  # once the filter has the speed
            integrals.append(out.pid[1:, 1].copy())
    assert len(integrals) > 20
    np.testing.assert_array_equal(integrals[-1], integrals[0])
    before = integrals[-1]
    for k in range(1, 31):  # then held still, off the axis and short of the stand-off
        corners, _ = view(*where(t), 0.0, 0.0)
        out = fc.process(corners, t + k / 30.0, t + k / 30.0)
    assert math.hypot(out.state[3], out.state[5]) < 0.05
    assert out.pid[1, 1] < before[0] - 0.005  # lateral 0.05 m: integrating back to the axis
    assert out.pid[2, 1] < before[1] - 0.005  # forward 0.6 m: integrating toward the marker


def test_degenerate_corners_count_as_missed(core: ModuleType) -> None:
    fc = build(core)
    good, _ = view(1.0, 0.0, 0.0, 0.0)
    fc.process(good, 0.0, 0.0)
    line = np.array([[100.0, 100.0], [200.0, 200.0], [300.0, 300.0], [400.0, 400.0]])
    out = fc.process(line, 0.1, 0.1)
    assert not out.has_measurement and not out.lost
    assert "corners_px" in out.pose_error


def test_bad_calls_name_the_argument_and_change_nothing(core: ModuleType) -> None:
    fc = build(core)
    corners, _ = view(1.0, 0.0, 0.0, 0.0)
    fc.process(corners, 1.0, 1.05)
    with pytest.raises(ValueError, match="t_capture_s"):
        fc.process(corners, 1.0, 1.1)
    with pytest.raises(ValueError, match="t_now_s"):
        fc.process(corners, 1.1, 1.05)
    with pytest.raises(ValueError, match="t_now_s"):
        fc.process(corners, 1.2, 1.15)  # before its own capture
    with pytest.raises(ValueError, match="t_capture_s"):
        fc.process(corners, float("nan"), 2.0)
    with pytest.raises(ValueError, match="corners_px"):
        fc.process(corners[:3], 1.1, 1.15)
    with pytest.raises(ValueError, match="corners_px"):
        fc.process(np.full((4, 2), np.nan), 1.1, 1.15)
    with pytest.raises(TypeError, match="corners_px"):
        fc.process(corners.astype(np.float32), 1.1, 1.15)
    out = fc.process(corners, 1.1, 1.15)  # the failed calls left the times alone
    assert out.accepted


def unchecked(config: FrameCoreConfig | None = None, **changes: Any) -> SimpleNamespace:
    """The attributes of `config` with `changes` that the dataclass itself would refuse: what
    the cores' own checks see when a caller bypasses it."""
    return SimpleNamespace(**{**vars(config or FrameCoreConfig()), **changes})


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("marker_length_m", 0.0),
        ("camera_matrix", np.eye(3) * 0.0),
        ("standoff_m", -1.0),
        ("mount_pitch_up_rad", 2.0),
        ("t_B_C_y_m", math.inf),
        ("ambiguity_ratio", 1.5),
        ("lateral_meas_std_m", 0.0),
        ("up_accel_std_mps2", -1.0),
        ("yaw_accel_std_rad_s2", 1e200),  # its square, the variance, overflows
        ("yaw_kp", -1.0),
        ("lateral_beta", 2.0),
        ("forward_tau_s", -0.1),
        ("max_speed_mps", 0.0),
        ("max_accel_mps2", float("nan")),
        ("anti_windup", "none"),
        ("meas_noise_model", "linear"),
        ("n_max", -1),
        ("decay_alpha", 2.0),
        ("gate_nis", 0.0),
    ],
)
def test_bad_core_arguments_name_the_argument(core: ModuleType, key: str, value: Any) -> None:
    kwargs: dict[str, Any] = dict(camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)
    if key in kwargs:
        kwargs[key] = value
        config = unchecked()
    else:
        config = unchecked(**{key: value})
    with pytest.raises(ValueError, match=f"^{key}: "):
        core.FrameCore(config, **kwargs)


def test_every_config_field_is_read_and_checked_under_its_name(core: ModuleType) -> None:
    """Both cores read each field of the dataclass (a field the binding forgot would be
    accepted here) and check its type under its own name."""
    for f in dataclasses.fields(FrameCoreConfig):
        wrong = 3 if isinstance(f.default, str) else "3"
        with pytest.raises(TypeError, match=f"^{f.name}: "):
            core.FrameCore(
                unchecked(**{f.name: wrong}), camera_matrix=K, dist_coeffs=DIST, marker_length_m=L
            )
    config = unchecked()
    del config.n_max
    with pytest.raises(TypeError, match=r"^config: .*n_max"):
        core.FrameCore(config, camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)


def test_config_validates_and_names_the_field() -> None:
    assert FrameCoreConfig().max_speed_mps == 0.15
    assert FrameCoreConfig().max_yaw_rate_rad_s == pytest.approx(math.radians(90))
    for key, value in [
        ("yaw_kp", -1.0),
        ("max_speed_mps", 0.0),
        ("gate_nis", float("nan")),
        ("n_max", -1),
        ("decay_alpha", 1.5),
        ("anti_windup", "sometimes"),
    ]:
        with pytest.raises(ValueError, match=key):
            FrameCoreConfig(**{key: value})
    with pytest.raises(TypeError, match="n_max"):
        FrameCoreConfig(n_max=2.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="yaw_kp"):
        FrameCoreConfig(yaw_kp=True)
    with pytest.raises(ValueError, match="forward_beta"):
        FrameCoreConfig(forward_beta=0.0)
    assert FrameCoreConfig(standoff_m=1).standoff_m == 1.0  # TOML integers are accepted


def test_config_round_trips(core: ModuleType) -> None:
    cfg = FrameCoreConfig(yaw_kp=0.7, forward_ki=0.2, forward_beta=0.5, n_max=9)
    fc = build(core, cfg)
    assert fc.config == cfg
    copy = core.FrameCore(fc.config, camera_matrix=K, dist_coeffs=DIST, marker_length_m=L)
    corners, _ = view(1.0, 0.1, 0.0, 0.1)
    a, b = fc.process(corners, 0.0, 0.0), copy.process(corners, 0.0, 0.0)
    np.testing.assert_array_equal(a.state, b.state)
    fc.reset()
    c = fc.process(corners, 0.0, 0.0)  # time may start again after reset
    np.testing.assert_array_equal(a.state, c.state)


# --- parity ---------------------------------------------------------------------------------

FIELDS = (
    "has_measurement",
    "accepted",
    "forced",
    "ambiguous",
    "lost",
)
FLOATS = (
    "nis",
    "reprojection_error_px",
    "vx_marker_mps",
    "vy_marker_mps",
    "vx_body_mps",
    "vy_body_mps",
    "yaw_rate_rad_s",
)


@st.composite
def frame_sequences(draw: st.DrawFn) -> tuple[FrameCoreConfig, list[tuple[Any, ...]]]:
    cfg = FrameCoreConfig(
        gate_nis=draw(st.sampled_from([math.inf, 16.0, 4.0])),
        meas_noise_model=draw(st.sampled_from(["distance", "constant"])),
        max_rejections=draw(st.integers(0, 3)),
        n_max=draw(st.integers(0, 5)),
        decay_alpha=draw(st.floats(0.0, 1.0)),
        yaw_kp=draw(st.floats(0.05, 3.0)),
        yaw_ki=draw(st.floats(0.0, 1.0)),
        lateral_kd=draw(st.floats(0.0, 0.5)),
        forward_ki=draw(st.floats(0.0, 1.0)),
        forward_beta=1.0,
        max_accel_mps2=draw(st.sampled_from([math.inf, 0.5])),
        anti_windup=draw(st.sampled_from(["clamp", "back_calculation"])),
        mount_pitch_up_rad=draw(st.sampled_from([0.0, 0.2])),
    )
    pose = [
        draw(st.floats(-0.6, 0.6)),  # yaw_rel, within view
        draw(st.floats(-0.3, 0.3)),  # lateral
        draw(st.floats(0.4, 2.0)),  # forward
        draw(st.floats(-0.1, 0.1)),  # up
    ]
    frames_: list[tuple[Any, ...]] = []
    for _ in range(draw(st.integers(1, 25))):
        kind = draw(st.sampled_from(["seen", "seen", "seen", "missing", "degenerate", "jump"]))
        step = draw(st.floats(0.005, 0.2))
        latency = draw(st.floats(0.0, 0.15))
        forward_on = draw(st.booleans())
        noise = draw(st.sampled_from([0.0, 0.3, 1.0]))
        seed = draw(st.integers(0, 2**31))
        frames_.append((kind, step, latency, forward_on, noise, seed))
    return cfg, [tuple(pose), *frames_]


def corners_from(kind: str, pose: list[float], noise: float, seed: int) -> np.ndarray | None:
    if kind == "missing":
        return None
    if kind == "degenerate":
        return np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]])
    p = list(pose)
    if kind == "jump":  # a gross outlier for the gate
        p[1] += 0.3
    corners, _ = view(p[2], p[1], p[3], p[0])
    if np.isnan(corners).any():
        return None  # out of view
    return corners + np.random.default_rng(seed).normal(0.0, noise, corners.shape)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frame_sequences())
def test_parity_rust_python(scenario: tuple[FrameCoreConfig, list[tuple[Any, ...]]]) -> None:
    cfg, (pose0, *seq) = scenario
    rust, py = build(RUST, cfg), build(PY, cfg)
    pose = list(pose0)
    t = t_now = 0.0
    for kind, step, latency, forward_on, noise, seed in seq:
        t += step
        t_now = max(t + latency, t_now + 1e-3)
        pose[2] = max(0.35, pose[2] - 0.02)  # approaching
        corners = corners_from(kind, pose, noise, seed)
        a = rust.process(corners, t, t_now, forward_on)
        b = py.process(corners, t, t_now, forward_on)
        for name in FIELDS:
            assert getattr(a, name) == getattr(b, name), name
        for name in FLOATS:
            assert getattr(a, name) == pytest.approx(
                getattr(b, name), rel=1e-9, abs=1e-12, nan_ok=True
            ), name
        np.testing.assert_allclose(a.measured, b.measured, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.state, b.state, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.pid, b.pid, rtol=1e-9, atol=1e-12)
        assert bool(a.pose_error) == bool(b.pose_error)


def test_parity_of_the_forward_integral_near_the_standoff_with_the_mission_gains() -> None:
    """The mission's forward loop integrates (forward_ki > 0) where it is not saturated, a
    few centimetres from its stand-off, and is held while the gate is shut: there both
    backends step it alike, with either anti-windup, the integral doing real work."""
    from cfvision.mission.build import frame_core_config
    from cfvision.mission.config import load_config

    mission_cfg = frame_core_config(load_config())
    assert mission_cfg.forward_ki > 0.0
    rng = np.random.default_rng(5)
    for anti_windup in ("clamp", "back_calculation"):
        cfg = dataclasses.replace(mission_cfg, anti_windup=anti_windup)
        rust, py = build(RUST, cfg), build(PY, cfg)
        forward = cfg.standoff_m + 0.04  # stopped short of the stand-off by a head wind
        integral = 0.0
        for k in range(120):
            t = k / 30.0
            corners, _ = view(forward, 0.005, 0.0, 0.01)
            corners = corners + rng.normal(0.0, 0.2, corners.shape)
            enable = k % 40 < 30  # the gate shuts now and then
            a = rust.process(corners, t, t + 0.1, enable)
            b = py.process(corners, t, t + 0.1, enable)
            np.testing.assert_allclose(a.pid, b.pid, rtol=1e-9, atol=1e-12)
            assert a.vx_marker_mps == pytest.approx(b.vx_marker_mps, rel=1e-9, abs=1e-12)
            if enable:
                integral = a.pid[2, 1]
        assert integral < -0.01  # integrated toward the marker, not saturated
