"""Wind against the drag model and the closed loops' steady states, turbulence's statistics,
gusts along the components they give, and the skid of a touchdown, all measured on the
simulator's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.sim.faults import Fault
from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.geometry import Geometry
from cfvision.sim.physics.vehicle import G_MPS2, Vehicle, VehicleConfig
from cfvision.sim.physics.wind import Wind, WindConfig
from cfvision.sim.wire.setpoint import Mode, Setpoint
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import World
from tests.sim.test_sim_firmware import Radio, hover_for

DT = 0.002
QUIET = {
    "flow_noise_mps": 0.0,
    "flow_bias_mps": 0.0,
    "gyro_bias_deg_s": 0.0,
    "range_noise_m": 0.0,
    "range_bias_m": 0.0,
}


# The velocity loop without the firmware's slow integral: its steady states in closed form.
PROPORTIONAL = {**QUIET, "velocity_integral_time_s": 0.0}


def make(**config: float) -> Vehicle:
    return Vehicle(
        VehicleConfig(**(config or QUIET)),  # type: ignore[arg-type]
        Geometry(),
        x_m=1.0,
        y_m=0.0,
        yaw_rad=0.3,
        dt_s=DT,
        rng=np.random.default_rng(0),
        battery=Battery(),
    )


def fly(v: Vehicle, sp: Setpoint, duration_s: float, wind: tuple[float, float, float]) -> None:
    for _ in range(round(duration_s / DT)):
        v.step(sp, True, v.t_s + DT, wind_mps=wind)


HOVER = Setpoint(mode_xy=Mode.VELOCITY, mode_z=Mode.ABS, mode_yaw=Mode.VELOCITY, z_m=0.5)


def test_steady_wind_under_hover_setpoints_drifts_as_the_velocity_loop_predicts() -> None:
    """The velocity loop a' = wn^2 (0 - v) - 2 zeta wn a against a drag push d = drag w
    settles at v = 2 zeta d / wn with the thrust tilted to a = -d: into the wind (without the
    integral, which takes tens of seconds: see the next test)."""
    v = make(**PROPORTIONAL)
    fly(v, HOVER, 5.0, (0.0, 0.0, 0.0))
    wind = (0.6, -0.8, 0.0)  # 1 m/s
    fly(v, HOVER, 6.0, wind)
    c = v.config
    k = 2.0 * c.velocity_zeta * c.drag_per_s / c.velocity_wn_rad_s
    assert (v.vx, v.vy) == pytest.approx((k * wind[0], k * wind[1]), abs=2e-3)
    tilt = math.acos(math.cos(v.roll) * math.cos(v.pitch))
    assert tilt == pytest.approx(math.atan(c.drag_per_s * 1.0 / G_MPS2), abs=2e-3)
    # Leaning into the wind: the thrust's horizontal part points against it.
    fx, fy = v.specific_force_body[:2]
    c_yaw, s_yaw = math.cos(v.yaw), math.sin(v.yaw)
    fwx, fwy = c_yaw * fx - s_yaw * fy, s_yaw * fx + c_yaw * fy
    assert fwx * wind[0] + fwy * wind[1] == pytest.approx(-c.drag_per_s * 1.0, rel=0.02)


def test_the_velocity_integral_works_a_steady_push_off_at_the_firmware_s_rate() -> None:
    """With the firmware's velocity PI (kp 25, ki 1: an integral time of 25 s) the drift
    under a steady wind decays as k exp(-t / 25 s) from the proportional loop's k = 2 zeta d
    / wn: the slow mode of a' = wn^2 (e + I / T) - 2 zeta wn a with I' = e."""
    v = make()
    c = v.config
    assert c.velocity_integral_time_s == 25.0
    fly(v, HOVER, 5.0, (0.0, 0.0, 0.0))
    wind = (0.0, 1.0, 0.0)
    k = 2.0 * c.velocity_zeta * c.drag_per_s / c.velocity_wn_rad_s
    t = 0.0
    for t_next in (6.0, 12.0, 18.0):  # (before it reaches the wall 3 m away)
        fly(v, HOVER, t_next - t, wind)
        t = t_next
        assert v.vy == pytest.approx(k * math.exp(-t / 25.0), rel=0.05, abs=1e-4)
    assert abs(v.vx) < 1e-3
    # on the floor the integral is cleared: a new flight starts from nothing
    v.step(Setpoint(), False, v.t_s + DT)
    fly(v, Setpoint(), 3.0, (0.0, 0.0, 0.0))
    assert v.on_ground
    assert (v._vi_bx, v._vi_by) == (0.0, 0.0)


def test_steady_wind_under_position_hold_offsets_as_predicted() -> None:
    """Holding a position, the proportional loops settle off the setpoint by 2 zeta drag w /
    (wn k) along the wind, and stay there; the firmware's velocity integral then takes the
    offset out over its 25 s integral time."""
    v = make(**PROPORTIONAL)
    hold = Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, mode_yaw=Mode.VELOCITY, z_m=0.5)
    fly(v, hold, 5.0, (0.0, 0.0, 0.0))
    x0, y0 = v.x, v.y
    wind = (0.0, 0.8, 0.0)
    fly(v, hold, 8.0, wind)
    c = v.config
    offset = (
        2.0 * c.velocity_zeta * c.drag_per_s * 0.8 / (c.velocity_wn_rad_s * c.position_gain_per_s)
    )
    assert (v.x - x0, v.y - y0) == pytest.approx((0.0, offset), abs=2e-3)
    assert math.hypot(v.vx, v.vy) < 1e-3
    v = make()
    fly(v, hold, 5.0, (0.0, 0.0, 0.0))
    x0, y0 = v.x, v.y
    fly(v, hold, 8.0, wind)
    early = v.y - y0
    assert 0.3 * offset < early < offset
    fly(v, hold, 100.0, wind)
    assert abs(v.y - y0) < 0.1 * offset


def test_vertical_wind_is_held_off_by_the_height_loop() -> None:
    v = make()
    fly(v, HOVER, 5.0, (0.0, 0.0, 0.0))
    fly(v, HOVER, 8.0, (0.0, 0.0, -0.5))
    # The height integrator takes the push down out: back at the setpoint, the motors giving
    # the weight plus the drag of the downdraught.
    assert v.z == pytest.approx(0.5, abs=0.01)
    weight = v.config.mass_kg * G_MPS2
    assert v.thrust_n == pytest.approx(
        weight + v.config.mass_kg * 0.5 * v.config.drag_per_s, rel=0.01
    )


@pytest.mark.parametrize("dt_s", [0.002, 0.01])
def test_turbulence_has_its_intensity_and_correlation_time(dt_s: float) -> None:
    config = WindConfig(
        vx_mps=0.5, turbulence_mps=0.3, turbulence_vertical_mps=0.1, turbulence_tau_s=2.0
    )
    wind = Wind(config, np.random.default_rng(3))
    samples = np.array([wind.step(dt_s) for _ in range(round(2000.0 / dt_s))])
    assert samples[:, 0].mean() == pytest.approx(0.5, abs=0.05)
    assert samples[:, 1].mean() == pytest.approx(0.0, abs=0.05)
    assert samples[:, :2].std(axis=0) == pytest.approx([0.3, 0.3], rel=0.1)
    assert samples[:, 2].std() == pytest.approx(0.1, rel=0.1)
    lag = round(2.0 / dt_s)
    u = samples[:, 1]
    corr = float(np.corrcoef(u[:-lag], u[lag:])[0, 1])
    assert corr == pytest.approx(math.exp(-1.0), abs=0.08)


def test_still_air_by_default() -> None:
    wind = Wind(WindConfig(), np.random.default_rng(0))
    assert wind.step(0.01) == (0.0, 0.0, 0.0)


def _quiet_scenario(text: str = "") -> Scenario:
    quiet = "\n".join(f"{k} = {v}" for k, v in PROPORTIONAL.items())
    return Scenario.from_text(f"[vehicle]\n{quiet}\n{text}")


def _hovering(scenario: Scenario) -> tuple[World, Radio]:
    world = World(scenario, seed=5)
    world.run_for(0.1)
    radio = Radio(world)
    hover_for(radio, 4.0, z=0.4)
    return world, radio


def test_scenario_wind_reaches_the_world() -> None:
    still, _ = _hovering(_quiet_scenario())
    windy, radio = _hovering(_quiet_scenario("[wind]\nvy_mps = 0.5"))
    assert windy.wind_mps == (0.0, 0.5, 0.0)
    hover_for(radio, 4.0, z=0.4)
    c = windy.scenario.vehicle
    # Under hover setpoints it drifts with the wind at 2 zeta drag w / wn.
    assert windy.truth().vy_mps == pytest.approx(
        2.0 * c.velocity_zeta * c.drag_per_s * 0.5 / c.velocity_wn_rad_s, abs=5e-3
    )
    assert abs(windy.truth().vx_mps) < 2e-3
    assert still.truth().vy_mps == pytest.approx(0.0, abs=1e-3)


def test_turbulence_draws_from_its_own_stream() -> None:
    """With the drag off the air cannot touch the vehicle: the flights with and without
    turbulence are then the same to the bit, so the wind takes nothing from the vehicle's
    sensor noise."""
    calm = World(Scenario.from_text("[vehicle]\ndrag_per_s = 0.0"), seed=9)
    turbulent = World(
        Scenario.from_text(
            "[vehicle]\ndrag_per_s = 0.0\n[wind]\nturbulence_mps = 0.4\nturbulence_tau_s = 0.5"
        ),
        seed=9,
    )
    winds = []
    for w in (calm, turbulent):
        w.run_for(0.1)
        hover_for(Radio(w), 3.0, z=0.4)
    for _ in range(200):
        turbulent.run_for(0.01)
        calm.run_for(0.01)
        winds.append(turbulent.wind_mps)
    assert float(np.std(np.array(winds)[:, :2])) > 0.1
    assert np.array(winds)[:, 2].tolist() == [0.0] * len(winds)
    assert calm.truth() == turbulent.truth()
    assert calm.vehicle.estimate == turbulent.vehicle.estimate


def test_a_gust_with_only_vy_blows_along_y_only() -> None:
    calm, calm_radio = _hovering(_quiet_scenario())
    gusty, radio = _hovering(_quiet_scenario())
    gusty.faults.add(Fault("gust", at_s=gusty.t_s, duration_s=1.5, params={"vy_mps": 0.8}))
    start = gusty.truth()
    hover_for(radio, 1.0, z=0.4)
    hover_for(calm_radio, 1.0, z=0.4)
    assert gusty.wind_mps == (0.0, 0.8, 0.0)
    a, b = gusty.truth(), calm.truth()
    assert a.y_m - b.y_m > 0.02
    assert abs(a.x_m - b.x_m) < 1e-3 and abs(a.z_m - b.z_m) < 5e-3
    assert a.y_m - start.y_m > 0.02
    hover_for(radio, 1.0, z=0.4)
    assert gusty.wind_mps == (0.0, 0.0, 0.0)  # over


def test_gust_components_left_out_are_zero_and_one_is_required() -> None:
    fault = Fault("gust", at_s=1.0, params={"vz_mps": -0.2})
    assert (fault.param("vx_mps"), fault.param("vy_mps"), fault.param("vz_mps")) == (0.0, 0.0, -0.2)
    with pytest.raises(ValueError, match=r"faults\.gust"):
        Fault("gust", at_s=1.0)


def test_the_landing_is_judged_where_a_sliding_touchdown_comes_to_rest() -> None:
    scenario = _quiet_scenario("ground_friction = 0.4")
    world, radio = _hovering(scenario)
    hover_for(radio, 1.5, z=0.1, vx=0.5)
    radio.commander.send_stop_setpoint()
    world.run_for(1.5)
    td = world.touchdown
    assert td is not None and td.horizontal_speed_mps > 0.3
    rest = world.truth()
    assert rest.on_ground and math.hypot(rest.vx_mps, rest.vy_mps) == 0.0
    slide = td.horizontal_speed_mps**2 / (2.0 * 0.4 * G_MPS2)
    assert math.hypot(rest.x_m - td.x_m, rest.y_m - td.y_m) == pytest.approx(slide, rel=0.01)
    error = world.landing_error(0.0, 0.0)
    assert error is not None and (error.dx_m, error.dy_m) == (rest.x_m, rest.y_m)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[wind]\nvx_mps = 'strong'", "scenario.wind.vx_mps"),
        ("[wind]\nvz_mps = 4.0", "scenario.wind.vz_mps"),
        ("[wind]\nturbulence_mps = -0.1", "scenario.wind.turbulence_mps"),
        ("[wind]\nturbulence_tau_s = 0", "scenario.wind.turbulence_tau_s"),
        ("[wind]\ngusts = 1", "scenario.wind.gusts"),
        ("wind = 3", "scenario.wind"),
        ("[vehicle]\nground_friction = -1", "scenario.vehicle.ground_friction"),
        ("[vehicle]\nflow_drift_m_per_min = 20", "scenario.vehicle.flow_drift_m_per_min"),
    ],
)
def test_bad_wind_and_vehicle_keys_are_refused(text: str, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        Scenario.from_text(text)
