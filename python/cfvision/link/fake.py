"""A scripted in-memory Link for tests: records every command, reports what a test sets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cfvision.link.base import (
    Clock,
    LinkError,
    LinkHealth,
    Preflight,
    Telemetry,
    hover_setpoint,
)


@dataclass
class FakeLink:
    """Commands are appended to `calls` as (time, name, args). Telemetry follows the commanded
    height (take-off, hover z, land) so height-based checks see a plausible vehicle."""

    clock: Clock
    uri: str = "fake://"
    battery_v: float = 4.0
    flow_deck: bool = True
    fail_connect: bool = False
    lost_reason: str = ""
    telemetry_silent: bool = False
    calls: list[tuple[float, str, tuple[float, ...]]] = field(default_factory=list)
    _z_m: float = 0.0
    _connected: bool = False

    def connect(self, timeout_s: float) -> None:
        if self.fail_connect:
            raise LinkError(f"connect to {self.uri}: no answer within {timeout_s:g} s")
        self._connected = True

    def preflight(self, timeout_s: float) -> Preflight:
        return Preflight(self.battery_v, self.flow_deck, self.health().ok)

    def telemetry(self) -> Telemetry | None:
        if not self._connected:
            return None
        t = self.clock.now_s() - (10.0 if self.telemetry_silent else 0.0)
        return Telemetry(
            t_s=t,
            battery_v=self.battery_v,
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=0.0,
            x_m=0.0,
            y_m=0.0,
            z_m=self._z_m,
        )

    def health(self) -> LinkHealth:
        if self.lost_reason:
            return LinkHealth(False, self.lost_reason, math.inf)
        if self.telemetry_silent:
            return LinkHealth(False, "link silent: no telemetry for 10.00 s", 10.0)
        return LinkHealth(True, "", 0.0)

    def _record(self, name: str, *args: float) -> None:
        self.calls.append((self.clock.now_s(), name, tuple(float(a) for a in args)))

    def take_off(self, height_m: float, duration_s: float, reset_estimate: bool = True) -> None:
        self._record("take_off", height_m, duration_s)
        self._z_m = height_m

    def send_hover(
        self, vx_body_mps: float, vy_body_mps: float, yaw_rate_rad_s: float, z_m: float
    ) -> None:
        values = hover_setpoint(vx_body_mps, vy_body_mps, yaw_rate_rad_s, z_m)
        self._record("hover", *values)
        self._z_m = z_m

    def land(self, duration_s: float) -> None:
        self._record("land", duration_s)
        self._z_m = 0.0

    def stop_motors(self) -> None:
        self._record("stop")
        self._z_m = 0.0

    def close(self) -> None:
        self._connected = False

    def names(self) -> list[str]:
        return [c[1] for c in self.calls]
