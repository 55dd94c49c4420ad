"""A trial's route (`cfvision eval --mission`) and recharge cycles (`cfvision eval --cycles`):
what each trial records of them from the simulator's ground truth, their statistics over the
trials (the `route` and `cycles` objects of the eval's JSON) and their tables.

A waypoint's error is the true horizontal distance of the vehicle, when the mission counted
it arrived, from the waypoint's spot computed from the scenario's marker poses
(`flights.route_truth`); it is within tolerance when its true forward and lateral errors are
within the mission's own arrive tolerances (`approach.arrive_forward_tol_m`,
`arrive_lateral_tol_m`). A cycle's landing error is the true distance at rest from the landing
spot, and it is within the pad tolerance when the true distance from the pad centre is within
`recharge.pad_tolerance_m`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from cfvision.evaluation.numbers import value_stats

if TYPE_CHECKING:
    from cfvision.evaluation.stats import TrialResult
    from cfvision.mission.config import MissionConfig

NAN = math.nan


def _num(value: Any) -> float:
    """A JSON number (None for NaN) or a float as a float."""
    return NAN if value is None else float(value)


# -- per trial ------------------------------------------------------------------------------------
def route_record(
    route: Mapping[str, Any], touchdown_t_s: float, config: MissionConfig
) -> dict[str, Any]:
    """A trial's route from its flight summary's `route` (`flights.route_truth`): per planned
    waypoint whether it was reached, its true error and the time of its leg (from the previous
    waypoint's arrival, its hold included; the first from the mission's start, take-off
    included), and the landing leg's time (last arrival to touchdown)."""
    fwd_tol = config.approach.arrive_forward_tol_m
    lat_tol = config.approach.arrive_lateral_tol_m
    reached = {int(w["leg"]): w for w in route.get("waypoints", [])}
    waypoints: list[dict[str, Any]] = []
    t_prev = 0.0
    for leg in route.get("legs", []):
        if leg["lands"]:
            continue
        index = int(leg["leg"])
        w = reached.get(index)
        truth = (w or {}).get("truth") or {}
        t_s = NAN if w is None else float(w["t_s"])
        forward, lateral = _num(truth.get("forward_m")), _num(truth.get("lateral_m"))
        waypoints.append(
            {
                "leg": index,
                "marker": int(leg["marker"]),
                "reached": w is not None,
                "t_s": t_s,
                "leg_s": t_s - t_prev,
                "error_m": _num(truth.get("error_m")),
                "forward_m": forward,
                "lateral_m": lateral,
                "z_m": _num(truth.get("z_m")),
                "yaw_error_deg": _num(truth.get("yaw_error_deg")),
                # NaN compares false: an unreached waypoint is not within tolerance
                "within_tolerance": bool(abs(forward) <= fwd_tol and abs(lateral) <= lat_tol),
            }
        )
        if w is not None:
            t_prev = t_s
    all_reached = all(w["reached"] for w in waypoints)
    landing = route.get("landing") or {}
    return {
        "waypoints_planned": len(waypoints),
        "waypoints_reached": sum(w["reached"] for w in waypoints),
        "tolerance_forward_m": fwd_tol,
        "tolerance_lateral_m": lat_tol,
        "waypoints": waypoints,
        "landing_marker": landing.get("marker"),
        "landing_leg_s": touchdown_t_s - t_prev if all_reached else NAN,
    }


def cycles_record(
    cycles: Sequence[Mapping[str, Any]], planned: int, config: MissionConfig
) -> dict[str, Any]:
    """A trial's recharge cycles from its mission result's `cycles` (one entry per landing
    attempt, `mission.recharge.CycleRecord`): per cycle its last attempt's outcome, the true
    landing error and pad distance (the simulator's judge), the retries and the charge time
    (`charge_s`: the wait on the pad, also one that ended because the pad did not charge;
    `charged`: the wait ended charged and the next cycle flew). A cycle is completed when it
    charged and the next one flew, the last one when it landed on the pad by the mission's own
    check."""
    tol = config.recharge.pad_tolerance_m
    by_cycle: dict[int, list[Mapping[str, Any]]] = {}
    for c in cycles:
        by_cycle.setdefault(int(c["cycle"]), []).append(c)
    out: list[dict[str, Any]] = []
    for cycle, attempts in sorted(by_cycle.items()):
        last = attempts[-1]
        sim = last.get("sim") or {}
        pad = _num(sim.get("pad_distance_m"))
        landed = last["outcome"] == "landed"
        # the loop flies the next cycle only once the battery is back at the resume level
        charged = cycle + 1 in by_cycle
        on_pad = bool(last.get("on_pad"))
        out.append(
            {
                "cycle": cycle,
                "attempts": len(attempts),
                "retries": int(last.get("retries", len(attempts) - 1)),
                "outcome": str(last["outcome"]),
                "on_pad": on_pad,
                "landing_error_m": _num(sim.get("landing_error_m")) if landed else NAN,
                "pad_distance_m": pad if landed else NAN,
                "within_pad_tolerance": bool(landed and pad <= tol),
                "mission_landing_error_m": _num(last.get("landing_error_m")),
                "charge_s": _num(last.get("charge_s")),
                "charged": charged,
                "completed": charged if cycle < planned else landed and on_pad,
            }
        )
    completed = sum(c["completed"] for c in out)
    return {"planned": planned, "completed": completed, "pad_tolerance_m": tol, "cycles": out}


# -- over the trials ------------------------------------------------------------------------------
def summarise_route(results: Sequence[TrialResult]) -> dict[str, Any] | None:
    """The eval summary's `route` (None: no trial flew a route). Counts are over all trials
    (a trial that never reached a waypoint counts against it); errors and times over the
    trials that reached it."""
    rows = [r.route for r in results if r.route is not None]
    if not rows:
        return None
    planned = max(int(rt["waypoints_planned"]) for rt in rows)
    waypoints: list[dict[str, Any]] = []
    for i in range(planned):
        entries = [rt["waypoints"][i] for rt in rows if i < len(rt["waypoints"])]
        reached = [e for e in entries if e["reached"]]
        waypoints.append(
            {
                "leg": i,
                "marker": entries[0]["marker"],
                "reached": len(reached),
                "within_tolerance": sum(bool(e["within_tolerance"]) for e in entries),
                "error_m": value_stats(
                    [_num(e["error_m"]) for e in reached], ("p50", "p95", "max")
                ),
                "abs_z_m": value_stats([abs(_num(e["z_m"])) for e in reached], ("p50", "max")),
                "abs_yaw_error_deg": value_stats(
                    [abs(_num(e["yaw_error_deg"])) for e in reached], ("p50", "max")
                ),
                "leg_s": value_stats([_num(e["leg_s"]) for e in reached], ("p50", "p95")),
            }
        )
    first = rows[0]
    return {
        "trials": len(results),
        "waypoints_planned": planned,
        "all_reached": sum(int(rt["waypoints_reached"]) == planned for rt in rows),
        "tolerance_forward_m": first["tolerance_forward_m"],
        "tolerance_lateral_m": first["tolerance_lateral_m"],
        "waypoints": waypoints,
        "landing_marker": first.get("landing_marker"),
        "landing_leg_s": value_stats([_num(rt["landing_leg_s"]) for rt in rows], ("p50", "p95")),
    }


def summarise_cycles(results: Sequence[TrialResult]) -> dict[str, Any] | None:
    """The eval summary's `cycles` (None: no trial flew cycles). Counts are over all trials;
    errors and times over the trials that landed in that cycle."""
    rows = [r.cycles for r in results if r.cycles is not None]
    if not rows:
        return None
    planned = max(int(c["planned"]) for c in rows)
    per_cycle: list[dict[str, Any]] = []
    for n in range(1, planned + 1):
        entries = [c for rec in rows for c in rec["cycles"] if int(c["cycle"]) == n]
        landed = [c for c in entries if c["outcome"] == "landed"]
        per_cycle.append(
            {
                "cycle": n,
                "flown": len(entries),
                "landed": len(landed),
                "on_pad": sum(bool(c["on_pad"]) for c in entries),
                "within_pad_tolerance": sum(bool(c["within_pad_tolerance"]) for c in entries),
                "landing_error_m": value_stats(
                    [_num(c["landing_error_m"]) for c in landed], ("p50", "p95", "max")
                ),
                "pad_distance_m": value_stats(
                    [_num(c["pad_distance_m"]) for c in landed], ("p50", "p95", "max")
                ),
                "retries": {
                    "total": sum(int(c["retries"]) for c in entries),
                    "max": max((int(c["retries"]) for c in entries), default=0),
                },
                "completed": sum(bool(c["completed"]) for c in entries),
                "charged": sum(bool(c["charged"]) for c in entries),
                # over the waits that charged (a pad that never charged waits seconds)
                "charge_s": value_stats(
                    [_num(c["charge_s"]) for c in entries if c["charged"]], ("p50", "p95")
                ),
            }
        )
    completed = [int(c["completed"]) for c in rows]
    return {
        "trials": len(results),
        "planned": planned,
        "all_completed": sum(k == planned for k in completed),
        "completed_mean": float(np.mean(completed)),
        "pad_tolerance_m": rows[0]["pad_tolerance_m"],
        "per_cycle": per_cycle,
    }


# -- tables ---------------------------------------------------------------------------------------
def _cm(value: float | None, width: int = 7) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{100.0 * value:>{width}.2f}"


def _s(value: float | None, width: int = 7) -> str:
    if value is None or not math.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.1f}"


def _share(count: int, n: int) -> str:
    return f"{count}/{n} ({100.0 * count / max(n, 1):.0f} %)"


def format_route_table(route: Mapping[str, Any]) -> str:
    """The route's waypoints, one row each: reached, true error p50 / p95 / max (cm), within
    the arrive tolerance, leg time p50 / p95; then the landing leg."""
    n = int(route["trials"])
    head = (
        f"{'waypoint':>8} {'marker':>6} {'reached':>8} {'err p50':>7} {'err p95':>7} "
        f"{'err max':>7} {'in tol':>12} {'leg p50':>7} {'leg p95':>7}"
    )
    lines = [
        f"route: {route['waypoints_planned']} waypoints, all reached in"
        f" {_share(int(route['all_reached']), n)} trials; true error at arrival in cm,"
        f" within tolerance: |forward| <= {100 * route['tolerance_forward_m']:g} cm and"
        f" |lateral| <= {100 * route['tolerance_lateral_m']:g} cm; leg times in s",
        head,
        "-" * len(head),
    ]
    for w in route["waypoints"]:
        err, leg = w["error_m"], w["leg_s"]
        lines.append(
            f"{w['leg'] + 1:>8} {w['marker']:>6} {str(w['reached']) + '/' + str(n):>8} "
            f"{_cm(err['p50'])} {_cm(err['p95'])} {_cm(err['max'])} "
            f"{_share(int(w['within_tolerance']), n):>12} {_s(leg['p50'])} {_s(leg['p95'])}"
        )
    land = route["landing_leg_s"]
    lines.append(
        f"{'land':>8} {route.get('landing_marker') or '-':>6} {'':>8} {'':>7} {'':>7} {'':>7}"
        f" {'':>12} {_s(land['p50'])} {_s(land['p95'])}"
    )
    return "\n".join(lines)


def format_cycles_table(cycles: Mapping[str, Any]) -> str:
    """The recharge cycles, one row each: landed on the pad, true landing error p50 / p95 /
    max (cm), within the pad tolerance, retries, charge time p50 / p95."""
    n = int(cycles["trials"])
    head = (
        f"{'cycle':>5} {'done':>6} {'on pad':>8} {'err p50':>7} {'err p95':>7} {'err max':>7} "
        f"{'in pad tol':>12} {'retries':>7} {'charge p50':>10} {'charge p95':>10}"
    )
    lines = [
        f"cycles: {cycles['planned']} planned, all completed in"
        f" {_share(int(cycles['all_completed']), n)} trials (mean"
        f" {cycles['completed_mean']:.2f}); done: charged and flew on (the last: landed on"
        " the pad); on pad: by the mission's own check; true landing error in cm; in pad tol:"
        f" true distance from the pad centre within {100 * cycles['pad_tolerance_m']:g} cm;"
        " charge time in s, of the waits that charged",
        head,
        "-" * len(head),
    ]
    for c in cycles["per_cycle"]:
        err, charge = c["landing_error_m"], c["charge_s"]
        lines.append(
            f"{c['cycle']:>5} {str(c['completed']) + '/' + str(n):>6}"
            f" {str(c['on_pad']) + '/' + str(n):>8} "
            f"{_cm(err['p50'])} {_cm(err['p95'])} {_cm(err['max'])} "
            f"{_share(int(c['within_pad_tolerance']), n):>12} {c['retries']['total']:>7} "
            f"{_s(charge['p50'], 10)} {_s(charge['p95'], 10)}"
        )
    return "\n".join(lines)
