"""Trial generation: the randomised start and world of each simulated landing.

Every trial draws from its own seeded stream (`SeedSequence([seed, index])`), so trial 7 of
`--seed 1` is the same flight whether 10 or 100 trials are run, and in any worker process.

The start is given in the world frame W of docs/frames.md (marker frame: x out of the marker
face, y to the viewer's right, z up). The vehicle stands `distance_m` from the point below the
marker centre, at the bearing `angle_deg` off the marker's axis, shifted `lateral_offset_m`
across the line of sight, and faces the marker centre except for `yaw_offset_deg`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from cfvision.sim.world.scenario import Scenario, StartPose

# The thesis set-up (5.6): 1.5 m from the marker at 30 deg, facing the marker.
THESIS_DISTANCE_M = 1.5
THESIS_ANGLE_DEG = 30.0
# The thesis camera's sensor noise, gray levels: `TrialRanges.noise_sigma` is given for it.
THESIS_NOISE_SIGMA = 2.0


@dataclass(frozen=True)
class TrialRanges:
    """Uniform ranges of the randomised quantities of each trial."""

    distance_m: tuple[float, float] = (1.0, 2.0)
    angle_deg: tuple[float, float] = (-40.0, 40.0)
    lateral_offset_m: tuple[float, float] = (-0.1, 0.1)
    # Heading error at the start; the camera (about 64 deg across) still sees the marker.
    yaw_offset_deg: tuple[float, float] = (-10.0, 10.0)
    # Lighting: factors on the scenario camera's exposure gain (the scenario's value is the
    # centre of the draw) and contrast (the scenario's value is the most a trial gets).
    exposure: tuple[float, float] = (0.7, 1.3)
    contrast: tuple[float, float] = (0.75, 1.0)
    # Sensor noise: standard deviation of the pixel noise, grey levels, for the thesis camera
    # (noise_sigma 2.0); a scenario's own noise scales it (trial_scenario).
    noise_sigma: tuple[float, float] = (1.0, 5.0)
    # Flow-deck drift: a factor on the scenario's own drift (its `vehicle.flow_bias_mps`, the
    # wandering bias, and `vehicle.flow_drift_m_per_min`, the steady drift), so a scenario
    # sets the centre and can make it worse. At the default bias (2.5 mm/s) 0-2 gives 0-5 mm/s:
    # measured drift on carpet was 0.06-0.17 m per minute (1-3 mm/s) in two flights of three
    # (flow deck against motion capture, bitcraze/positioning_dataset), covered with margin.
    flow_drift_scale: tuple[float, float] = (0.0, 2.0)

    def __post_init__(self) -> None:
        for name, (lo, hi) in asdict(self).items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"ranges.{name}: need finite lo <= hi, got ({lo}, {hi})")
        lo, hi = self.distance_m
        if lo <= 0.0:
            raise ValueError(f"ranges.distance_m: must be positive, got ({lo}, {hi})")
        lo, hi = self.flow_drift_scale
        if lo < 0.0:
            raise ValueError(f"ranges.flow_drift_scale: must be >= 0, got ({lo}, {hi})")


@dataclass(frozen=True)
class TrialSpec:
    """One trial: where it starts and what the world is like."""

    index: int
    seed: int  # seeds the simulator (noise, faults' randomness) of this trial
    distance_m: float
    angle_deg: float
    lateral_offset_m: float
    yaw_offset_deg: float
    exposure: float
    contrast: float
    noise_sigma: float
    flow_drift_scale: float  # times the scenario's flow-deck bias and drift

    def start_pose_W(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of the vehicle on the floor, world frame."""
        a = math.radians(self.angle_deg)
        # On the bearing ray, then across the line of sight.
        x = self.distance_m * math.cos(a) - self.lateral_offset_m * math.sin(a)
        y = self.distance_m * math.sin(a) + self.lateral_offset_m * math.cos(a)
        # Facing the marker centre: body x along -(x, y).
        yaw = math.atan2(-y, -x) + math.radians(self.yaw_offset_deg)
        return x, y, math.atan2(math.sin(yaw), math.cos(yaw))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def trial_scenario(spec: TrialSpec, scenario: Scenario, random_start: bool = True) -> Scenario:
    """`scenario` with the trial's start (when `random_start`), lighting, sensor noise and
    flow-deck drift, each around the scenario's own values so a scenario can make them worse:
    exposure and contrast scale the scenario camera's, the noise scales it too
    (`spec.noise_sigma` is the draw for the thesis camera's 2.0 gray levels: a trial's noise
    is 0.5-2.5 times the scenario's), and the drift scale multiplies the scenario vehicle's
    flow bias and steady drift."""
    cam = scenario.camera
    cam = replace(
        cam,
        exposure=cam.exposure * spec.exposure,
        contrast=cam.contrast * spec.contrast,
        noise_sigma=camera_noise_sigma(spec, cam.noise_sigma),
    )
    vehicle = scenario.vehicle
    # Scaled up, a drift near its key's upper bound stays at the bound (not refused mid-run).
    drift_hi = next(f for f in fields(vehicle) if f.name == "flow_drift_m_per_min").metadata["hi"]
    vehicle = replace(
        vehicle,
        flow_bias_mps=vehicle.flow_bias_mps * spec.flow_drift_scale,
        flow_drift_m_per_min=min(vehicle.flow_drift_m_per_min * spec.flow_drift_scale, drift_hi),
    )
    out = replace(scenario, camera=cam, vehicle=vehicle)
    if random_start:
        if scenario.marker.on_floor:
            x, y, yaw = floor_start_pose_W(spec, scenario)
        else:
            x, y, yaw = spec.start_pose_W()
        out = replace(out, start=StartPose(x, y, scenario.start.z_m, math.degrees(yaw)))
    return out


# A marker on the floor is landed on from beside it: this far from its centre, in any
# direction and with any heading (the precision landing's search sees it from above).
FLOOR_START_OFFSET_M = (0.3, 0.5)


def floor_start_pose_W(spec: TrialSpec, scenario: Scenario) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of a start beside a floor marker: the trial's distance, bearing and
    heading draws (within the default TrialRanges) mapped onto FLOOR_START_OFFSET_M, all
    bearings and all headings, around the marker's centre."""
    r = TrialRanges()

    def frac(value: float, lo_hi: tuple[float, float]) -> float:
        lo, hi = lo_hi
        return min(max((value - lo) / (hi - lo), 0.0), 1.0)

    lo, hi = FLOOR_START_OFFSET_M
    offset = lo + (hi - lo) * frac(spec.distance_m, r.distance_m)
    bearing = math.pi * (2.0 * frac(spec.angle_deg, r.angle_deg) - 1.0)
    yaw = math.pi * (2.0 * frac(spec.yaw_offset_deg, r.yaw_offset_deg) - 1.0)
    m = scenario.marker
    return m.floor_x_m + offset * math.cos(bearing), m.floor_y_m + offset * math.sin(bearing), yaw


# -- camera draws around the scenario's values ---------------------------------------------------
def camera_noise_sigma(spec: TrialSpec, scenario_sigma: float) -> float:
    """The trial's sensor noise: the scenario's scaled by the trial's draw against the thesis
    camera's (the thesis scenario gets the draw itself: halving and doubling are exact)."""
    return scenario_sigma * (spec.noise_sigma / THESIS_NOISE_SIGMA)


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(lo if lo == hi else rng.uniform(lo, hi))


def make_trial(index: int, seed: int, ranges: TrialRanges | None = None) -> TrialSpec:
    if not (isinstance(index, int) and index >= 0):
        raise ValueError(f"index: must be a non-negative integer, got {index!r}")
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
    r = ranges if ranges is not None else TrialRanges()
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    return TrialSpec(
        index=index,
        seed=int(rng.integers(0, 2**31 - 1)),
        distance_m=_uniform(rng, r.distance_m),
        angle_deg=_uniform(rng, r.angle_deg),
        lateral_offset_m=_uniform(rng, r.lateral_offset_m),
        yaw_offset_deg=_uniform(rng, r.yaw_offset_deg),
        exposure=_uniform(rng, r.exposure),
        contrast=_uniform(rng, r.contrast),
        noise_sigma=_uniform(rng, r.noise_sigma),
        flow_drift_scale=_uniform(rng, r.flow_drift_scale),
    )


def generate_trials(n: int, seed: int, ranges: TrialRanges | None = None) -> list[TrialSpec]:
    """`n` trials of the experiment with base seed `seed`."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"trials: must be a positive integer, got {n!r}")
    return [make_trial(i, seed, ranges) for i in range(n)]


def thesis_trial(index: int = 0, seed: int = 0) -> TrialSpec:
    """The thesis's own start (1.5 m, 30 deg, facing the marker) in a nominal world."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    return TrialSpec(
        index=index,
        seed=int(rng.integers(0, 2**31 - 1)),
        distance_m=THESIS_DISTANCE_M,
        angle_deg=THESIS_ANGLE_DEG,
        lateral_offset_m=0.0,
        yaw_offset_deg=0.0,
        exposure=1.0,
        contrast=1.0,
        noise_sigma=2.0,
        flow_drift_scale=1.0,  # the scenario's own drift
    )
