"""The core's vehicle step against its Python twin, to the bit: random setpoints in every mode,
motors cut and restored, wind, a moved stand, a take-off platform, ground effect, walls."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cfvision import _cfcore
from cfvision.core.twin.vehicle import VehicleCore as TwinVehicleCore
from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.geometry import Geometry, marker_stand, takeoff_platform
from cfvision.sim.physics.vehicle import (
    OnboardEstimate,
    Vehicle,
    VehicleConfig,
    core_geometry,
    core_params,
)
from cfvision.sim.stand import StandOffset
from cfvision.sim.wire.setpoint import Mode, Setpoint

STATE = [
    "x", "y", "z", "vx", "vy", "vz", "yaw", "yaw_rate", "_yaw_acc", "on_ground", "crashed",
    "t_s", "_ax_c", "_ay_c", "_vi_bx", "_vi_by", "thrust_n", "motor_command", "_az_c",
    "_z_integral", "_gyro_bias", "_flow_bias_x", "_flow_bias_y", "_flow_nx", "_flow_ny",
    "_range_timer", "range_m", "roll", "pitch", "roll_rate", "pitch_rate", "_f_last",
    "_flow_drift", "specific_force_body", "_noise_left",
]  # fmt: skip
DT = 0.002


def _same(a: object, b: object) -> bool:
    """Equal to the bit (NaN equal to NaN, 0.0 not equal to -0.0)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a.hex() == b.hex()
    return type(a) is type(b) and a == b


def _setpoint(rng: np.random.Generator) -> Setpoint:
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    return Setpoint(
        mode_xy=Mode(int(rng.integers(0, 3))),
        mode_z=Mode(int(rng.choice([0, 1, 1, 2]))),
        mode_yaw=Mode(int(rng.integers(0, 3))),
        x_m=u(-1, 3),
        y_m=u(-1, 1),
        z_m=u(0, 1.2),
        vx_mps=u(-1.5, 1.5),
        vy_mps=u(-1.5, 1.5),
        vz_mps=u(-1, 1),
        velocity_body=bool(rng.integers(0, 2)),
        roll_deg=u(-30, 30),
        pitch_deg=u(-30, 30),
        yaw_deg=u(-360, 360),
        yaw_rate_deg_s=u(-200, 200),
        thrust=u(0, 65535),
    )


def _pair(seed: int) -> tuple[_cfcore.VehicleCore, TwinVehicleCore, Geometry]:
    rng = np.random.default_rng(seed)
    config = VehicleConfig(
        ground_effect=float(rng.choice([0.0, 1.0])),
        velocity_integral_time_s=float(rng.choice([0.0, 0.8])),
        flow_height_from_estimate=bool(rng.integers(0, 2)),
        flow_scale_error=float(rng.uniform(-0.05, 0.05)),
        ground_friction=float(rng.choice([0.6, math.inf])),
    )
    stand = marker_stand(0.5, 0.2, 0.02, 0.01)
    offset = StandOffset(float(rng.uniform(-0.3, 0.3)), 0.1, 0.0, float(rng.uniform(-40, 40)))
    geometry = Geometry(
        obstacles=(stand,), surfaces=(takeoff_platform(1.0, 0.0, 0.1),)
    ).with_stand_at(offset)
    cores = (_cfcore.VehicleCore(), TwinVehicleCore())
    for core in cores:
        core._configure(core_params(config), DT, 3, 2)
        core._set_geometry(*core_geometry(geometry))
        core.x, core.y, core.z = 1.0, 0.0, 0.1
        core._gyro_bias, core._flow_drift = 0.01, (0.002, -0.001)
        core.specific_force_body = (0.0, 0.0, 9.81)
    return cores[0], cores[1], geometry


@pytest.mark.parametrize("seed", range(6))
def test_the_core_step_is_the_twins_to_the_bit(seed: int) -> None:
    rust, twin, _ = _pair(seed)
    rng = np.random.default_rng(100 + seed)
    ests = (OnboardEstimate(z_m=0.1), OnboardEstimate(z_m=0.1))
    events = {"touchdown": 0, "crash": 0, "air": 0}
    sp = _setpoint(rng)
    motors, wind = True, (0.0, 0.0, 0.0)
    for k in range(1, 4001):
        if k % 150 == 0:
            sp = _setpoint(rng)
            motors = bool(rng.random() < 0.85)
            wind = tuple(float(w) for w in rng.normal(0.0, 0.5, 3))  # type: ignore[assignment]
        draws = rng.standard_normal(5).tolist()
        rust._push_noise(draws)
        twin._push_noise(draws)
        voltage = 3.7 + 0.4 * math.sin(k / 300.0)
        outs = [
            core._step(est, sp, motors, k * DT, wind, voltage)
            for core, est in zip((rust, twin), ests, strict=True)
        ]
        assert _same(outs[0], outs[1]), (k, outs)
        assert dataclasses.astuple(ests[0]) == dataclasses.astuple(ests[1]), k
        for name in STATE:
            assert _same(getattr(rust, name), getattr(twin, name)), (k, name)
        events["touchdown"] += outs[0][1] is not None
        events["crash"] += outs[0][2] is not None
        events["air"] += not rust.on_ground
    # The sequence flew, landed and (some seeds) crashed: the branches were exercised.
    assert events["air"] > 100 and events["touchdown"] >= 1, events


def test_a_step_without_noise_or_configuration_is_refused() -> None:
    for core in (_cfcore.VehicleCore(), TwinVehicleCore()):
        with pytest.raises(RuntimeError, match="_configure"):
            core._step(OnboardEstimate(), Setpoint(), True, DT, (0.0, 0.0, 0.0), 4.0)
        core._configure(core_params(VehicleConfig()), DT, 0, 0)
        with pytest.raises(RuntimeError, match="noise draws left"):
            core._step(OnboardEstimate(), Setpoint(), True, DT, (0.0, 0.0, 0.0), 4.0)
        with pytest.raises(RuntimeError, match="no noise draws left"):
            core._draw()


def test_configure_names_a_missing_or_bad_parameter() -> None:
    core = _cfcore.VehicleCore()
    params = core_params(VehicleConfig())
    del params["drag_per_s"]
    with pytest.raises(ValueError, match="drag_per_s"):
        core._configure(params, DT, 0, 0)
    with pytest.raises(ValueError, match="dt_s"):
        core._configure(core_params(VehicleConfig()), 0.0, 0, 0)


def test_the_vehicle_names_what_it_hit() -> None:
    """A crash into the stand is reported by the stand's name (the core gives an index)."""
    stand = marker_stand(0.5, 0.2, 0.02, 0.01)
    v = Vehicle(
        VehicleConfig(),
        Geometry(obstacles=(stand,)),
        x_m=0.3,
        y_m=0.0,
        yaw_rad=math.pi,
        dt_s=DT,
        rng=np.random.default_rng(0),
        battery=Battery(),
    )
    v.on_ground, v.z, v.vx = False, 0.4, -3.0
    for k in range(1, 200):
        v.step(Setpoint(), False, k * DT)
        if v.crashed:
            break
    assert v.crashed and v.crash_reason == "hit the marker stand"


def test_the_twin_s_constants_are_the_simulator_s() -> None:
    """The twin may not import from sim (layering), so it keeps copies of gravity and the
    thrust scale; the parity above pins the core's copies to the twin's, this pins the twin's
    to the simulator's (a changed copy would step a vehicle the configuration does not
    describe)."""
    from cfvision.core.twin import vehicle as twin_vehicle
    from cfvision.sim.physics import vehicle_config
    from cfvision.sim.wire import setpoint

    assert twin_vehicle.G_MPS2 == vehicle_config.G_MPS2
    assert twin_vehicle.THRUST_FULL_SCALE == setpoint.THRUST_FULL_SCALE
