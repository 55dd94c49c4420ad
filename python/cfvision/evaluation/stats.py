"""Trial results, their statistics (the JSON of `cfvision eval`) and the table of thesis 5.5.

Landing offsets are in the marker frame M relative to the target spot (docs/frames.md): `x_m`
positive farther from the marker than the stand-off, `y_m` positive to the viewer's right;
`yaw_deg` is the relative yaw at touchdown (0: facing the marker). Standard deviations are
population ones (ddof = 0), as thesis Table 5.5 computes them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from cfvision.evaluation.numbers import value_stats
from cfvision.evaluation.route_cycles import (
    format_cycles_table,
    format_route_table,
    summarise_cycles,
    summarise_route,
)
from cfvision.sim.world.goal import LandingGoal

OUTCOMES = ("landed", "aborted", "crashed")
WITHIN_5CM_M = 0.05
WITHIN_10CM_M = 0.10


@dataclass(frozen=True)
class TrialResult:
    """What one trial did. The landing fields are NaN when the vehicle never touched down."""

    index: int
    seed: int
    outcome: str  # one of OUTCOMES
    reason: str
    x_m: float = math.nan
    y_m: float = math.nan
    error_m: float = math.nan
    yaw_deg: float = math.nan
    time_to_land_s: float = math.nan  # from the start of the mission to touchdown
    sim_time_s: float = math.nan
    wall_time_s: float = math.nan
    rate_hz_mean: float = math.nan
    latency_ms_p50: float = math.nan
    spec: Mapping[str, Any] = field(default_factory=dict)
    # The steady push the integral terms last held against (M frame, the drift velocity it
    # would cause; NaN: they never commanded an offset).
    wind_vx_M_mps: float = math.nan
    wind_vy_M_mps: float = math.nan
    # `cfvision eval --mission`: the route's waypoints (evaluation.route_cycles.route_record);
    # `--cycles`: each recharge cycle (cycles_record). None: not flown (left out of the JSON).
    route: Mapping[str, Any] | None = None
    cycles: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome: expected one of {OUTCOMES}, got {self.outcome!r}")

    @property
    def landed(self) -> bool:
        return self.outcome == "landed" and math.isfinite(self.error_m)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["spec"] = dict(self.spec)
        for key in ("route", "cycles"):
            if d[key] is None:
                del d[key]  # a plain landing's trials keep their fields
        return {k: _json_value(v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrialResult:
        def num(key: str) -> float:
            v = d.get(key)
            return math.nan if v is None else float(v)

        return cls(
            index=int(d["index"]),
            seed=int(d["seed"]),
            outcome=str(d["outcome"]),
            reason=str(d.get("reason", "")),
            x_m=num("x_m"),
            y_m=num("y_m"),
            error_m=num("error_m"),
            yaw_deg=num("yaw_deg"),
            time_to_land_s=num("time_to_land_s"),
            sim_time_s=num("sim_time_s"),
            wall_time_s=num("wall_time_s"),
            rate_hz_mean=num("rate_hz_mean"),
            latency_ms_p50=num("latency_ms_p50"),
            spec=dict(d.get("spec") or {}),
            wind_vx_M_mps=num("wind_vx_M_mps"),
            wind_vy_M_mps=num("wind_vy_M_mps"),
            route=_nan_from_null(d["route"]) if d.get("route") is not None else None,
            cycles=_nan_from_null(d["cycles"]) if d.get("cycles") is not None else None,
        )


def _json_number(value: Any) -> Any:
    """NaN and infinities become null: JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _json_value(value: Any) -> Any:
    """`_json_number` through nested objects and lists."""
    if isinstance(value, Mapping):
        return {k: _json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    return _json_number(value)


def _nan_from_null(value: Any) -> Any:
    """The inverse of `_json_value` for a route's or cycles' record: null numbers are NaN
    (every null in them stands for a number)."""
    if isinstance(value, Mapping):
        return {k: _nan_from_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_from_null(v) for v in value]
    return math.nan if value is None else value


def summarise(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The JSON object of `cfvision eval` . Counts are over all trials;
    error, offset, yaw and time statistics over the trials that landed."""
    landed = [r for r in results if r.landed]
    counts = {o: sum(r.outcome == o for r in results) for o in OUTCOMES}
    out: dict[str, Any] = {
        "trials": len(results),
        "landed": counts["landed"],
        "aborted": counts["aborted"],
        "crashed": counts["crashed"],
        "within_5cm": sum(r.error_m <= WITHIN_5CM_M for r in landed),
        "within_10cm": sum(r.error_m <= WITHIN_10CM_M for r in landed),
        "error_m": value_stats([r.error_m for r in landed], ("mean", "std", "p50", "p95", "max")),
        "x_m": value_stats([r.x_m for r in landed], ("mean", "std")),
        "y_m": value_stats([r.y_m for r in landed], ("mean", "std")),
        "yaw_deg": value_stats([r.yaw_deg for r in landed], ("mean", "std")),
        "time_to_land_s": value_stats([r.time_to_land_s for r in landed], ("p50", "p95")),
    }
    # `--mission` and `--cycles` add their own objects (a plain landing's summary is as it was)
    route = summarise_route(results)
    if route is not None:
        out["route"] = route
    cycles = summarise_cycles(results)
    if cycles is not None:
        out["cycles"] = cycles
    return out


# The goal of a scenario without a `[goal]` table: the still-air thesis goal.
Goal = LandingGoal


def check_goal(summary: Mapping[str, Any], goal: LandingGoal | None = None) -> list[str]:
    """What the summary misses of the goal (empty: met), each with the measured number."""
    g = goal if goal is not None else LandingGoal()
    n = int(summary["trials"])
    misses: list[str] = []
    if n == 0:
        return ["no trials"]
    landed = int(summary["landed"]) / n
    if landed < g.min_landed_fraction:
        misses.append(f"landed {summary['landed']}/{n} < {100 * g.min_landed_fraction:g} %")
    within = int(summary["within_5cm"]) / n
    if within < g.min_within_5cm_fraction:
        misses.append(
            f"within 5 cm {summary['within_5cm']}/{n} < {100 * g.min_within_5cm_fraction:g} %"
        )
    for axis in ("x_m", "y_m"):
        std = summary[axis]["std"]
        if std is None or std > g.max_axis_std_m:
            shown = "n/a" if std is None else f"{100 * std:.2f} cm"
            misses.append(f"{axis[0]} std {shown} > {100 * g.max_axis_std_m:g} cm")
    return misses


def _fmt(value: float | None, scale: float = 1.0, width: int = 8, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value * scale:>{width}.{digits}f}"


def format_table(
    results: Sequence[TrialResult],
    summary: Mapping[str, Any] | None = None,
    max_rows: int | None = None,
    thesis: Mapping[str, Any] | None = None,
) -> str:
    """A table like thesis Table 5.5: one row per trial (x, y in cm, yaw in degrees), then
    mean and standard deviation, counts, and the thesis's own row for comparison."""
    s = summary if summary is not None else summarise(results)
    rows = sorted(results, key=lambda r: r.index)
    head = f"{'trial':>5} {'x [cm]':>8} {'y [cm]':>8} {'yaw [deg]':>9} {'err [cm]':>8} "
    head += f"{'t [s]':>7}  outcome"
    lines = [head, "-" * (len(head) + 10)]
    shown = rows if max_rows is None or len(rows) <= max_rows else rows[:max_rows]
    for r in shown:
        note = r.outcome if r.landed else f"{r.outcome}: {r.reason}"
        lines.append(
            f"{r.index:>5} {_fmt(r.x_m, 100)} {_fmt(r.y_m, 100)} {_fmt(r.yaw_deg, 1, 9)} "
            f"{_fmt(r.error_m, 100)} {_fmt(r.time_to_land_s, 1, 7, 1)}  {note}"
        )
    if len(shown) < len(rows):
        lines.append(f"{'...':>5} ({len(rows) - len(shown)} more trials)")
    lines.append("-" * (len(head) + 10))
    lines.append(
        f"{'mu':>5} {_fmt(s['x_m']['mean'], 100)} {_fmt(s['y_m']['mean'], 100)} "
        f"{_fmt(s['yaw_deg']['mean'], 1, 9)} {_fmt(s['error_m']['mean'], 100)}"
    )
    lines.append(
        f"{'sigma':>5} {_fmt(s['x_m']['std'], 100)} {_fmt(s['y_m']['std'], 100)} "
        f"{_fmt(s['yaw_deg']['std'], 1, 9)} {_fmt(s['error_m']['std'], 100)}"
    )
    n = max(int(s["trials"]), 1)
    lines.append("")
    lines.append(
        f"trials {s['trials']}: landed {s['landed']}, aborted {s['aborted']}, crashed "
        f"{s['crashed']}; within 5 cm {s['within_5cm']} ({100 * s['within_5cm'] / n:.0f} %), "
        f"within 10 cm {s['within_10cm']} ({100 * s['within_10cm'] / n:.0f} %)"
    )
    err, ttl = s["error_m"], s["time_to_land_s"]
    lines.append(
        f"error: p50 {_fmt(err['p50'], 100, 0)} cm, p95 {_fmt(err['p95'], 100, 0)} cm, "
        f"max {_fmt(err['max'], 100, 0)} cm; time to land p50 {_fmt(ttl['p50'], 1, 0, 1)} s, "
        f"p95 {_fmt(ttl['p95'], 1, 0, 1)} s"
    )
    # over every trial that flew against a push, landed or not (each trial's own in trials.json)
    wind = value_stats([math.hypot(r.wind_vx_M_mps, r.wind_vy_M_mps) for r in rows], ("p50", "max"))
    if wind["p50"] is not None and wind["max"] is not None:
        lines.append(
            f"wind estimate (the push the integral terms held against last): p50"
            f" {_fmt(wind['p50'], 100, 0, 1)} cm/s, max {_fmt(wind['max'], 100, 0, 1)} cm/s"
        )
    if thesis is not None:
        mean, std = thesis.get("mean_x_y_yaw"), thesis.get("std_x_y_yaw")
        if mean and std:
            lines.append(
                f"thesis 5.6 (5 flights): mu x {mean[0]:.2f} cm, y {mean[1]:.2f} cm, yaw "
                f"{mean[2]:.2f} deg; sigma x {std[0]:.2f} cm, y {std[1]:.2f} cm, yaw "
                f"{std[2]:.2f} deg"
            )
    if s.get("route") is not None:
        lines += ["", format_route_table(s["route"])]
    if s.get("cycles") is not None:
        lines += ["", format_cycles_table(s["cycles"])]
    return "\n".join(lines)


def format_sweep_table(keys: Sequence[str], points: Sequence[Mapping[str, Any]]) -> str:
    """One row per sweep point (each: `values`, a key -> value mapping, and `summary`, as
    `summarise` makes it): landed and within 5 cm as percentages of the trials, mean and sigma
    of x, y (cm) and yaw (deg), mean error (cm), time to land p50 and p95 (s)."""

    def shown(value: Any) -> str:
        return f"{value:g}" if isinstance(value, float) else str(value)

    widths = [max(len(k), *(len(shown(p["values"][k])) for p in points)) for k in keys]
    head = " ".join(f"{k:>{w}}" for k, w in zip(keys, widths, strict=True))
    head += (
        f" {'landed':>7} {'<5cm':>5} {'err [cm]':>8} {'mu x':>6} {'sig x':>6} {'mu y':>6} "
        f"{'sig y':>6} {'mu yaw':>7} {'sig yaw':>7} {'t50 [s]':>7} {'t95 [s]':>7}"
    )
    lines = [head, "-" * len(head)]
    for p in points:
        s = p["summary"]
        ttl = s["time_to_land_s"]
        n = max(int(s["trials"]), 1)
        row = " ".join(f"{shown(p['values'][k]):>{w}}" for k, w in zip(keys, widths, strict=True))
        row += (
            f" {100 * s['landed'] / n:>6.0f}% {100 * s['within_5cm'] / n:>4.0f}% "
            f"{_fmt(s['error_m']['mean'], 100)} "
            f"{_fmt(s['x_m']['mean'], 100, 6)} {_fmt(s['x_m']['std'], 100, 6)} "
            f"{_fmt(s['y_m']['mean'], 100, 6)} {_fmt(s['y_m']['std'], 100, 6)} "
            f"{_fmt(s['yaw_deg']['mean'], 1, 7)} {_fmt(s['yaw_deg']['std'], 1, 7)} "
            f"{_fmt(ttl['p50'], 1, 7, 1)} {_fmt(ttl['p95'], 1, 7, 1)}"
        )
        lines.append(row)
    n_trials = points[0]["summary"]["trials"] if points else 0
    lines.append(
        f"{len(points)} points x {n_trials} trials, the same trials at every point; "
        "x, y and err in cm, yaw in deg"
    )
    return "\n".join(lines)
