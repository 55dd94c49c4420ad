"""The marker's own motion, as the mission estimates it: where the marker is on the vehicle's
odometry, and a constant-velocity fit of that track.

The vision filter measures the body relative to the marker; the flow deck's odometry says how
the body itself moves. The marker's position on the odometry is the body's less the relative
position turned into the odometry frame, and its velocity the slope of that position over a
short window: own velocity less the rate of the relative position, without differentiating
either (a least-squares line through a window of noisy positions, where a difference of two
would amplify their noise). The same fit of the marker's heading gives its turn rate.

PX4's landing_target_estimator (its moving-target mode, LTEST_MODE) and ArduPilot's
AC_PrecLand (the moving-target bit of PLND_OPTIONS) track a moving target the same way, from
the relative measurement and the vehicle's own velocity, in a Kalman filter; a window fit is
enough at the speeds the mission follows (a few cm/s).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from cfvision.frames import wrap_angle, yaw_in_marker_from_relative
from cfvision.link.base import Telemetry
from cfvision.mission.ticks import Estimate

# The fit needs samples over at least this fraction of its window before it says anything.
_MIN_COVERAGE = 0.6
_MIN_SAMPLES = 5


@dataclass(frozen=True)
class MarkerOnOdometry:
    """The marker on the odometry at one time: its centre (x_m, y_m) and the heading of its
    x axis (out of its face), odometry frame."""

    t_s: float
    x_m: float
    y_m: float
    axis_rad: float

    def spot(self, forward_m: float, lateral_m: float = 0.0) -> tuple[float, float]:
        """The odometry position of the point (forward_m, lateral_m) of the marker's frame."""
        c, s = math.cos(self.axis_rad), math.sin(self.axis_rad)
        return self.x_m + c * forward_m - s * lateral_m, self.y_m + s * forward_m + c * lateral_m

    def forward_of(self, x_m: float, y_m: float) -> float:
        """How far in front of the marker (along its x axis) the odometry point (x_m, y_m) is."""
        return math.cos(self.axis_rad) * (x_m - self.x_m) + math.sin(self.axis_rad) * (
            y_m - self.y_m
        )


@dataclass(frozen=True)
class MarkerVelocity:
    """The fitted motion of the marker, odometry frame: velocity (m/s) and turn rate
    (rad/s), at the newest sample's time."""

    t_s: float
    vx_mps: float
    vy_mps: float
    yaw_rate_rad_s: float

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vx_mps, self.vy_mps)


def marker_on_odometry(t_s: float, est: Estimate, tel: Telemetry) -> MarkerOnOdometry | None:
    """Where the marker is on the odometry at `t_s` (the estimate's time), None without
    odometry (position and yaw). The telemetry is carried to `t_s` at its own velocity when
    it has one (it arrived a log period or two earlier)."""
    if not all(math.isfinite(v) for v in (tel.x_m, tel.y_m, tel.yaw_rad)):
        return None
    bx, by = tel.x_m, tel.y_m
    if all(math.isfinite(v) for v in (tel.vx_mps, tel.vy_mps, tel.t_s)):
        age = max(t_s - tel.t_s, 0.0)
        bx, by = bx + tel.vx_mps * age, by + tel.vy_mps * age
    # M's x axis in the odometry frame: the body's heading is yaw_rel + pi in M, tel.yaw here
    axis = wrap_angle(tel.yaw_rad - yaw_in_marker_from_relative(est.yaw_rel_rad))
    c, s = math.cos(axis), math.sin(axis)
    fx, ly = est.forward_m, est.lateral_m
    return MarkerOnOdometry(t_s, bx - (c * fx - s * ly), by - (s * fx + c * ly), axis)


class MarkerMotionEstimator:
    """A constant-velocity fit of the marker's recent placements over `window_s`."""

    def __init__(self, window_s: float) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s: must be positive and finite, got {window_s}")
        self.window_s = window_s
        self._samples: deque[MarkerOnOdometry] = deque()
        self._axis_unwrapped = 0.0

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()

    @property
    def latest(self) -> MarkerOnOdometry | None:
        return self._samples[-1] if self._samples else None

    def add(self, placement: MarkerOnOdometry) -> None:
        if self._samples and placement.t_s <= self._samples[-1].t_s:
            if placement.t_s < self._samples[-1].t_s:
                self.clear()  # time went backwards: the track is not one track
            else:
                return
        # the heading unwrapped along the track, so the fit sees no jump at +-pi
        if self._samples:
            step = wrap_angle(placement.axis_rad - self._samples[-1].axis_rad)
            self._axis_unwrapped += step
        else:
            self._axis_unwrapped = placement.axis_rad
        self._samples.append(
            MarkerOnOdometry(placement.t_s, placement.x_m, placement.y_m, self._axis_unwrapped)
        )
        while self._samples and self._samples[0].t_s < placement.t_s - self.window_s:
            self._samples.popleft()

    def velocity(self) -> MarkerVelocity | None:
        """The least-squares slopes of x, y and heading over the window; None until the
        samples cover most of it."""
        n = len(self._samples)
        if n < _MIN_SAMPLES:
            return None
        t0 = self._samples[0].t_s
        t_end = self._samples[-1].t_s
        if t_end - t0 < _MIN_COVERAGE * self.window_s:
            return None
        ts = [p.t_s - t0 for p in self._samples]
        mean_t = sum(ts) / n
        var_t = sum((t - mean_t) ** 2 for t in ts)
        if var_t <= 0.0:
            return None

        def slope(values: list[float]) -> float:
            mean_v = sum(values) / n
            return sum((t - mean_t) * (v - mean_v) for t, v in zip(ts, values, strict=True)) / var_t

        return MarkerVelocity(
            t_end,
            slope([p.x_m for p in self._samples]),
            slope([p.y_m for p in self._samples]),
            slope([p.axis_rad for p in self._samples]),
        )
