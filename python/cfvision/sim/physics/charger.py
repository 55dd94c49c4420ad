"""The Qi charging pad and the Crazyflie 2.x charger behind the Qi deck (a scenario's
`[charger]` table, off by default).

The Qi deck's receiver feeds the same input as USB, so the battery is charged by the
Crazyflie's own Li-ion charger IC (a TI BQ24075 on the 2.x): constant current up to the
regulation voltage, then constant voltage while the current tapers, done when it falls to the
termination current (10 % of the charge current). A full cell that sags below the regulation
voltage by the recharge threshold is charged again. The STM32 firmware asks for 500 mA
(`pmSetChargeState(charge500mA)` in crazyflie-firmware src/hal/src/pm_stm32f4.c). The charger's
power path feeds the electronics from the input, so the battery sees the charge current only.

The pad powers the deck only while the vehicle rests on it with the motors off, its centre
within `tolerance_m` of the pad's (the coils must overlap).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from cfvision.config_fields import check_fields, documented, ranged

# The landing spot the pad is placed relative to: the thesis stand-off in front of the marker.
THESIS_LANDING_SPOT_M = 0.15
# Below this open-circuit voltage the charger pre-charges at a tenth of the charge current
# (the BQ24075's pre-charge threshold and current).
PRECHARGE_BELOW_V = 3.0
PRECHARGE_FRACTION = 0.1


@dataclass(frozen=True)
class ChargerConfig:
    enabled: bool = documented(False, "a Qi charging pad under the landing spot")
    spot_m: float = ranged(
        THESIS_LANDING_SPOT_M,
        0.0,
        5.0,
        "the landing spot: this far in front of the marker face, on its axis (the mission's"
        " approach.standoff_m)",
    )
    offset_x_m: float = ranged(
        0.0, -1.0, 1.0, "pad centre from the landing spot along W's x (away from the marker)"
    )
    offset_y_m: float = ranged(0.0, -1.0, 1.0, "pad centre from the landing spot along W's y")
    tolerance_m: float = ranged(
        0.03,
        0.0,
        0.5,
        "the vehicle charges while its centre rests within this of the pad centre",
        lo_open=True,
    )
    current_a: float = ranged(
        0.5, 0.0, 2.0, "constant-current phase (the firmware's charge500mA)", lo_open=True
    )
    voltage_v: float = ranged(4.2, 3.5, 4.35, "constant-voltage phase: the regulation voltage")
    termination_fraction: float = ranged(
        0.1, 0.01, 0.5, "charging ends when the current tapers to this share of current_a"
    )
    recharge_drop_v: float = ranged(
        0.1, 0.01, 0.5, "a full cell is charged again once this far below voltage_v"
    )

    def __post_init__(self) -> None:
        check_fields(self, "charger.")

    def pad_xy_m(self, marker_yaw_rad: float = 0.0) -> tuple[float, float]:
        """The pad centre in W: the landing spot on the marker's axis plus the offset."""
        return (
            self.spot_m * math.cos(marker_yaw_rad) + self.offset_x_m,
            self.spot_m * math.sin(marker_yaw_rad) + self.offset_y_m,
        )


class ChargePhase(enum.Enum):
    OFF = "off"  # no input power (not on the pad)
    PRECHARGE = "precharge"
    CONSTANT_CURRENT = "constant_current"
    CONSTANT_VOLTAGE = "constant_voltage"
    DONE = "done"  # terminated: powered, not charging (the firmware's `charged`)


class Charger:
    """The charger IC's state: `current_a(powered, ocv_v, r_ohm)` is the current into the
    battery this step."""

    def __init__(self, config: ChargerConfig) -> None:
        self.config = config
        self.phase = ChargePhase.OFF
        self.current_now_a = 0.0

    @property
    def powered(self) -> bool:
        return self.phase is not ChargePhase.OFF

    @property
    def charging(self) -> bool:
        return self.phase not in (ChargePhase.OFF, ChargePhase.DONE)

    def current_a(self, powered: bool, ocv_v: float, r_ohm: float) -> float:
        c = self.config
        if not powered:
            self.phase = ChargePhase.OFF
            self.current_now_a = 0.0
            return 0.0
        if self.phase is ChargePhase.DONE:
            if ocv_v > c.voltage_v - c.recharge_drop_v:
                self.current_now_a = 0.0
                return 0.0
            self.phase = ChargePhase.CONSTANT_CURRENT  # sagged: a new charge cycle
        if ocv_v < PRECHARGE_BELOW_V:
            self.phase = ChargePhase.PRECHARGE
            current = PRECHARGE_FRACTION * c.current_a
        elif r_ohm <= 0.0 or ocv_v + c.current_a * r_ohm < c.voltage_v:
            self.phase = ChargePhase.CONSTANT_CURRENT
            current = c.current_a
        else:
            # the terminals held at the regulation voltage: the current tapers as the cell fills
            self.phase = ChargePhase.CONSTANT_VOLTAGE
            current = max(0.0, min(c.current_a, (c.voltage_v - ocv_v) / r_ohm))
        if self.phase is ChargePhase.CONSTANT_VOLTAGE and current <= (
            c.termination_fraction * c.current_a
        ):
            self.phase = ChargePhase.DONE
            current = 0.0
        if r_ohm <= 0.0 and ocv_v >= c.voltage_v:
            self.phase = ChargePhase.DONE
            current = 0.0
        self.current_now_a = current
        return current
