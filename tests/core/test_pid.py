"""Pid on both backends: a sequence computed by hand, simple-pid where the semantics match,
anti-windup, limits, hold/reset, errors, and Rust/Python parity on random sequences."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
import pytest
import simple_pid
from hypothesis import given, settings
from hypothesis import strategies as st

from cfvision.core import load_backend

RUST = load_backend("rust")
PY = load_backend("python")


def test_hand_computed_sequence(core: ModuleType) -> None:
    pid = core.Pid(kp=2.0, ki=0.5, kd=0.1)
    # t = 0: P = 2 * (1 - 0) = 2; no dt yet, so no I and no D.
    assert pid.step(1.0, 0.0, 0.0) == pytest.approx(2.0, abs=1e-15)
    assert pid.components == (2.0, 0.0, 0.0, 0.0)
    # t = 0.1: e = 0.8 -> P = 1.6; I = 0.5 * 0.8 * 0.1 = 0.04; D = -0.1 * (0.2 - 0) / 0.1 = -0.2.
    assert pid.step(1.0, 0.2, 0.1) == pytest.approx(1.44, abs=1e-12)
    np.testing.assert_allclose(pid.components, (1.6, 0.04, -0.2, 0.0), atol=1e-12)
    # t = 0.3 (dt 0.2): e = 0.5 -> P = 1.0; I = 0.04 + 0.5 * 0.5 * 0.2 = 0.09;
    # D = -0.1 * 0.3 / 0.2 = -0.15.
    assert pid.step(1.0, 0.5, 0.3) == pytest.approx(0.94, abs=1e-12)
    # t = 0.35 (dt 0.05), feed-forward 0.3: e = 0.4 -> P = 0.8; I = 0.09 + 0.5 * 0.4 * 0.05 = 0.1;
    # D = -0.1 * 0.1 / 0.05 = -0.2; u = 0.8 + 0.1 - 0.2 + 0.3 = 1.0.
    assert pid.step(1.0, 0.6, 0.35, feedforward=0.3) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(pid.components, (0.8, 0.1, -0.2, 0.3), atol=1e-12)
    assert pid.last_output == pytest.approx(1.0, abs=1e-12)


def test_hand_computed_proportional_on_measurement_with_filtered_derivative(
    core: ModuleType,
) -> None:
    pid = core.Pid(kp=2.0, ki=0.5, kd=0.1, beta=0.0, derivative_tau_s=0.1)
    # beta = 0: P = -kp y, the setpoint reaches the output only through I (thesis eq. 5.1).
    assert pid.step(1.0, 0.0, 0.0) == pytest.approx(0.0, abs=1e-15)
    # t = 0.1: P = -0.4; I = 0.04; raw D = -0.2, low-pass 0 + 0.1 / (0.1 + 0.1) * (-0.2) = -0.1.
    assert pid.step(1.0, 0.2, 0.1) == pytest.approx(-0.46, abs=1e-12)
    # t = 0.3: P = -1.0; I = 0.09; raw D = -0.15, low-pass -0.1 + 0.2 / 0.3 * (-0.05).
    expected = -1.0 + 0.09 + (-0.1 + (0.2 / 0.3) * -0.05)
    assert pid.step(1.0, 0.5, 0.3) == pytest.approx(expected, abs=1e-12)


def simple_pid_pair(
    core: ModuleType, kp: float, ki: float, kd: float, pom: bool, t0: float
) -> tuple[Any, simple_pid.PID, list[float]]:
    clock = [t0]
    ref = simple_pid.PID(
        kp,
        ki,
        kd,
        setpoint=0.0,
        sample_time=None,
        proportional_on_measurement=pom,
        differential_on_measurement=True,
        time_fn=lambda: clock[0],
    )
    ours = core.Pid(kp, ki, kd, beta=0.0 if pom else 1.0)
    return ours, ref, clock


@pytest.mark.parametrize("pom", [False, True], ids=["p_on_error", "p_on_measurement"])
def test_agrees_with_simple_pid_without_limits(core: ModuleType, pom: bool) -> None:
    """simple-pid 2.0 (derivative on measurement, no limits): the same outputs; with
    proportional-on-measurement its P is -kp (y - y0), ours -kp y: a constant kp y0 apart."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        kp, ki, kd = rng.uniform(0.0, 5.0, 3)
        t = float(rng.uniform(0.0, 100.0))
        ours, ref, clock = simple_pid_pair(core, kp, ki, kd, pom, t)
        y0 = None
        for k in range(50):
            if k:
                t += float(rng.uniform(0.005, 0.2))
            clock[0] = t
            setpoint = 1.5 if k < 25 else -0.5
            y = float(rng.uniform(-2.0, 2.0))
            y0 = y if y0 is None else y0
            ref.setpoint = setpoint
            want = ref(y)
            # simple-pid's first call integrates over its 1e-16 s dt floor: negligible.
            offset = -kp * y0 if pom else 0.0
            got = ours.step(setpoint, y, t)
            assert got == pytest.approx(want + offset, rel=1e-9, abs=1e-9)


def test_clamping_keeps_the_integrator_out_of_saturation(core: ModuleType) -> None:
    pid = core.Pid(kp=2.0, ki=1.0, output_min=-1.0, output_max=1.0)
    assert pid.step(1.0, 0.0, 0.0) == 1.0
    for k in range(1, 50):
        assert pid.step(1.0, 0.0, 0.1 * k) == 1.0
    assert pid.integral == 0.0  # all integration dropped while pushing into the limit
    # The error reverses: the output leaves the limit at once, no wound-up integral to unwind.
    assert pid.step(1.0, 1.2, 5.0) == pytest.approx(2.0 * -0.2 + 1.0 * -0.2 * 0.1, abs=1e-12)
    # Integration that pulls out of saturation is kept.
    pid.reset()
    pid.step(0.0, 0.0, 0.0)
    pid.step(0.0, 0.0, 0.1)
    pid.step(5.0, 0.0, 0.2)  # saturates high, integral frozen at 0
    assert pid.integral == 0.0


def test_back_calculation_settles_at_its_fixed_point(core: ModuleType) -> None:
    """In steady saturation the integrator settles where v - u = ki e Tt (Astrom-Hagglund):
    kp = 1, ki = 2, Tt = 0.5, r = 3, y = 0, u = 1 -> v = 4, I = v - P = 1."""
    pid = core.Pid(
        kp=1.0,
        ki=2.0,
        output_min=-1.0,
        output_max=1.0,
        anti_windup="back_calculation",
        tracking_time_s=0.5,
    )
    for k in range(2000):
        assert pid.step(3.0, 0.0, 0.01 * k) == 1.0
    assert pid.components[1] == pytest.approx(1.0, rel=1e-9)
    # By hand for the first steps: I used 0.2 at dt = 0.1, then 0.2 + (1 - 2.2) * 0.1 / 0.5.
    pid = core.Pid(
        kp=1.0,
        ki=1.0,
        output_min=-1.0,
        output_max=1.0,
        anti_windup="back_calculation",
        tracking_time_s=0.5,
    )
    pid.step(2.0, 0.0, 0.0)
    pid.step(2.0, 0.0, 0.1)
    assert pid.components[1] == pytest.approx(0.2, abs=1e-12)
    assert pid.integral == pytest.approx(-0.04, abs=1e-12)


def test_default_tracking_time(core: ModuleType) -> None:
    # Ti = kp / ki = 2, Td = kd / kp = 0.125 -> sqrt(Ti Td) = 0.5; without D, Ti.
    assert core.Pid(2.0, 1.0, 0.25).tracking_time_s == pytest.approx(0.5)
    assert core.Pid(2.0, 1.0).tracking_time_s == pytest.approx(2.0)
    assert math.isinf(core.Pid(2.0).tracking_time_s)


def test_rate_limit_and_output_limits(core: ModuleType) -> None:
    pid = core.Pid(kp=1.0, rate_limit=2.0, output_min=-0.5, output_max=0.8)
    assert pid.step(0.3, 0.0, 0.0) == pytest.approx(0.3)  # first call: no rate history
    assert pid.step(5.0, 0.0, 0.1) == pytest.approx(0.5)  # +2/s * 0.1 s
    assert pid.step(5.0, 0.0, 0.2) == pytest.approx(0.7)
    assert pid.step(5.0, 0.0, 0.3) == pytest.approx(0.8)  # output limit
    assert pid.step(-5.0, 0.0, 1.3) == pytest.approx(-0.5)  # 2/s * 1 s reaches the low limit
    assert pid.components[0] == pytest.approx(-5.0)  # components are before saturation


def test_hold_and_reset(core: ModuleType) -> None:
    pid = core.Pid(kp=1.0, ki=1.0, kd=0.2, rate_limit=1.0)
    pid.step(1.0, 0.0, 0.0)
    pid.step(1.0, 0.0, 0.1)
    integral = pid.integral
    pid.hold(0.5, 0.2)
    pid.hold(0.5, 0.3)
    assert pid.integral == integral
    assert pid.last_output == 0.0 and pid.components == (0.0, 0.0, 0.0, 0.0)
    # Resumes with dt from the last hold and is rate limited from 0: 1/s * 0.1 s.
    assert pid.step(1.0, 0.5, 0.4) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="t_s"):
        pid.hold(0.5, 0.4)
    pid.reset()
    assert pid.integral == 0.0 and pid.last_output == 0.0
    assert pid.step(1.0, 0.5, 0.0) == pytest.approx(0.5)  # time may start again after reset


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(kp=-1.0), "kp"),
        (dict(ki=-0.1), "ki"),
        (dict(kd=float("nan")), "kd"),
        (dict(beta=1.5), "beta"),
        (dict(derivative_tau_s=-1.0), "derivative_tau_s"),
        (dict(output_min=1.0, output_max=-1.0), "output_min"),
        (dict(output_min=1.0, output_max=1.0), "output_min"),
        (dict(output_max=float("nan")), "output_max"),
        (dict(rate_limit=0.0), "rate_limit"),
        (dict(anti_windup="none"), "anti_windup"),
        (dict(tracking_time_s=-1.0), "tracking_time_s"),
        (dict(kp=0.0, ki=1.0, anti_windup="back_calculation"), "tracking_time_s"),
    ],
)
def test_bad_configuration_names_the_argument(
    core: ModuleType, kwargs: dict[str, Any], name: str
) -> None:
    args: dict[str, Any] = dict(kp=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        core.Pid(**args)


def test_bad_steps_name_the_argument_and_change_nothing(core: ModuleType) -> None:
    pid = core.Pid(kp=1.0, ki=1.0)
    pid.step(1.0, 0.0, 1.0)
    before = (pid.integral, pid.last_output, pid.components)
    with pytest.raises(ValueError, match="t_s"):
        pid.step(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="t_s"):
        pid.step(1.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="t_s"):
        pid.step(1.0, 0.0, float("nan"))
    with pytest.raises(ValueError, match="measurement"):
        pid.step(1.0, float("inf"), 2.0)
    with pytest.raises(ValueError, match="setpoint"):
        pid.step(float("nan"), 0.0, 2.0)
    with pytest.raises(ValueError, match="feedforward"):
        pid.step(1.0, 0.0, 2.0, feedforward=float("nan"))
    assert (pid.integral, pid.last_output, pid.components) == before


# --- parity ---------------------------------------------------------------------------------


@st.composite
def pid_scenarios(draw: st.DrawFn) -> tuple[dict[str, Any], list[tuple[Any, ...]]]:
    gain = st.floats(0.0, 10.0)
    config: dict[str, Any] = dict(
        kp=draw(gain),
        ki=draw(gain),
        kd=draw(gain),
        beta=draw(st.floats(0.0, 1.0)),
        derivative_tau_s=draw(st.sampled_from([0.0, 0.01, 0.1, 1.0])),
        anti_windup=draw(st.sampled_from(["clamp", "back_calculation"])),
        tracking_time_s=draw(st.sampled_from([0.0, 0.05, 0.5])),
        rate_limit=draw(st.sampled_from([math.inf, 0.5, 5.0])),
    )
    if draw(st.booleans()):
        lo = draw(st.floats(-5.0, 0.0))
        config.update(output_min=lo, output_max=lo + draw(st.floats(0.1, 5.0)))
    value = st.floats(-10.0, 10.0)
    op = st.one_of(
        st.tuples(st.just("step"), st.floats(1e-3, 0.5), value, value, st.floats(-1.0, 1.0)),
        st.tuples(st.just("step"), st.just(0.0), value, value, st.just(0.0)),  # bad: same t
        st.tuples(st.just("hold"), st.floats(1e-3, 0.5), value),
        st.tuples(st.just("reset")),
    )
    return config, draw(st.lists(op, min_size=1, max_size=40))


def run_pid_op(pid: Any, t: float, op: tuple[Any, ...]) -> tuple[float, Any]:
    try:
        if op[0] == "step":
            t += op[1]
            return t, pid.step(op[2], op[3], t, op[4])
        if op[0] == "hold":
            t += op[1]
            return t, pid.hold(op[2], t)
        pid.reset()
        return t, None
    except ValueError as err:
        return t, ("error", str(err).split(":")[0])


@settings(max_examples=600, deadline=None)
@given(pid_scenarios())
def test_parity_rust_python(scenario: tuple[dict[str, Any], list[tuple[Any, ...]]]) -> None:
    config, ops = scenario
    try:
        rust = RUST.Pid(**config)
    except ValueError as err:
        with pytest.raises(ValueError, match=str(err).split(":")[0]):
            PY.Pid(**config)
        return
    py = PY.Pid(**config)
    assert rust.tracking_time_s == pytest.approx(py.tracking_time_s, rel=1e-12)
    t_r = t_p = 0.0
    for op in ops:
        t_r, out_r = run_pid_op(rust, t_r, op)
        t_p, out_p = run_pid_op(py, t_p, op)
        if isinstance(out_r, float):
            assert out_r == pytest.approx(out_p, rel=1e-9, abs=1e-12)
        else:
            assert out_r == out_p
        np.testing.assert_allclose(rust.components, py.components, rtol=1e-9, atol=1e-12)
        assert rust.integral == pytest.approx(py.integral, rel=1e-9, abs=1e-12)
