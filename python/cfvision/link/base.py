"""The Link interface: everything the mission asks of the vehicle.

The mission never imports cflib: it takes off, lands, streams hover setpoints and reads the
latest telemetry (with its age) and the link's health through this Protocol. `CflibLink`
implements it over radio/usb/udp; a lockstep simulator can implement it without sockets.
Units are SI at this interface (metres, m/s, radians, rad/s). The firmware's commander takes
the hover yaw rate in deg/s and logs attitude in degrees: the links convert there and only
there (`hover_setpoint` on the way out, `cflib_link.telemetry_from_log` on the way in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class LinkError(RuntimeError):
    """The link could not be opened or a request to the vehicle failed."""


class Clock(Protocol):
    """Monotonic time in seconds; real time for a real flight, simulated time in lockstep."""

    def now_s(self) -> float: ...


def hover_setpoint(
    vx_body_mps: float, vy_body_mps: float, yaw_rate_rad_s: float, z_m: float
) -> tuple[float, float, float, float]:
    """The arguments of cflib's `Commander.send_hover_setpoint` (vx, vy, yaw rate in deg/s,
    height) as floats; ValueError if one is not finite (every Link refuses those before
    anything reaches the vehicle)."""
    values = (vx_body_mps, vy_body_mps, yaw_rate_rad_s, z_m)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"send_hover: non-finite setpoint {values}")
    return (float(vx_body_mps), float(vy_body_mps), math.degrees(yaw_rate_rad_s), float(z_m))


@dataclass(frozen=True)
class Telemetry:
    """The latest log data from the vehicle. `t_s` is when it arrived, on the link's clock."""

    t_s: float
    battery_v: float = math.nan
    roll_rad: float = math.nan
    pitch_rad: float = math.nan  # positive nose-up, as the firmware's stabilizer.pitch
    yaw_rad: float = math.nan
    x_m: float = math.nan  # on-board estimate (flow deck odometry), take-off point frame
    y_m: float = math.nan
    z_m: float = math.nan
    vx_mps: float = math.nan
    vy_mps: float = math.nan
    vz_mps: float = math.nan
    # The power monitor: pm.state (PMStates: 0 battery, 1 charging, 2 charged, 3 low power,
    # 4 shut down), pm.batteryLevel (percent, in tens) and pm.chargeCurrent (A).
    pm_state: float = math.nan
    battery_level_percent: float = math.nan
    charge_current_a: float = math.nan

    def age_s(self, now_s: float) -> float:
        return now_s - self.t_s


@dataclass(frozen=True)
class Preflight:
    """What preflight read from the vehicle."""

    battery_v: float
    flow_deck: bool
    link_alive: bool


@dataclass(frozen=True)
class LinkHealth:
    """`ok` False once the link is lost; `reason` says how (cflib's connection_lost, or log
    data older than the stale timeout: a silent link, which the UDP driver never reports)."""

    ok: bool
    reason: str = ""
    telemetry_age_s: float = math.inf


@runtime_checkable
class Link(Protocol):
    uri: str

    def connect(self, timeout_s: float) -> None:
        """Opens the link and starts telemetry; raises LinkError on failure or timeout."""

    def preflight(self, timeout_s: float) -> Preflight:
        """Battery, flow deck and link alive, read once before take-off."""

    def telemetry(self) -> Telemetry | None:
        """The latest telemetry (None before the first log packet). Never blocks."""

    def health(self) -> LinkHealth:
        """Never blocks."""

    def take_off(self, height_m: float, duration_s: float, reset_estimate: bool = True) -> None:
        """High-level commander take-off to an absolute height; with `reset_estimate` from a
        fresh on-board estimate (the take-off point the origin of the odometry)."""

    def send_hover(
        self, vx_body_mps: float, vy_body_mps: float, yaw_rate_rad_s: float, z_m: float
    ) -> None:
        """A hover setpoint: body-frame velocity, yaw rate (positive: counter-clockwise seen
        from above), absolute height. Never blocks."""

    def land(self, duration_s: float) -> None:
        """Hands control back to the high-level commander and lands to the floor."""

    def stop_motors(self) -> None:
        """Motors off now (emergency stop)."""

    def close(self) -> None:
        """Closes the link; safe to call twice."""
