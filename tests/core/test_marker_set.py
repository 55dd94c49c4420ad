"""The pose of the target frame from every mapped marker in view (solve_marker_set_pose and
FrameCore.process_markers) on both backends: accuracy against the single-marker pose over
many noisy views, the target out of view, outliers and degenerate quads, bad input, the
one-marker case against `process`, and Rust/Python parity on random maps and poses."""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig, make_frame_core
from tests.core.marker_set_scenes import (
    DIST,
    K,
    MarkerSetMap,
    angle_between,
    observe,
    project,
    random_camera,
    random_map,
    three_marker_map,
)

RUST = load_backend("rust")
PY = load_backend("python")
BACKENDS = [pytest.param(RUST, id="rust"), pytest.param(PY, id="python")]


def solve(core: ModuleType, m: MarkerSetMap, ids: list[int], quads: np.ndarray) -> Any:
    sel = [m.ids.index(i) for i in ids]
    sub = m.subset(sel)
    return core.solve_marker_set_pose(
        ids, quads, sub.half_lengths, sub.rotations, sub.translations, K, DIST
    )


def exact_views(m: MarkerSetMap, R: np.ndarray, t: np.ndarray) -> tuple[list[int], np.ndarray]:
    quads = [project(m, R, t, i) for i in range(len(m.ids))]
    assert all(q is not None for q in quads)
    return list(m.ids), np.array(quads)


def front_view() -> tuple[np.ndarray, np.ndarray]:
    from tests.core.marker_set_scenes import look_at

    return look_at(np.array([0.2, 0.1, 1.6]), np.array([0.0, 0.0, 0.0]), 0.05)


def test_all_markers_beat_the_target_alone_under_pixel_noise() -> None:
    """Over many random views with 0.5 px corner noise, the joint pose of three markers is
    nearer the truth than the target's own pose, even granting the target its better IPPE
    solution (the one nearer the truth)."""
    m = three_marker_map()
    rng = np.random.default_rng(7)
    single_t, multi_t, single_a, multi_a = [], [], [], []
    while len(multi_t) < 120:
        R, t = random_camera(rng)
        ids, quads = observe(m, R, t, rng, 0.5)
        if len(ids) < 3:
            continue
        sols, used = solve(RUST, m, ids, quads)
        assert used == 3 and len(sols) == 1
        target = RUST.solve_square_pose(quads[ids.index(7)], K, DIST, 0.2)
        best = min(target, key=lambda s: angle_between(s.rotation, R))
        single_t.append(np.linalg.norm(best.tvec - t))
        multi_t.append(np.linalg.norm(sols[0].tvec - t))
        single_a.append(angle_between(best.rotation, R))
        multi_a.append(angle_between(sols[0].rotation, R))
    st, mt = np.array(single_t), np.array(multi_t)
    sa, ma = np.array(single_a), np.array(multi_a)
    assert np.median(mt) < 0.5 * np.median(st)
    assert np.median(ma) < 0.5 * np.median(sa)
    assert np.mean(mt < st) > 0.8
    assert np.mean(ma < sa) > 0.8
    # And it is good in absolute terms: a few millimetres at 1 to 2.5 m.
    assert np.median(mt) < 0.005


@pytest.mark.parametrize("core", BACKENDS)
def test_the_pose_is_found_with_the_target_out_of_view(core: ModuleType) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    sols, used = solve(core, m, ids[1:], quads[1:])
    assert used == 2 and len(sols) == 1
    assert angle_between(sols[0].rotation, R) < 1e-8
    np.testing.assert_allclose(sols[0].tvec, t, atol=1e-8)
    assert sols[0].reprojection_error_px < 1e-6


@pytest.mark.parametrize("core", BACKENDS)
def test_one_other_marker_gives_both_ippe_candidates_in_the_target_frame(
    core: ModuleType,
) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    sols, used = solve(core, m, ids[2:], quads[2:])
    assert used == 1 and len(sols) == 2
    assert angle_between(sols[0].rotation, R) < 1e-6
    np.testing.assert_allclose(sols[0].tvec, t, atol=1e-6)


@pytest.mark.parametrize("core", BACKENDS)
def test_the_target_alone_is_solve_square_pose_exactly(core: ModuleType) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    quads = quads + np.random.default_rng(3).normal(0.0, 0.3, quads.shape)
    sols, used = solve(core, m, ids[:1], quads[:1])
    want = core.solve_square_pose(quads[0], K, DIST, 0.2)
    assert used == 1
    for a, b in zip(sols, want, strict=True):
        assert np.array_equal(a.rotation, b.rotation)
        assert np.array_equal(a.tvec, b.tvec)
        assert a.reprojection_error_px == b.reprojection_error_px


@pytest.mark.parametrize("core", BACKENDS)
def test_a_degenerate_quad_among_several_is_skipped(core: ModuleType) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    quads[1, 2] = quads[1, 1]
    sols, used = solve(core, m, ids, quads)
    assert used == 2
    np.testing.assert_allclose(sols[0].tvec, t, atol=1e-8)


@pytest.mark.parametrize("core", BACKENDS)
@pytest.mark.parametrize("fault", ["misplaced", "corners_rotated"])
def test_an_outlier_marker_is_dropped(core: ModuleType, fault: str) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    quads = quads + np.random.default_rng(5).normal(0.0, 0.3, quads.shape)
    if fault == "misplaced":
        # The map puts marker 8 eight centimetres from where it is.
        m.translations[1, 1] += 0.08
    else:
        # Marker 9's corners read one step round (a wrong orientation from the decoder).
        quads[2] = np.roll(quads[2], 1, axis=0)
    sols, used = solve(core, m, ids, quads)
    assert used == 2
    assert np.linalg.norm(sols[0].tvec - t) < 0.01
    assert sols[0].reprojection_error_px < 1.0


@pytest.mark.parametrize("core", BACKENDS)
def test_bad_input_is_a_clear_error(core: ModuleType) -> None:
    m = three_marker_map()
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    args = [m.half_lengths, m.rotations, m.translations, K, DIST]
    nan = quads.copy()
    nan[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"^corners_px: must be finite"):
        core.solve_marker_set_pose(ids, nan, *args)
    with pytest.raises(ValueError, match=r"^corners_px: expected one quad per id"):
        core.solve_marker_set_pose(ids, quads[:2], *args)
    with pytest.raises(ValueError, match=r"^half_lengths: expected shape"):
        core.solve_marker_set_pose(ids, quads, m.half_lengths[:2], *args[1:])
    with pytest.raises(ValueError, match=r"^corners_px: need at least one"):
        core.solve_marker_set_pose(
            [], np.zeros((0, 4, 2)), np.zeros(0), np.zeros((0, 3, 3)), np.zeros((0, 3)), K, DIST
        )
    with pytest.raises(TypeError, match=r"^ids\[1\]: expected an integer"):
        core.solve_marker_set_pose([7, 8.0, 9], quads, *args)
    with pytest.raises(ValueError, match=r"^ids\[0\]: must be an integer in"):
        core.solve_marker_set_pose([-1, 8, 9], quads, *args)
    bent = m.rotations.copy()
    bent[2, 0, 0] = 2.0
    with pytest.raises(ValueError, match=r"^rotations: marker 9: not a rotation matrix"):
        core.solve_marker_set_pose(ids, quads, m.half_lengths, bent, *args[2:])
    for h in (0.0, 51.0, 1e308):  # 1e308: twice it would overflow
        with pytest.raises(ValueError, match=r"^half_lengths: marker 8: must be in \(0, 50"):
            core.solve_marker_set_pose(ids, quads, np.array([0.1, h, 0.1]), *args[1:])
    flat = quads.copy()
    for q in flat:
        q[1] = q[0]
    with pytest.raises(ValueError, match=r"^corners_px: degenerate input: corners 0 and 1"):
        core.solve_marker_set_pose(ids, flat, *args)


def test_parity_on_random_maps_and_poses() -> None:
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 40:
        m = random_map(rng, int(rng.integers(2, 6)))
        R, t = random_camera(rng)
        ids, quads = observe(m, R, t, rng, float(rng.uniform(0.0, 1.5)))
        if not ids:
            continue
        if len(ids) >= 3 and rng.random() < 0.3:
            quads[-1] = np.roll(quads[-1], 1, axis=0)  # an outlier now and then
        a_sols, a_used = solve(RUST, m, ids, quads)
        b_sols, b_used = solve(PY, m, ids, quads)
        assert a_used == b_used
        assert len(a_sols) == len(b_sols)
        for a, b in zip(a_sols, b_sols, strict=True):
            np.testing.assert_allclose(a.rotation, b.rotation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.tvec, b.tvec, rtol=0, atol=1e-12)
            assert a.reprojection_error_px == pytest.approx(b.reprojection_error_px, abs=1e-9)
        checked += 1


# --- the per-frame core --------------------------------------------------------------------
def build(core: ModuleType, m: MarkerSetMap | None = None) -> Any:
    cfg = dataclasses.replace(FrameCoreConfig(), ambiguity_ratio=0.6)
    fc = make_frame_core(cfg, core, camera_matrix=K, dist_coeffs=DIST, marker_length_m=0.2)
    if m is not None:
        fc.set_marker_map(m.ids, m.half_lengths, m.rotations, m.translations)
    return fc


def fields(out: Any) -> tuple[Any, ...]:
    return (
        out.has_measurement,
        out.accepted,
        out.ambiguous,
        out.markers_used,
        out.reprojection_error_px,
        tuple(out.measured),
        tuple(out.state),
        out.vx_body_mps,
        out.vy_body_mps,
        out.yaw_rate_rad_s,
        out.lost,
        out.pose_error,
    )


@pytest.mark.parametrize("core", BACKENDS)
def test_process_is_process_markers_with_the_target_alone(core: ModuleType) -> None:
    """The same frames through `process` and through `process_markers` with a map holding
    only the target: the same outputs to the last bit (NaN compared as NaN)."""
    m = three_marker_map().subset([0])
    a, b = build(core), build(core, m)
    rng = np.random.default_rng(2)
    for k in range(12):
        R, t = random_camera(rng)
        ids, quads = observe(m, R, t, rng, 0.4)
        corners = quads[0] if ids and k % 5 else None
        ta = 0.05 * k
        out_a = a.process(corners, ta, ta + 0.02)
        ids_b = [7, 99] if corners is not None else []
        quads_b = np.stack([corners, corners]) if corners is not None else np.zeros((0, 4, 2))
        out_b = b.process_markers(ids_b, quads_b, ta, ta + 0.02)
        assert repr(fields(out_a)) == repr(fields(out_b))
        assert out_a.markers_used == (1 if corners is not None else 0)


@pytest.mark.parametrize("core", BACKENDS)
def test_process_markers_counts_the_markers_and_ignores_unknown_ids(core: ModuleType) -> None:
    m = three_marker_map()
    fc = build(core, m)
    assert list(fc.marker_ids) == [7, 8, 9]
    R, t = front_view()
    ids, quads = exact_views(m, R, t)
    out = fc.process_markers([42, *ids[1:]], quads, 0.0, 0.01)
    assert out.has_measurement and out.markers_used == 2 and not out.ambiguous
    out = fc.process_markers([42], quads[:1], 0.1, 0.11)
    assert not out.has_measurement and out.markers_used == 0 and out.pose_error == ""
    with pytest.raises(ValueError, match=r"^ids: marker 8 is observed twice"):
        fc.process_markers([8, 8], quads[:2], 0.2, 0.21)
    with pytest.raises(ValueError, match=r"^ids: marker 7 appears twice in the map"):
        fc.set_marker_map([7, 7], m.half_lengths[:2], m.rotations[:2], m.translations[:2])
    assert list(fc.marker_ids) == [7, 8, 9]


def test_process_markers_parity_on_random_sequences() -> None:
    rng = np.random.default_rng(4)
    for _ in range(4):
        m = random_map(rng, 4)
        a, b = build(RUST, m), build(PY, m)
        for k in range(15):
            R, t = random_camera(rng)
            ids, quads = observe(m, R, t, rng, 0.5)
            tk = 0.05 * k
            out_a = a.process_markers(ids, quads, tk, tk + 0.02)
            out_b = b.process_markers(ids, quads, tk, tk + 0.02)
            assert out_a.markers_used == out_b.markers_used
            assert out_a.has_measurement == out_b.has_measurement
            assert out_a.pose_error == out_b.pose_error
            np.testing.assert_allclose(out_a.state, out_b.state, rtol=0, atol=1e-9)
            np.testing.assert_allclose(out_a.measured, out_b.measured, rtol=0, atol=1e-9)
