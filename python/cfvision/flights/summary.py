"""What every kind of flight says of itself: the `--json` object and its log's summary.json.

One builder for real-time flights (cflib, the simulator over UDP) and lockstep ones, so both
name the same things the same way; a lockstep flight adds what only it knows under `sim`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from cfvision.flightlog.writer import FlightLogWriter
from cfvision.mission.config import MissionConfig
from cfvision.mission.runner import MissionResult
from cfvision.mission.states import Outcome, State
from cfvision.sim.world.world import LandingError


class LinkStats(Protocol):
    """What a link counts of the setpoints that reached cflib (CflibLink)."""

    @property
    def max_setpoint_gap_s(self) -> float: ...

    @property
    def keepalives_sent(self) -> int: ...


def flight_summary(
    result: MissionResult,
    *,
    uri: str,
    backend: str,
    sim: Mapping[str, Any] | None,
    landing: LandingError | None,
    log_dir: Path | None,
    log: Mapping[str, Any] | None,
    signals: Sequence[str] = (),
) -> dict[str, Any]:
    """The `--json` object of a flight (non-finite numbers as None). `landing` is the
    simulator's measurement, None on a real vehicle; `log` the flight log's status."""
    took_off = any(tr["to"] == State.TAKEOFF.value for tr in result.transitions)
    ending = flight_ending(result, took_off)
    summary: dict[str, Any] = {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "uri": uri,
        "backend": backend,
        "sim": None if sim is None else dict(sim),
        "duration_s": result.duration_s,
        "loop": result.loop,
        "frames": result.frames,
        "landing": landing_dict(landing) if took_off else None,
        "log_dir": None if log_dir is None else str(log_dir),
        # how it ended, in words the summary can speak of (fields added, none renamed)
        "ending": ending,
        "took_off": took_off,
        "landed": ending in ("landed", "landed_early"),
        "signals": list(signals),
        "log": None if log is None else {**log, "summary_written": False},
        "wind_estimate": wind_estimate_dict(result.wind_comp_M_mps),
    }
    if result.cycles:  # `--cycles`: each landing, its charge and retries
        summary["cycles"] = list(result.cycles)
    out: dict[str, Any] = finite_or_none(summary)
    return out


def summary_file(
    summary: Mapping[str, Any],
    result: MissionResult,
    config: MissionConfig,
    *,
    flight_log: FlightLogWriter | None,
    link: LinkStats | None = None,
) -> dict[str, Any]:
    """What summary.json holds: the `--json` object (its log marked written), the
    transitions, the setpoint gaps, the log's counts and the configuration flown."""
    out: dict[str, Any] = {**summary}
    if summary.get("log") is not None:
        out["log"] = {**summary["log"], "summary_written": True}
    out["transitions"] = result.transitions
    out["max_setpoint_gap_s"] = finite_or_none(result.max_setpoint_gap_s)
    if link is not None:
        # what reached cflib, the sender's hold keep-alives included
        out["link_max_setpoint_gap_s"] = link.max_setpoint_gap_s
        out["link_keepalives_sent"] = link.keepalives_sent
    if flight_log is not None:
        out["log_rows"] = flight_log.rows_written
        out["log_error"] = flight_log.error
    out["config"] = config_dict(config)
    return out


def flight_ending(result: MissionResult, took_off: bool) -> str:
    """How a flight ended: "not_flown" (the preflight refused), "landed" (at the target after
    the approach), "landed_early" (an aborted flight that landed under control),
    "motors_stopped" (cut in the air: a second interrupt, a tumble, a loop that gave up),
    "crashed" (the vehicle's tilt or the simulator says so)."""
    if not took_off:
        return "not_flown"
    if result.outcome is Outcome.CRASHED:
        return "crashed"
    # Every path that cuts the motors (the mission's stop, the runner's give-up) ends its
    # reason so.
    if result.reason.endswith("motors stopped"):
        return "motors_stopped"
    return "landed" if result.outcome is Outcome.LANDED else "landed_early"


def landing_dict(err: LandingError | None) -> dict[str, float] | None:
    """Where the simulated vehicle came to rest, from the landing spot (W frame)."""
    if err is None:
        return None
    return {
        "x_m": float(err.dx_m),
        "y_m": float(err.dy_m),
        "error_m": float(err.distance_m),
        "yaw_error_deg": math.degrees(float(err.yaw_rel_rad)),
    }


def wind_estimate_dict(comp_M_mps: tuple[float, float]) -> dict[str, float] | None:
    """The steady push the integral terms last held against, in the marker frame M (x out of
    the marker's face, y to its left seen from the front): the opposite of the velocity
    offset they commanded. None when they never commanded one."""
    cx, cy = comp_M_mps
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return None
    return {"vx_M_mps": -cx, "vy_M_mps": -cy, "speed_mps": math.hypot(cx, cy)}


def config_dict(config: MissionConfig) -> dict[str, Any]:
    """The mission configuration as plain tables (what `cfvision plot` reads back)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.name == "explicit":
            out[f.name] = sorted(value)
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[f.name] = dataclasses.asdict(value)
        else:
            out[f.name] = dict(value)
    return out


def finite_or_none(value: Any) -> Any:
    """`value` with every NaN and infinity, however deep in dicts and lists, as None (JSON
    has no such numbers)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite_or_none(v) for v in value]
    return value
