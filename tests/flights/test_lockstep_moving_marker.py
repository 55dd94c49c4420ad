"""Landing in front of a moving marker, in lockstep: `scenarios/moving-marker.toml` (a slow
sideways drift, a turn, a stop) and a faster drift, flown with the mission's
`[marker_motion]` modes. Judged on the simulator's ground truth: the spot the landing is
graded against is where the stand was at touchdown, recomputed here from the world."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfvision.flights.lockstep import LockstepFlight, fly_lockstep
from cfvision.mission.config import MissionConfig, load_config
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S, THESIS_SEED, thesis_flight

pytestmark = [pytest.mark.sim, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
MOVING = ROOT / "scenarios" / "moving-marker.toml"
TOLERANCE_M = 0.05  # the landing goal: within 5 cm of the spot in front of the marker
# A stand that waits 8 s, then drifts sideways at 8 cm/s: near the fastest follow mode lands
# on (follow_max_speed_mps, 0.1). At 0.1 itself the estimate (a few per cent noisy) reads
# above the limit, and the mission waits for the stop, as it should.
FAST_DRIFT = """
name = "fast drift"
[[marker.path]]
duration_s = 8.0
[[marker.path]]
duration_s = 26.0
vy_mps = 0.08
"""


def fly(scenario: Scenario, config: MissionConfig) -> LockstepFlight:
    return fly_lockstep(
        scenario,
        config,
        seed=THESIS_SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
    )


def follow() -> MissionConfig:
    return load_config(None).replace("marker_motion", mode="follow")


def error_at_touchdown(flight: LockstepFlight) -> float:
    """How far the vehicle rests from the stand-off spot in front of the marker where the
    stand was at the touchdown, from the world's truth."""
    world = flight.world
    offset = world.stand_offset(flight.touchdown_t_s)
    spot = offset.to_world(flight.config.approach.standoff_m, 0.0)
    truth = world.truth()
    assert truth.on_ground
    return math.hypot(truth.x_m - spot[0], truth.y_m - spot[1])


def first(flight: LockstepFlight, state: str) -> float:
    return next(tr["t_s"] for tr in flight.result.transitions if tr["to"] == state)


@pytest.mark.parametrize(
    ("scenario", "speed_mps"),
    [(Scenario.from_file(MOVING), 0.05), (Scenario.from_text(FAST_DRIFT), 0.08)],
    ids=["moving-marker.toml", "fast-drift"],
)
def test_follow_lands_in_front_of_a_moving_marker(scenario: Scenario, speed_mps: float) -> None:
    flight = fly(scenario, follow())
    assert flight.result.outcome.value == "landed", flight.result.reason
    assert not flight.crashed
    path = scenario.marker.path
    # it landed while the stand still moved, at that speed
    vx, vy, _ = path.velocity_at(flight.touchdown_t_s)
    assert math.hypot(vx, vy) == pytest.approx(speed_mps)
    assert flight.touchdown_t_s < path.end_s
    assert flight.landing is not None
    assert error_at_touchdown(flight) == pytest.approx(flight.landing.distance_m, abs=1e-3)
    assert flight.landing.distance_m < TOLERANCE_M
    assert abs(math.degrees(flight.landing.yaw_rel_rad)) < 5.0
    # the stand went on meanwhile: the spot at take-off is far from where it landed
    start_spot = (flight.config.approach.standoff_m, 0.0)
    assert math.dist(flight.target_xy_m, start_spot) > 0.2
    # the summary reports the marker's velocity it followed (odometry frame: its speed)
    motion = flight.summary["marker_motion"]
    assert motion["mode"] == "follow"
    assert motion["speed_mps"] == pytest.approx(speed_mps, rel=0.15)
    truth = flight.summary["sim"]["truth"]["marker"]
    assert truth["vy_mps"] == pytest.approx(speed_mps)


def test_wait_holds_the_stand_off_and_lands_after_the_stop() -> None:
    scenario = Scenario.from_file(MOVING)
    flight = fly(scenario, load_config(None))  # wait: the default
    assert flight.result.outcome.value == "landed", flight.result.reason
    assert not flight.crashed
    end_s = scenario.marker.path.end_s
    # no blind stretch and no landing before the marker had stopped (its turn included)
    assert first(flight, "final") > end_s
    assert flight.touchdown_t_s > end_s
    assert flight.landing is not None
    assert error_at_touchdown(flight) == pytest.approx(flight.landing.distance_m, abs=1e-3)
    assert flight.landing.distance_m < TOLERANCE_M
    # graded against the stand where it stopped: moved and turned by 10 degrees
    offset = flight.world.stand_offset(flight.touchdown_t_s)
    assert (offset.dy_m, offset.dyaw_deg) == (pytest.approx(1.1), pytest.approx(10.0))
    motion = flight.summary["marker_motion"]
    assert motion["mode"] == "wait"
    assert motion["speed_mps"] < load_config(None).marker_motion.still_speed_mps
    assert motion["max_speed_mps"] == pytest.approx(0.05, rel=0.5)


def test_a_still_marker_flies_as_before() -> None:
    # The wait gate does not hold a still marker's landing back: the default flight is the
    # one whose gate is always open (any speed counts as stopped), bit for bit; and a
    # stand whose path is only a stop is the still stand.
    default = thesis_flight()
    open_gate = fly(
        Scenario(),
        load_config(None).replace(
            "marker_motion", still_speed_mps=0.2, follow_max_speed_mps=0.5, settle_s=0.0
        ),
    )
    stopped = fly(Scenario.from_text("[[marker.path]]\nduration_s = 60.0\n"), load_config(None))
    for flight in (open_gate, stopped):
        assert flight.result.transitions == default.result.transitions
        assert flight.touchdown_t_s == default.touchdown_t_s
        assert flight.landing == default.landing
    assert default.landing is not None and default.landing.distance_m < TOLERANCE_M
    assert default.summary["marker_motion"]["speed_mps"] < 0.02
