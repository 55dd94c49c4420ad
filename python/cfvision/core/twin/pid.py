"""Pure-Python twin of `crates/cfcore/src/pid.rs`: the same controller, step for step.

One step at time t with error e = r - y and dt = t - t_prev:
  P = kp (beta r - y)                       (beta = 0: thesis eq. 5.1's proportional on
                                             measurement)
  I = I_prev + ki e dt
  D = D_prev + dt / (tau + dt) (-kd (y - y_prev) / dt - D_prev)   (derivative on measurement)
  v = P + I + D + ff,  u = limits(rate_limit(clamp(v)))          (ff: thesis eq. 5.2)
The first step after construction or `reset` has no dt: no integration, D = 0, no rate limit.
"""

from __future__ import annotations

import math

from cfvision.core.twin import checks

ANTI_WINDUP = ("clamp", "back_calculation")


def _finite(name: str, value: object) -> float:
    return checks.finite(name, value)


def _non_negative(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name}: must be finite and >= 0, got {value}")
    return value


class Pid:
    """PID with setpoint weight, filtered derivative on measurement, anti-windup, limits."""

    def __init__(
        self,
        kp: float,
        ki: float | None = 0.0,
        kd: float | None = 0.0,
        beta: float | None = 1.0,
        derivative_tau_s: float | None = 0.0,
        output_min: float | None = -math.inf,
        output_max: float | None = math.inf,
        rate_limit: float | None = math.inf,
        anti_windup: str | None = "clamp",
        tracking_time_s: float | None = 0.0,
    ) -> None:
        # Conversions first (TypeError), then ranges (ValueError), as the Rust binding.
        anti_windup = checks.or_default("anti_windup", anti_windup, "clamp", checks.string)
        kp = checks.real("kp", kp)
        ki = checks.or_default("ki", ki, 0.0, checks.real)
        kd = checks.or_default("kd", kd, 0.0, checks.real)
        beta = checks.or_default("beta", beta, 1.0, checks.real)
        derivative_tau_s = checks.or_default("derivative_tau_s", derivative_tau_s, 0.0, checks.real)
        output_min = checks.or_default("output_min", output_min, -math.inf, checks.real)
        output_max = checks.or_default("output_max", output_max, math.inf, checks.real)
        rate_limit = checks.or_default("rate_limit", rate_limit, math.inf, checks.real)
        tracking_time_s = checks.or_default("tracking_time_s", tracking_time_s, 0.0, checks.real)
        if anti_windup not in ANTI_WINDUP:
            raise ValueError(
                f"anti_windup: expected 'clamp' or 'back_calculation', got '{anti_windup}'"
            )
        self._kp = _non_negative("kp", kp)
        self._ki = _non_negative("ki", ki)
        self._kd = _non_negative("kd", kd)
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta: must be in [0, 1], got {beta}")
        self._beta = beta
        self._tau = _non_negative("derivative_tau_s", derivative_tau_s)
        tracking = _non_negative("tracking_time_s", tracking_time_s)
        lo, hi = output_min, output_max
        for name, value in (("output_min", lo), ("output_max", hi)):
            if math.isnan(value):
                raise ValueError(f"{name}: must not be NaN")
        if lo >= hi:
            raise ValueError(
                f"output_min: must be below output_max, got output_min = {lo} >= output_max = {hi}"
            )
        self._lo, self._hi = lo, hi
        rate = rate_limit
        if math.isnan(rate) or rate <= 0.0:
            raise ValueError(f"rate_limit: must be positive (inf = none), got {rate}")
        self._rate = rate
        self._back_calculation = anti_windup == "back_calculation"
        self._tt = self._tracking_time(tracking)
        self.reset()

    def _tracking_time(self, given: float) -> float:
        if given > 0.0:
            return given
        if self._ki == 0.0:
            return math.inf  # no integrator to track
        # sqrt(Ti Td) = sqrt(kd / ki) with Ti = kp / ki and Td = kd / kp; Ti without D.
        tt = math.sqrt(self._kd / self._ki) if self._kd > 0.0 else self._kp / self._ki
        if tt > 0.0:  # inf (a vanishing ki) means no correction, as without an integrator
            return tt
        if self._back_calculation:
            raise ValueError(
                f"tracking_time_s: must be given (> 0) for back_calculation when kp = "
                f"{self._kp} and kd = {self._kd} leave Ti undefined"
            )
        return math.inf

    def reset(self) -> None:
        self._integral = 0.0
        self._d_state = 0.0
        self._prev_t: float | None = None
        self._prev_y = 0.0
        self._last_output = 0.0
        self._components = (0.0, 0.0, 0.0, 0.0)

    # --- readouts --------------------------------------------------------------------------
    @property
    def components(self) -> tuple[float, float, float, float]:
        return self._components

    @property
    def last_output(self) -> float:
        return self._last_output

    @property
    def integral(self) -> float:
        return self._integral

    @property
    def tracking_time_s(self) -> float:
        return self._tt

    # --- steps -----------------------------------------------------------------------------
    def _dt(self, t: float) -> float | None:
        if not math.isfinite(t):
            raise ValueError(f"t_s: must be finite, got {t}")
        if self._prev_t is None:
            return None
        dt = t - self._prev_t
        if not dt > 0.0:
            raise ValueError(f"t_s: must increase, got {t} after {self._prev_t}")
        return dt

    def _derivative(self, y: float, dt: float | None) -> float:
        if dt is None:
            return 0.0
        raw = -self._kd * (y - self._prev_y) / dt
        if self._tau > 0.0:
            return self._d_state + dt / (self._tau + dt) * (raw - self._d_state)
        return raw

    def _limit(self, v: float, dt: float | None) -> float:
        u = min(max(v, self._lo), self._hi)
        if dt is not None:
            step = self._rate * dt
            u = min(max(u, self._last_output - step), self._last_output + step)
        return min(max(u, self._lo), self._hi)

    def step(
        self,
        setpoint: float,
        measurement: float,
        t_s: float,
        feedforward: float | None = 0.0,
        *,
        integrate: bool | None = True,
    ) -> float:
        # Conversions first (TypeError), then the core's checks, as the Rust binding.
        r = checks.real("setpoint", setpoint)
        y = checks.real("measurement", measurement)
        t = checks.real("t_s", t_s)
        ff = checks.or_default("feedforward", feedforward, 0.0, checks.real)
        integrating = checks.or_default("integrate", integrate, True, checks.boolean)
        r = _finite("setpoint", r)
        y = _finite("measurement", y)
        ff = _finite("feedforward", ff)
        dt = self._dt(t)
        error = r - y
        p = self._kp * (self._beta * r - y)
        d = self._derivative(y, dt)
        i_candidate = (
            self._integral + self._ki * error * dt
            if dt is not None and integrating
            else self._integral
        )
        v = p + i_candidate + d + ff
        u = self._limit(v, dt)
        i_used = i_candidate
        integral = self._integral
        if dt is not None and integrating:
            if not self._back_calculation:
                push = self._ki * error
                if (v > u and push > 0.0) or (v < u and push < 0.0):
                    # Drop this step's integration: it would only wind up further.
                    i_used = self._integral
                    u = self._limit(p + i_used + d + ff, dt)
                integral = i_used
            else:
                # The correction never exceeds the saturation excess (dt > Tt is stable).
                gain = min(dt / self._tt, 1.0) if self._ki > 0.0 else 0.0
                integral = i_candidate + (u - v) * gain
        # Finite inputs can still overflow (huge gains or values, a tiny dt): refuse the
        # step, unchanged, rather than carry inf or NaN into the next one.
        checks.finite_result(
            "measurement",
            "output (from setpoint, measurement, t_s and the gains)",
            [p, i_used, d, v, u, integral],
        )
        self._integral = integral
        self._d_state = d
        self._prev_t = t
        self._prev_y = y
        self._last_output = u
        self._components = (p, i_used, d, ff)
        return u

    def hold(self, measurement: float, t_s: float) -> None:
        y = checks.real("measurement", measurement)
        t = checks.real("t_s", t_s)
        y = _finite("measurement", y)
        dt = self._dt(t)
        d = self._derivative(y, dt)
        checks.finite_result("measurement", "derivative", [d])
        self._d_state = d
        self._prev_t = t
        self._prev_y = y
        self._last_output = 0.0
        self._components = (0.0, 0.0, 0.0, 0.0)
