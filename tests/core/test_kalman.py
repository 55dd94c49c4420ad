"""PoseKalman on both backends: known answers from filterpy and hand computation, gating,
wrap-around, decay, errors, and Rust/Python parity on random operation sequences."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cfvision.core import load_backend

RUST = load_backend("rust")
PY = load_backend("python")

# Thesis 4.7.2 / figures kalman_4_7_2: 4 measured axes (yaw, tx, tz, ty), R = 0.04 I,
# process noise scale 0.004 (here as the white-noise acceleration variance).
THESIS_R = 0.04
THESIS_Q = 0.004


def thesis_filter(core: ModuleType, **kw: Any) -> Any:
    args: dict[str, Any] = dict(gate_nis=math.inf, decay_alpha=1.0, n_max=10**6, initial_var=1.0)
    args.update(kw)
    return core.PoseKalman(4, [THESIS_Q] * 4, [THESIS_R] * 4, [True, False, False, False], **args)


def filterpy_thesis() -> KalmanFilter:
    kf = KalmanFilter(dim_x=8, dim_z=4)
    kf.x = np.zeros((8, 1))
    kf.P = np.eye(8)
    kf.H = np.zeros((4, 8))
    for axis in range(4):
        kf.H[axis, 2 * axis] = 1.0
    kf.R = np.eye(4) * THESIS_R
    return kf


def filterpy_predict(kf: KalmanFilter, dt: float) -> None:
    kf.F = np.kron(np.eye(4), np.array([[1.0, dt], [0.0, 1.0]]))
    kf.Q = np.kron(np.eye(4), Q_discrete_white_noise(dim=2, dt=dt, var=THESIS_Q))
    kf.predict()


def test_matches_filterpy_on_the_thesis_configuration(core: ModuleType) -> None:
    """Same predict/update sequence with real dt, partial and missing measurements -> same x
    and P as filterpy (Joseph form, Q_discrete_white_noise per axis) to 1e-9."""
    rng = np.random.default_rng(42)
    ours = thesis_filter(core, decay_alpha=0.85, n_max=10**6)
    ref = filterpy_thesis()
    t = 0.0
    truth = np.array([0.3, 0.05, 1.5, 0.2])
    rate = np.array([-0.02, 0.03, -0.05, 0.0])
    for step in range(200):
        dt = float(rng.uniform(0.02, 0.15))
        t += dt
        ours.predict(dt)
        filterpy_predict(ref, dt)
        z = truth + rate * t + rng.normal(0.0, 0.2, 4)
        kind = step % 10
        if kind == 7:  # marker missing: thesis velocity decay on both
            ours.mark_missed()
            ref.x[1::2] *= 0.85
        elif kind in (3, 8):  # only some axes valid
            mask = np.array([True, False, True, kind == 8])
            res = ours.update(z, mask)
            assert res.accepted
            idx = np.flatnonzero(mask)
            ref.update(z[idx].reshape(-1, 1), R=np.eye(idx.size) * THESIS_R, H=ref.H[idx])
        else:
            res = ours.update(z)
            ref.update(z.reshape(-1, 1))
            # filterpy's NIS is y' S^-1 y of the same update.
            y, S = ref.y.ravel(), ref.S
            assert res.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-9)
        np.testing.assert_allclose(ours.x, ref.x.ravel(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)
    assert abs(ours.x[0]) < math.pi  # yaw stayed away from the wrap: filterpy has none


def test_scalar_update_by_hand(core: ModuleType) -> None:
    kf = core.PoseKalman(1, [0.0], [0.04], [False])
    assert not kf.initialized
    res = kf.update(np.array([0.52]))
    # P = I, S = 1.04, K = [1/1.04, 0]: x = 0.5, P_pp = 0.04/1.04 (Joseph = textbook here).
    assert res.accepted and not res.forced
    assert res.nis == pytest.approx(0.52**2 / 1.04, rel=1e-14)
    assert kf.x[0] == pytest.approx(0.5, rel=1e-14)
    assert kf.P[0, 0] == pytest.approx(0.04 / 1.04, rel=1e-14)
    assert kf.initialized
    # Predict 0.5 s with q = 0: P = F P F' -> P_pp + dt^2 P_vv = 0.04/1.04 + 0.25.
    kf.predict(0.5)
    assert kf.P[0, 0] == pytest.approx(0.04 / 1.04 + 0.25, rel=1e-14)
    assert kf.P[0, 1] == pytest.approx(0.5, rel=1e-14)


def test_process_noise_is_white_noise_acceleration(core: ModuleType) -> None:
    q, dt = 0.3, 0.2
    kf = core.PoseKalman(1, [q], [0.01], [False], initial_var=1.0)
    kf.predict(dt)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    np.testing.assert_allclose(kf.P, F @ F.T + Q, rtol=1e-14)


def test_yaw_wraps_in_innovation_and_state(core: ModuleType) -> None:
    kf = core.PoseKalman(1, [0.0], [0.04], [True])
    kf.reset(np.array([math.pi - 0.05]))
    res = kf.update(np.array([-math.pi + 0.05]))
    # Innovation +0.1 rad across the cut, not -2pi + 0.1.
    assert res.nis == pytest.approx(0.01 / 1.04, rel=1e-9)
    expected = math.pi - 0.05 + 0.1 / 1.04 - 2 * math.pi
    assert kf.x[0] == pytest.approx(expected, rel=1e-9)
    # Prediction wraps the state too.
    kf.reset(np.array([math.pi - 0.01]))
    kf.update(np.array([math.pi - 0.01]))
    x = kf.x
    assert -math.pi <= kf.predicted_state(0.0)[0] < math.pi
    assert x[0] == pytest.approx(math.pi - 0.01)


def test_gate_rejects_outliers_then_forces(core: ModuleType) -> None:
    kf = core.PoseKalman(2, [0.1, 0.1], [0.01, 0.01], [False, False], max_rejections=2)
    kf.reset(np.zeros(2))
    kf.update(np.zeros(2))
    x_before, P_before = kf.x, kf.P
    outlier = np.array([0.0, 5.0])
    for i in (1, 2):
        res = kf.update(outlier)
        assert not res.accepted and not res.forced
        assert kf.rejections == i
        np.testing.assert_array_equal(kf.x, x_before)  # a rejection changes nothing else
        np.testing.assert_array_equal(kf.P, P_before)
    res = kf.update(outlier)
    assert res.accepted and res.forced
    assert kf.rejections == 0
    assert kf.x[2] > 1.0


def test_gate_on_a_subset_uses_its_degrees_of_freedom(core: ModuleType) -> None:
    kf = core.PoseKalman(4, [0.1] * 4, [0.01] * 4, [False] * 4, gate_nis=16.0)
    gates = kf.gates
    assert gates[3] == 16.0
    # Exact chi-square tails for even dof: 4 dof: e^{-x/2}(1 + x/2); 2 dof: e^{-x/2}.
    tail = math.exp(-8.0) * (1.0 + 8.0)
    assert gates[1] == pytest.approx(-2.0 * math.log(tail), rel=0.01)
    # A 1-axis innovation of NIS 10 passes the 4-axis gate but fails the 1-dof one (~8.8).
    kf.reset(np.zeros(4))
    S = 1.0 + 0.01
    z = np.array([math.sqrt(10.0 * S), 0.0, 0.0, 0.0])
    res = kf.update(z, np.array([True, False, False, False]))
    assert res.nis == pytest.approx(10.0, rel=1e-12)
    assert not res.accepted


def test_velocity_decays_for_n_max_frames_then_lost(core: ModuleType) -> None:
    kf = core.PoseKalman(1, [1.0], [0.01], [False], decay_alpha=0.85, n_max=3)
    kf.reset(np.array([0.0]))
    for k in range(1, 6):
        kf.predict(0.1)
        kf.update(np.array([0.1 * k]))
    v0 = kf.x[1]
    assert v0 > 0.5
    for k in range(1, 4):
        kf.predict(0.1)
        kf.mark_missed()
        assert kf.x[1] == pytest.approx(v0 * 0.85**k, rel=1e-12)
        assert kf.coasting and not kf.lost and kf.missed == k
    kf.predict(0.1)
    kf.mark_missed()
    assert kf.lost and not kf.coasting
    assert kf.x[1] == 0.0
    kf.update(np.array([0.9]))
    assert not kf.lost and kf.missed == 0


def test_predicted_state_is_side_effect_free(core: ModuleType) -> None:
    kf = thesis_filter(core)
    kf.reset(np.array([0.1, 0.2, 1.0, 0.0]))
    kf.predict(0.1)
    kf.update(np.array([0.12, 0.21, 0.98, 0.0]))
    x, P = kf.x, kf.P
    ahead = kf.predicted_state(0.25)
    np.testing.assert_array_equal(kf.x, x)
    np.testing.assert_array_equal(kf.P, P)
    np.testing.assert_allclose(ahead[0::2], x[0::2] + 0.25 * x[1::2], rtol=1e-12)
    np.testing.assert_array_equal(ahead[1::2], x[1::2])


def test_singular_innovation_covariance_is_a_value_error(core: ModuleType) -> None:
    kf = core.PoseKalman(1, [0.0], [0.0], [False])
    kf.update(np.array([1.0]))  # R = 0: perfect measurement, position variance 0
    with pytest.raises(ValueError, match="innovation covariance S"):
        kf.update(np.array([1.0]))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(n_axes=0, accel_noise=[], meas_noise=[], angular=[]), "n_axes"),
        (dict(accel_noise=[1.0]), "accel_noise"),
        (dict(meas_noise=[1.0, -1.0]), "meas_noise"),
        (dict(meas_noise=[1.0, float("nan")]), "meas_noise"),
        (dict(angular=[True]), "angular"),
        (dict(gate_nis=0.0), "gate_nis"),
        (dict(gate_nis=float("nan")), "gate_nis"),
        (dict(decay_alpha=1.2), "decay_alpha"),
        (dict(max_rejections=-1), "max_rejections"),
        (dict(n_max=-2), "n_max"),
        (dict(initial_var=0.0), "initial_var"),
    ],
)
def test_bad_configuration_names_the_argument(
    core: ModuleType, kwargs: dict[str, Any], name: str
) -> None:
    args: dict[str, Any] = dict(n_axes=2, accel_noise=[1.0, 1.0], meas_noise=[0.1, 0.1])
    args["angular"] = [True, False]
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        core.PoseKalman(**args)


def test_bad_calls_name_the_argument(core: ModuleType) -> None:
    kf = core.PoseKalman(2, [1.0, 1.0], [0.1, 0.1], [True, False])
    for dt in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt_s"):
            kf.predict(dt)
    with pytest.raises(ValueError, match="dt_s"):
        kf.predicted_state(-1.0)
    with pytest.raises(ValueError, match="z"):
        kf.update(np.zeros(3))
    with pytest.raises(ValueError, match="z"):
        kf.update(np.array([0.0, float("nan")]))
    with pytest.raises(TypeError, match="z"):
        kf.update(np.zeros(2, dtype=np.float32))
    with pytest.raises(TypeError, match="z"):
        kf.update([0.0, 0.0])
    with pytest.raises(ValueError, match="mask"):
        kf.update(np.zeros(2), np.array([False, False]))
    with pytest.raises(ValueError, match="mask"):
        kf.update(np.zeros(2), np.array([True]))
    with pytest.raises(TypeError, match="mask"):
        kf.update(np.zeros(2), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="z"):
        kf.reset(np.zeros(1))
    assert not kf.initialized  # nothing changed by the failed calls


# --- parity ---------------------------------------------------------------------------------

N_AXES = st.integers(1, 5)


@st.composite
def scenarios(
    draw: st.DrawFn, process_noise: bool = True
) -> tuple[dict[str, Any], list[tuple[Any, ...]]]:
    n = draw(N_AXES)
    accel = st.floats(1e-3, 10.0) if process_noise else st.just(0.0)
    meas = st.floats(1e-4, 10.0) if process_noise else st.floats(1e-2, 10.0)
    config: dict[str, Any] = dict(
        n_axes=n,
        # A zero measurement variance makes the filter an exact interpolator whose velocity is
        # a difference quotient of rounding residuals: ill-posed, so both backends cannot agree
        # to 1e-9 there. It has its own test (singular innovation covariance). No process noise
        # with a near-exact measurement comes close to that (CI found NIS 1.5e-9 apart with
        # accel 0 and a variance of 1e-4): the process noise is kept off zero here, and
        # zero process noise has its own test with the variance kept off zero.
        accel_noise=draw(st.lists(accel, min_size=n, max_size=n)),
        meas_noise=draw(st.lists(meas, min_size=n, max_size=n)),
        angular=draw(st.lists(st.booleans(), min_size=n, max_size=n)),
        gate_nis=draw(st.sampled_from([math.inf, 0.5, 4.0, 16.0, 100.0])),
        max_rejections=draw(st.integers(0, 4)),
        decay_alpha=draw(st.floats(0.0, 1.0)),
        n_max=draw(st.integers(0, 6)),
        initial_var=draw(st.floats(1e-3, 100.0)),
    )
    # Measurements near +-pi so angular axes cross the cut often.
    value = st.one_of(
        st.floats(-20.0, 20.0),
        st.floats(math.pi - 0.3, math.pi + 0.3),
        st.floats(-math.pi - 0.3, -math.pi + 0.3),
    )
    op = st.one_of(
        st.tuples(st.just("predict"), st.floats(1e-4, 2.0)),
        st.tuples(
            st.just("update"),
            st.lists(value, min_size=n, max_size=n),
            st.one_of(st.none(), st.lists(st.booleans(), min_size=n, max_size=n)),
        ),
        st.tuples(st.just("missed")),
        st.tuples(st.just("reset"), st.one_of(st.none(), st.lists(value, min_size=n, max_size=n))),
        st.tuples(st.just("ahead"), st.floats(0.0, 1.0)),
    )
    ops = draw(st.lists(op, min_size=1, max_size=30))
    return config, ops


def close_angle_aware(a: np.ndarray, b: np.ndarray, angular: list[bool]) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    diff = a - b
    for axis, ang in enumerate(angular):
        if ang:  # +pi and -pi are the same angle: compare on the circle
            i = 2 * axis
            diff[i] = (diff[i] + math.pi) % (2 * math.pi) - math.pi
    tol = 1e-9 * np.maximum(np.abs(a), np.abs(b)) + 1e-12
    assert np.all(np.abs(diff) <= tol), (a, b)


def run_op(kf: Any, op: tuple[Any, ...]) -> Any:
    kind = op[0]
    try:
        if kind == "predict":
            return kf.predict(op[1])
        if kind == "update":
            mask = None if op[2] is None else np.array(op[2], dtype=bool)
            res = kf.update(np.array(op[1]), mask)
            return (res.accepted, res.forced, res.nis)
        if kind == "missed":
            return kf.mark_missed()
        if kind == "reset":
            return kf.reset(None if op[1] is None else np.array(op[1]))
        return ("ahead", kf.predicted_state(op[1]))
    except ValueError as err:
        return ("error", str(err).split(":")[0])


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_parity_rust_python(scenario: tuple[dict[str, Any], list[tuple[Any, ...]]]) -> None:
    check_parity(*scenario)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(process_noise=False))
def test_parity_without_process_noise(
    scenario: tuple[dict[str, Any], list[tuple[Any, ...]]],
) -> None:
    """A constant-velocity filter with no process noise (a still target taken as exactly
    still): the covariance only shrinks, so this is where rounding grows most."""
    check_parity(*scenario)


def check_parity(config: dict[str, Any], ops: list[tuple[Any, ...]]) -> None:
    rust, py = RUST.PoseKalman(**config), PY.PoseKalman(**config)
    np.testing.assert_allclose(rust.gates, py.gates, rtol=1e-12)
    for op in ops:
        out_r, out_p = run_op(rust, op), run_op(py, op)
        if isinstance(out_r, tuple) and out_r and out_r[0] == "ahead":
            assert out_p[0] == "ahead"
            close_angle_aware(out_r[1], out_p[1], config["angular"])
        elif isinstance(out_r, tuple) and len(out_r) == 3 and isinstance(out_r[0], bool):
            assert out_r[:2] == out_p[:2]
            assert out_r[2] == pytest.approx(out_p[2], rel=1e-9, abs=1e-12)
        else:
            assert out_r == out_p
        close_angle_aware(rust.x, py.x, config["angular"])
        np.testing.assert_allclose(rust.P, py.P, rtol=1e-9, atol=1e-12)
        assert (rust.initialized, rust.lost, rust.coasting) == (
            py.initialized,
            py.lost,
            py.coasting,
        )
        assert (rust.missed, rust.rejections) == (py.missed, py.rejections)
