"""The marker's own motion: its track on the odometry from the relative estimate, the
constant-velocity fit of it, and what the mission does with it (wait or follow)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.frames import wrap_angle
from cfvision.link.base import Telemetry
from cfvision.mission.config import ConfigError, load_config
from cfvision.mission.marker_motion import MarkerMotionEstimator, marker_on_odometry
from cfvision.mission.states import Estimate, FrameEvent, Mission, TickInputs

DT = 1.0 / 30.0


def seen(
    t: float,
    body: tuple[float, float],
    body_v: tuple[float, float],
    yaw_O: float,
    marker: tuple[float, float],
    axis: float,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> tuple[Estimate, Telemetry]:
    """What the mission gets at `t` for a body and a marker placed on the odometry: the
    relative pose in M (docs/frames.md) and the telemetry."""
    dx, dy = body[0] - marker[0], body[1] - marker[1]
    c, s = math.cos(axis), math.sin(axis)
    forward, lateral = c * dx + s * dy, -s * dx + c * dy
    if rng is not None:
        forward += rng.normal(0.0, noise_m)
        lateral += rng.normal(0.0, noise_m)
    est = Estimate(wrap_angle(yaw_O - axis - math.pi), lateral, forward, 0.0)
    tel = Telemetry(t, x_m=body[0], y_m=body[1], yaw_rad=yaw_O, vx_mps=body_v[0], vy_mps=body_v[1])
    return est, tel


def fly_past(
    estimator: MarkerMotionEstimator,
    marker_v: tuple[float, float],
    yaw_rate: float,
    seconds: float,
    axis0: float = 0.3,
    noise_m: float = 0.0,
) -> None:
    """The vehicle moves on its own (0.1, -0.05) m/s, turning, past a marker that moves at
    `marker_v` and turns at `yaw_rate`."""
    rng = np.random.default_rng(3)
    for k in range(int(seconds / DT)):
        t = k * DT
        body = (1.0 + 0.1 * t, 0.5 - 0.05 * t)
        marker = (marker_v[0] * t, marker_v[1] * t)
        est, tel = seen(t, body, (0.1, -0.05), 0.7 + 0.05 * t, marker, axis0 + yaw_rate * t,
                        noise_m, rng)  # fmt: skip
        placement = marker_on_odometry(t, est, tel)
        assert placement is not None
        estimator.add(placement)


def test_the_track_puts_the_marker_where_it_is() -> None:
    est, tel = seen(2.0, (1.2, -0.3), (0.0, 0.0), 2.5, (0.4, 0.1), 0.2)
    p = marker_on_odometry(2.0, est, tel)
    assert p is not None
    assert (p.x_m, p.y_m, p.axis_rad) == (
        pytest.approx(0.4),
        pytest.approx(0.1),
        pytest.approx(0.2),
    )
    # the spot 0.15 m in front of its face
    assert p.spot(0.15) == (
        pytest.approx(0.4 + 0.15 * math.cos(0.2)),
        pytest.approx(0.1 + 0.15 * math.sin(0.2)),
    )
    # no odometry: no track; odometry without a velocity: the position as it came
    assert marker_on_odometry(2.0, est, Telemetry(2.0)) is None
    still = Telemetry(1.9, x_m=tel.x_m, y_m=tel.y_m, yaw_rad=tel.yaw_rad)
    q = marker_on_odometry(2.0, est, still)
    assert q is not None and (q.x_m, q.y_m) == (pytest.approx(0.4), pytest.approx(0.1))
    # a telemetry sample 0.1 s old, of a body moving at 0.2 m/s, is carried to the estimate
    moving = Telemetry(1.9, x_m=1.18, y_m=-0.3, yaw_rad=2.5, vx_mps=0.2, vy_mps=0.0)
    r = marker_on_odometry(2.0, est, moving)
    assert r is not None and r.x_m == pytest.approx(0.4)


def test_the_fit_recovers_a_moving_turning_marker_from_noisy_estimates() -> None:
    estimator = MarkerMotionEstimator(window_s=2.0)
    fly_past(estimator, (0.03, 0.06), 0.05, 4.0, noise_m=0.005)
    v = estimator.velocity()
    assert v is not None
    assert v.vx_mps == pytest.approx(0.03, abs=0.006)
    assert v.vy_mps == pytest.approx(0.06, abs=0.006)
    assert v.yaw_rate_rad_s == pytest.approx(0.05, abs=1e-9)


def test_a_still_marker_fits_still_while_the_vehicle_moves() -> None:
    estimator = MarkerMotionEstimator(window_s=2.0)
    fly_past(estimator, (0.0, 0.0), 0.0, 3.0)
    v = estimator.velocity()
    assert v is not None and v.speed_mps < 1e-9 and abs(v.yaw_rate_rad_s) < 1e-9


def test_the_heading_is_unwrapped_across_pi() -> None:
    estimator = MarkerMotionEstimator(window_s=2.0)
    fly_past(estimator, (0.0, 0.0), 0.2, 3.0, axis0=math.pi - 0.3)  # through +-pi at 1.5 s
    v = estimator.velocity()
    assert v is not None and v.yaw_rate_rad_s == pytest.approx(0.2)


def test_no_fit_until_the_window_is_mostly_covered() -> None:
    estimator = MarkerMotionEstimator(window_s=2.0)
    fly_past(estimator, (0.05, 0.0), 0.0, 1.0)
    assert estimator.velocity() is None
    with pytest.raises(ValueError, match="window_s"):
        MarkerMotionEstimator(0.0)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"mode": "chase"}, "marker_motion.mode: expected one of"),
        ({"still_speed_mps": 0.1}, "marker_motion.still_speed_mps: 0.1 must be below"),
        ({"window_s": 0.1}, "marker_motion.window_s: 0.1 is out of range"),
        ({"lead": 1.0}, "marker_motion.lead: unknown key"),
    ],
)
def test_bad_marker_motion_keys_are_refused(table: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(None).replace("marker_motion", **table)


def drive(mission: Mission, marker_v: tuple[float, float], seconds: float) -> float:
    """Feeds the mission's motion tracking with a marker moving at `marker_v` (odometry frame)
    seen from a vehicle hovering still; returns the last time."""
    t = 0.0
    for k in range(int(seconds / DT)):
        t = k * DT
        marker = (marker_v[0] * t, marker_v[1] * t)
        est, tel = seen(t, (0.5, 0.2), (0.0, 0.0), math.pi, marker, 0.0)
        mission._track_marker_motion(TickInputs(t, FrameEvent.NEW, True, True, est, telemetry=tel))
    return t


def test_wait_mode_never_feeds_the_marker_forward_and_waits_for_it_to_stop() -> None:
    mission = Mission(load_config(None))
    assert mission.cfg.marker_motion.mode == "wait"  # the safe default
    t = drive(mission, (0.0, 0.06), 4.0)
    assert mission.marker_velocity is not None
    assert mission.marker_velocity.vy_mps == pytest.approx(0.06)
    assert mission.feed_forward_O() == (0.0, 0.0)
    assert not mission.marker_slow_enough(t)
    # a still marker is slow enough once it has been so for settle_s
    still = Mission(load_config(None))
    t = drive(still, (0.0, 0.0), 4.0)
    assert still.marker_slow_enough(t)


def test_follow_mode_feeds_a_slow_marker_forward_and_lands_on_it() -> None:
    config = load_config(None).replace("marker_motion", mode="follow")
    mission = Mission(config)
    t = drive(mission, (0.03, -0.05), 4.0)
    assert mission.feed_forward_O() == (pytest.approx(0.03), pytest.approx(-0.05))
    assert mission.marker_slow_enough(t)
    # faster than follow_max_speed_mps: fed forward at that speed, and no landing
    fast = Mission(config)
    t = drive(fast, (0.0, 0.2), 4.0)
    fx, fy = fast.feed_forward_O()
    assert math.hypot(fx, fy) == pytest.approx(config.marker_motion.follow_max_speed_mps)
    assert not fast.marker_slow_enough(t)
    # below still_speed_mps nothing is fed forward: a still marker flies as before
    still = Mission(config)
    drive(still, (0.0, 0.0), 4.0)
    assert still.feed_forward_O() == (0.0, 0.0)


def test_with_odometry_the_landing_waits_for_the_fit() -> None:
    # Right after the marker is (re)found the fit has too few samples: not yet "stopped".
    mission = Mission(load_config(None))
    t = drive(mission, (0.0, 0.0), 1.0)
    assert mission.marker_velocity is None
    assert not mission.marker_slow_enough(t)
    # without odometry the motion cannot be known: the marker counts as still
    blind = Mission(load_config(None))
    for k in range(40):
        est, _ = seen(k * DT, (0.5, 0.2), (0.0, 0.0), math.pi, (0.0, 0.0), 0.0)
        blind._track_marker_motion(TickInputs(k * DT, FrameEvent.NEW, True, True, est))
    assert blind.marker_velocity is None
    assert blind.marker_slow_enough(39 * DT)
