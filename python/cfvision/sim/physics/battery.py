"""The 250 mAh LiPo of a Crazyflie 2.x: state of charge, resting voltage, sag under load.

The load is electrical power (motors, electronics, camera): the current is whatever draws that
power from the sagging terminal voltage, so it rises as the battery empties, as the thesis saw
the PWM duty cycle rise (section 5.5).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from cfvision.config_fields import check_fields, ranged
from cfvision.sim.physics.charger import Charger

# Resting voltage against state of charge: the firmware's LiPo charge curve (pm_stm32f4.c,
# 0 % .. 90 % in steps of 10 %) and a full cell at 4.2 V.
FIRMWARE_CHARGE_CURVE_V = (3.00, 3.78, 3.83, 3.87, 3.89, 3.92, 3.96, 4.00, 4.04, 4.10)
_SOC_POINTS = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
_OCV_POINTS_V = np.array([*FIRMWARE_CHARGE_CURVE_V, 4.20])
# Below empty the cell collapses quickly; the curve is extended down to this at -5 %.
_DEAD_V = 2.5
_DEAD_SOC = -0.05


@dataclass(frozen=True)
class BatteryConfig:
    capacity_mah: float = ranged(250.0, 0.0, 1e5, "the stock LiPo", lo_open=True)
    internal_resistance_ohm: float = ranged(0.2, 0.0, 10.0, "sag under load: about 0.5 V in hover")
    initial_charge: float = ranged(1.0, 0.0, 1.0, "state of charge at start")

    def __post_init__(self) -> None:
        check_fields(self, "battery.")


_SOC_LIST = _SOC_POINTS.tolist()
_OCV_LIST = _OCV_POINTS_V.tolist()


def resting_voltage(charge: float) -> float:
    """Open-circuit voltage at state of charge `charge` (0..1)."""
    if charge < 0.0:
        frac = min(charge / _DEAD_SOC, 1.0)
        return float(_OCV_POINTS_V[0] + frac * (_DEAD_V - _OCV_POINTS_V[0]))
    return _interp(charge)


def _interp(x: float) -> float:
    """`np.interp(x, _SOC_POINTS, _OCV_POINTS_V)` for one x >= 0, the same arithmetic to the
    bit (numpy's compiled_base.c: the slope of the interval times the offset into it, a knot's
    own value at a knot), without the array call the battery paid every physics step."""
    xp, fp = _SOC_LIST, _OCV_LIST
    if not x < xp[-1]:
        return fp[-1] if x == xp[-1] or x > xp[-1] else float(np.interp(x, xp, fp))
    j = bisect.bisect_right(xp, x) - 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


class Battery:
    def __init__(self, config: BatteryConfig | None = None) -> None:
        self.config = config if config is not None else BatteryConfig()
        self.charge = self.config.initial_charge
        self.current_a = 0.0
        self.voltage_v = resting_voltage(self.charge)
        # An extra drop at the terminals (the battery_sag fault: a weak cell or bad contact).
        self.extra_sag_v = 0.0
        # The charger IC (a scenario with a charging pad) and whether its input is powered
        # this step (the world sets it: resting on the pad, motors off).
        self.charger: Charger | None = None
        self.input_powered = False

    @property
    def capacity_c(self) -> float:
        return self.config.capacity_mah * 3.6

    def step(self, dt_s: float, power_w: float) -> None:
        """Draws `power_w` for `dt_s`: updates current, terminal voltage and charge. On a
        powered charger the load runs from the input and the charge current flows in instead
        (the current is then negative and the terminal voltage above the resting one)."""
        ocv = resting_voltage(self.charge)
        r = self.config.internal_resistance_ohm
        if self.charger is not None:
            charging_a = self.charger.current_a(self.input_powered, ocv, r)
            if self.charger.powered:
                self.current_a = -charging_a
                self.voltage_v = ocv + charging_a * r - self.extra_sag_v
                self.charge = min(1.0, self.charge + charging_a * dt_s / self.capacity_c)
                return
        p = max(power_w, 0.0)
        if r <= 0.0:
            current = p / ocv
        else:
            # V = ocv - I r and P = V I: the smaller root is the stable operating point. Past
            # the maximum power the cell can give (ocv^2 / 4r) the voltage collapses to ocv/2.
            disc = ocv * ocv - 4.0 * r * p
            current = (ocv - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else ocv / (2.0 * r)
        self.current_a = current
        self.voltage_v = ocv - current * r - self.extra_sag_v
        self.charge -= current * dt_s / self.capacity_c
