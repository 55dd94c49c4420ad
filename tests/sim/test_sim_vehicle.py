"""The simulated vehicle against the responses fitted to the firmware's loops and the thesis:
step responses, tilt limits, flow-deck drift, ground contact, crashes, battery endurance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.sim.physics.battery import Battery, BatteryConfig, resting_voltage
from cfvision.sim.physics.geometry import Geometry, marker_stand
from cfvision.sim.physics.vehicle import G_MPS2, Vehicle, VehicleConfig, electrical_power_w
from cfvision.sim.wire.setpoint import NULL_SETPOINT, Mode, Setpoint

DT = 0.002
QUIET = {
    "flow_noise_mps": 0.0,
    "flow_bias_mps": 0.0,
    "gyro_bias_deg_s": 0.0,
    "range_noise_m": 0.0,
    "range_bias_m": 0.0,
}


def make(seed: int = 0, geometry: Geometry | None = None, **config: float) -> Vehicle:
    cfg = VehicleConfig(**{**QUIET, **config})  # type: ignore[arg-type]
    return Vehicle(
        cfg,
        geometry or Geometry(),
        x_m=1.0,
        y_m=0.0,
        yaw_rad=0.3,
        dt_s=DT,
        rng=np.random.default_rng(seed),
        battery=Battery(),
    )


def hover(vx: float = 0.0, vy: float = 0.0, yaw_rate: float = 0.0, z: float = 0.5) -> Setpoint:
    return Setpoint(
        mode_xy=Mode.VELOCITY,
        mode_z=Mode.ABS,
        mode_yaw=Mode.VELOCITY,
        vx_mps=vx,
        vy_mps=vy,
        yaw_rate_deg_s=yaw_rate,
        z_m=z,
        velocity_body=True,
    )


class Clock:
    def __init__(self) -> None:
        self.t = 0.0


def run(v: Vehicle, sp: Setpoint, duration_s: float, clock: Clock, record=None) -> list[float]:  # type: ignore[no-untyped-def]
    out: list[float] = []
    for _ in range(round(duration_s / DT)):
        clock.t += DT
        v.step(sp, True, clock.t)
        if record is not None:
            out.append(record(v))
    return out


def step_metrics(samples: list[float], start: float, end: float) -> tuple[float, float]:
    """(time to 63 % of the step, overshoot as a fraction of the step)."""
    frac = (np.asarray(samples) - start) / (end - start)
    t63 = (int(np.argmax(frac >= 0.632)) + 1) * DT
    return t63, float(frac.max() - 1.0)


def airborne(v: Vehicle, clock: Clock, z: float = 0.5) -> None:
    # A step from the floor: the height integrator settles slowly after it.
    run(v, hover(z=z), 6.0, clock)
    assert not v.on_ground and v.z == pytest.approx(z, abs=0.02)


def test_velocity_step_matches_the_fitted_response() -> None:
    v, clock = make(), Clock()
    airborne(v, clock)

    def forward(v: Vehicle) -> float:
        return math.cos(v.yaw) * v.vx + math.sin(v.yaw) * v.vy

    t63, overshoot = step_metrics(run(v, hover(vx=0.3), 3.0, clock, forward), 0.0, 0.3)
    assert 0.26 <= t63 <= 0.32  # notes: 0.28-0.30 s
    assert 0.12 <= overshoot <= 0.18  # notes: 14-16 %


def test_yaw_rate_step_matches_the_fitted_response() -> None:
    v, clock = make(), Clock()
    airborne(v, clock)
    rates = run(v, hover(yaw_rate=60.0), 2.0, clock, lambda v: math.degrees(v.yaw_rate))
    t63, overshoot = step_metrics(rates, 0.0, 60.0)
    assert 0.19 <= t63 <= 0.25  # notes: 0.22 s (including the 0.06 s loop delay)
    assert 0.02 <= overshoot <= 0.10  # notes: 3-10 %
    # Positive yaw rate turns counter-clockwise seen from above (yaw grows).
    assert v.yaw > 0.3


def test_height_step_matches_the_fitted_response() -> None:
    v, clock = make(), Clock()
    airborne(v, clock)
    heights = run(v, hover(z=0.7), 3.0, clock, lambda v: v.z)
    t63, overshoot = step_metrics(heights, 0.5, 0.7)
    assert 0.44 <= t63 <= 0.53  # notes: 0.46-0.51 s
    assert 0.07 <= overshoot <= 0.14  # notes: 8-12 %


def test_tilt_follows_acceleration_and_saturates_at_max_tilt() -> None:
    v, clock = make(), Clock()
    airborne(v, clock)
    tilts, accels = [], []
    prev = (v.vx, v.vy)
    for _ in range(round(1.0 / DT)):  # (the room's front wall is 3 m ahead)
        clock.t += DT
        v.step(hover(vx=3.0), True, clock.t)
        ax, ay = (v.vx - prev[0]) / DT, (v.vy - prev[1]) / DT
        prev = (v.vx, v.vy)
        accels.append(math.hypot(ax, ay))
        tilts.append(math.acos(math.cos(v.roll) * math.cos(v.pitch)))
    a_max = G_MPS2 * math.tan(math.radians(20.0))
    assert max(accels) <= a_max * 1.02
    assert math.degrees(max(tilts)) == pytest.approx(20.0, abs=0.5)
    # Forward acceleration tilts the nose down (ZYX pitch positive) and, in level flight,
    # the tilt is the angle of the acceleration against gravity.
    assert v.pitch > 0.0
    i = int(np.argmax(np.asarray(accels) > 0.5 * a_max))
    assert math.tan(tilts[i]) == pytest.approx(accels[i] / G_MPS2, rel=0.05)


def test_same_seed_same_flight_other_seed_other_drift() -> None:
    def fly(seed: int) -> tuple[float, float, float, float]:
        v, clock = (
            make(seed, flow_bias_mps=0.0025, flow_noise_mps=0.01, gyro_bias_deg_s=0.02),
            Clock(),
        )
        run(v, hover(z=0.4), 30.0, clock)
        return v.x, v.y, v.estimate.x_m, v.estimate.y_m

    a, b, c = fly(1), fly(1), fly(2)
    assert a == b
    assert a != c
    # Holding its estimate still, the vehicle drifts (flow bias): centimetres to decimetres in
    # half a minute, as the flow deck does (notes: 0.06-0.17 m per minute, sometimes more).
    drift = math.hypot(a[0] - 1.0, a[1] - 0.0)
    assert 0.003 < drift < 0.5
    assert math.hypot(a[2], a[3]) < 0.05  # the estimate believes it stayed put


def test_flow_scale_error_makes_the_estimate_wrong() -> None:
    v, clock = make(flow_scale_error=-0.3), Clock()
    airborne(v, clock)
    x0, y0, ex0 = v.x, v.y, v.estimate.x_m
    run(v, hover(vx=0.3), 2.0, clock)
    run(v, hover(), 2.0, clock)
    true_dist = math.hypot(v.x - x0, v.y - y0)
    est_dist = abs(v.estimate.x_m - ex0)
    # A floor the flow deck reads at 70 % makes the vehicle fly farther than it thinks.
    assert est_dist / true_dist == pytest.approx(0.7, rel=0.03)


def test_ground_contact_take_off_and_gentle_landing() -> None:
    v, clock = make(), Clock()
    run(v, NULL_SETPOINT, 1.0, clock)
    assert v.on_ground and v.z == 0.0 and v.thrust_n == 0.0
    run(v, hover(z=0.3), 3.0, clock)
    assert not v.on_ground
    # Down at 0.2 m/s to the floor, as MotionCommander lands.
    z = 0.3
    while z > 0.0:
        z -= 0.2 * 0.2
        run(v, hover(z=max(z, 0.0)), 0.2, clock)
    run(v, hover(z=0.0), 0.2, clock)
    run(v, NULL_SETPOINT, 1.0, clock)
    assert v.on_ground and not v.crashed
    assert v.touchdowns[-1].vertical_speed_mps < 1.5


def test_motor_cut_in_the_air_is_a_crash() -> None:
    v, clock = make(), Clock()
    airborne(v, clock, z=0.5)
    run(v, NULL_SETPOINT, 1.0, clock)
    assert v.on_ground and v.crashed
    td = v.touchdowns[-1]
    assert td.vertical_speed_mps == pytest.approx(math.sqrt(2 * G_MPS2 * 0.5), rel=0.1)
    assert "ground" in v.crash_reason
    assert v.tumbled  # lying on its side, what the supervisor's tumble check sees


def test_flying_into_the_marker_stand_is_a_crash() -> None:
    geometry = Geometry(obstacles=(marker_stand(0.3, 0.2, 0.03, 0.05),))
    v, clock = make(geometry=geometry), Clock()
    run(v, hover(z=0.3), 4.0, clock)
    # Yaw 0.3 rad: fly in world -x by turning the body velocity.
    bx, by = -math.cos(0.3), math.sin(0.3)
    run(v, hover(vx=0.5 * bx, vy=0.5 * by, z=0.3), 4.0, clock)
    assert v.crashed and v.crash_reason == "hit the marker stand"
    assert v.x >= -0.01


def test_hover_endurance_matches_the_thesis() -> None:
    def hover_time_s(camera: bool) -> float:
        config = VehicleConfig(camera=camera)
        power = electrical_power_w(config, config.mass_kg * G_MPS2)
        battery, t = Battery(BatteryConfig()), 0.0
        while battery.voltage_v >= 3.0:  # the thesis hovered until 3.0 V under load
            battery.step(0.1, power)
            t += 0.1
        return t

    base, with_camera = hover_time_s(False), hover_time_s(True)
    assert base == pytest.approx(400.0, rel=0.03)  # thesis 5.5: almost 400 s
    assert 1.0 - with_camera / base == pytest.approx(0.28, abs=0.02)  # 28 % less


def test_resting_voltage_curve_and_sag() -> None:
    assert resting_voltage(0.0) == pytest.approx(3.00)
    assert resting_voltage(0.1) == pytest.approx(3.78)
    assert resting_voltage(0.5) == pytest.approx(3.92)
    assert resting_voltage(0.9) == pytest.approx(4.10)
    battery = Battery()
    battery.step(0.01, 9.7)  # hover power with the camera
    sag = resting_voltage(battery.charge) - battery.voltage_v
    assert 0.4 <= sag <= 0.6  # notes: about 0.5 V under hover
    assert 2.2 <= battery.current_a <= 2.9  # notes: 2.4-2.9 A


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("max_tilt_deg", 70.0, "vehicle.max_tilt_deg"),
        ("base_mass_kg", 0.2, "vehicle.max_thrust_n"),
        ("velocity_wn_rad_s", -1.0, "vehicle.velocity_wn_rad_s"),
        ("camera", 1, "vehicle.camera"),
        ("flow_scale_error", 2.0, "vehicle.flow_scale_error"),
    ],
)
def test_bad_vehicle_config_is_refused(key: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        VehicleConfig.from_mapping({key: value})
