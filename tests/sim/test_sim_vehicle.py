"""The simulated vehicle against the responses fitted to the firmware's loops and the thesis:
step responses, tilt limits, flow-deck drift, ground contact, crashes, battery endurance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.core.twin.vehicle import electrical_power_w, ground_effect_gain
from cfvision.sim.physics.battery import Battery, BatteryConfig, resting_voltage
from cfvision.sim.physics.geometry import Geometry, marker_stand
from cfvision.sim.physics.vehicle import G_MPS2, Vehicle, VehicleConfig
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


# -- physical error sources: flow-deck drift, minimum flow height, ground effect, skid ---------


def _moved(v: Vehicle, start: tuple[float, float, float, float]) -> tuple[float, float]:
    """(how far the truth moved, how far the estimate moved) since `start` (x, y, est x, est y)."""
    x, y, ex, ey = start
    return math.hypot(v.x - x, v.y - y), math.hypot(v.estimate.x_m - ex, v.estimate.y_m - ey)


def _snapshot(v: Vehicle) -> tuple[float, float, float, float]:
    return (v.x, v.y, v.estimate.x_m, v.estimate.y_m)


@pytest.mark.parametrize("rate_m_per_min", [0.1, 0.8])
def test_steady_drift_leaves_the_truth_at_the_configured_rate(rate_m_per_min: float) -> None:
    v, clock = make(flow_drift_m_per_min=rate_m_per_min), Clock()
    airborne(v, clock)
    start = _snapshot(v)
    run(v, hover(), 60.0, clock)
    true_m, est_m = _moved(v, start)
    # Holding its estimate still, the vehicle flies off at the drift rate: the estimate and
    # the truth part at that many metres in a minute.
    assert est_m < 0.005
    assert true_m == pytest.approx(rate_m_per_min, rel=0.03)


def test_drift_direction_is_drawn_per_flight() -> None:
    def fly(seed: int) -> tuple[float, float]:
        v, clock = make(seed, flow_drift_m_per_min=0.6), Clock()
        run(v, hover(z=0.4), 20.0, clock)
        return v.x - 1.0, v.y

    a, b, c = fly(1), fly(1), fly(2)
    assert a == b
    assert math.atan2(a[1], a[0]) != pytest.approx(math.atan2(c[1], c[0]), abs=0.05)


def test_wandering_bias_drifts_as_documented_per_minute() -> None:
    """The default bias (2.5 mm/s, 20 s) is about 0.14 m RMS of drift in a minute: the integral
    of an Ornstein-Uhlenbeck process, 2 sigma^2 tau^2 (T/tau - 1 + exp(-T/tau)) per axis."""
    sigma, tau, t = 0.0025, 20.0, 60.0
    expected = math.sqrt(2.0 * 2.0 * sigma**2 * tau**2 * (t / tau - 1.0 + math.exp(-t / tau)))
    drifts = []
    for seed in range(16):
        v, clock = make(seed, flow_bias_mps=sigma, flow_bias_tau_s=tau), Clock()
        run(v, hover(z=0.4), 2.0, clock)
        start = _snapshot(v)
        run(v, hover(z=0.4), t, clock)
        drifts.append(_moved(v, start)[0])
    rms = math.sqrt(float(np.mean(np.square(drifts))))
    assert expected == pytest.approx(0.143, abs=0.002)
    assert rms == pytest.approx(expected, rel=0.45)  # 16 flights: a wide but real bound


@pytest.mark.parametrize("scale_error", [-0.12, 0.04])
def test_a_few_percent_of_flow_scale_error_is_honoured(scale_error: float) -> None:
    v, clock = make(flow_scale_error=scale_error), Clock()
    airborne(v, clock)
    start = _snapshot(v)
    run(v, hover(vx=0.3), 2.0, clock)
    run(v, hover(), 2.0, clock)
    true_m, est_m = _moved(v, start)
    assert est_m / true_m == pytest.approx(1.0 + scale_error, abs=0.003)


@pytest.mark.parametrize(
    ("height_m", "range_bias_m", "reads"),
    [(0.3, 0.0, 1.0), (0.3, 0.03, 0.3 / 0.27), (0.05, 0.0, 2.0)],
)
def test_flow_scaled_with_the_estimated_height_as_the_firmware_does(
    height_m: float, range_bias_m: float, reads: float
) -> None:
    """Pixel rate to speed with the estimated height, floored at 0.1 m (mm_flow.c): holding
    its estimate at h over a ranger that reads `bias` long, the vehicle flies at h - bias and
    reads h / (h - bias) of its speed; below 0.1 m it reads 0.1 / h."""
    v, clock = make(flow_height_from_estimate=True, range_bias_m=range_bias_m), Clock()  # type: ignore[arg-type]
    run(v, hover(z=height_m), 6.0, clock)  # (off its setpoint by the ranger's bias)
    run(v, hover(vx=0.1, z=height_m), 3.0, clock)
    measured = math.hypot(v.estimate.vx_mps, v.estimate.vy_mps) / math.hypot(v.vx, v.vy)
    assert measured == pytest.approx(max(v.estimate.z_m, 0.1) / v.z, rel=0.005)
    assert measured == pytest.approx(reads, rel=0.03)
    plain, clock = make(range_bias_m=range_bias_m), Clock()
    run(plain, hover(z=height_m), 6.0, clock)
    run(plain, hover(vx=0.1, z=height_m), 3.0, clock)
    ratio = math.hypot(plain.estimate.vx_mps, plain.estimate.vy_mps) / math.hypot(
        plain.vx, plain.vy
    )
    assert ratio == pytest.approx(1.0, abs=1e-6)


def test_below_the_flow_minimum_height_the_estimate_sees_no_motion() -> None:
    def fly(min_height_m: float) -> tuple[float, float]:
        v, clock = make(flow_min_height_m=min_height_m), Clock()
        airborne(v, clock, z=0.2)
        run(v, hover(vx=0.2, z=0.2), 1.0, clock)
        return math.hypot(v.vx, v.vy), math.hypot(v.estimate.vx_mps, v.estimate.vy_mps)

    seen_true, seen_est = fly(0.1)
    assert seen_est == pytest.approx(seen_true, rel=0.02)
    blind_true, blind_est = fly(0.3)
    # Blind, the velocity loop sees 0 and keeps accelerating: the truth runs away.
    assert blind_est == 0.0
    assert blind_true > 3.0 * seen_true


def test_ground_effect_gain_follows_cheeseman_bennett_and_its_cap() -> None:
    off = VehicleConfig()
    assert ground_effect_gain(off, 0.01) == 1.0  # off by default
    on = VehicleConfig(ground_effect=1.0)
    for z in (0.02, 0.05, 0.1):
        assert ground_effect_gain(on, z) == pytest.approx(1.0 / (1.0 - (0.023 / (4.0 * z)) ** 2))
    assert ground_effect_gain(on, 0.5) == pytest.approx(1.0, abs=2e-4)
    assert ground_effect_gain(on, 0.001) == on.ground_effect_max_gain
    assert ground_effect_gain(VehicleConfig(ground_effect=3.0), 0.05) > ground_effect_gain(on, 0.05)
    # k about 20: near gym-pybullet-drones' Crazyflie figures, +15 % at 5 cm, +3.8 % at 10 cm.
    strong = VehicleConfig(ground_effect=20.0)
    assert ground_effect_gain(strong, 0.05 + strong.rotor_height_m) == pytest.approx(1.15, abs=0.02)
    assert ground_effect_gain(strong, 0.10 + strong.rotor_height_m) == pytest.approx(1.04, abs=0.01)


@pytest.mark.parametrize("k", [1.0, 3.0])
def test_hovering_in_ground_effect_needs_less_motor_thrust(k: float) -> None:
    v, clock = make(ground_effect=k), Clock()
    height = 0.03
    airborne(v, clock, z=height)
    run(v, hover(z=height), 2.0, clock)
    weight = v.config.mass_kg * G_MPS2
    gain = 1.0 / (1.0 - k * (0.023 / (4.0 * (v.z + v.config.rotor_height_m))) ** 2)
    # At rest in the air the lift is the weight: the motors give weight / gain.
    assert abs(v.vz) < 1e-3
    assert v.thrust_n / weight == pytest.approx(1.0 / gain, abs=1e-3)
    assert gain > 1.01
    far, clock = make(ground_effect=k), Clock()
    airborne(far, clock, z=0.5)
    assert far.thrust_n / weight == pytest.approx(1.0, abs=1e-3)


def _cut_motors_moving(mu: float, speed: float = 0.5) -> Vehicle:
    v, clock = make(ground_friction=mu), Clock()
    airborne(v, clock, z=0.1)
    run(v, hover(vx=speed, z=0.1), 1.5, clock)
    for _ in range(round(2.0 / DT)):
        clock.t += DT
        v.step(NULL_SETPOINT, False, clock.t)
    return v


@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_touchdown_with_horizontal_speed_slides_to_rest(mu: float) -> None:
    v = _cut_motors_moving(mu)
    assert v.on_ground and not v.crashed and len(v.touchdowns) == 1
    td = v.touchdowns[0]
    assert td.horizontal_speed_mps > 0.3
    slid = math.hypot(v.x - td.x_m, v.y - td.y_m)
    assert slid == pytest.approx(td.horizontal_speed_mps**2 / (2.0 * mu * G_MPS2), rel=0.01)
    assert (v.vx, v.vy) == (0.0, 0.0)


def test_infinite_friction_stops_dead() -> None:
    v = _cut_motors_moving(math.inf)
    td = v.touchdowns[0]
    assert td.horizontal_speed_mps > 0.3
    assert (v.x, v.y) == (td.x_m, td.y_m)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("flow_drift_m_per_min", -0.1),
        ("flow_drift_m_per_min", "fast"),
        ("flow_min_height_m", 2.0),
        ("ground_effect", -1.0),
        ("rotor_radius_m", 0.0),
        ("ground_effect_max_gain", 0.9),
        ("ground_friction", 0.0),
        ("ground_friction", True),
        ("flow_height_from_estimate", 1),
    ],
)
def test_bad_physical_error_keys_are_refused(key: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"vehicle\.{key}"):
        VehicleConfig.from_mapping({key: value})
