"""The Qi charging pad: the charger's constant-current then constant-voltage charge, its
termination and recharge, pm.state as the firmware reports it, and when the pad powers the
deck (on the ground within the tolerance, motors off)."""

from __future__ import annotations

import math

import pytest

from cfvision.sim.firmware.firmware import (
    PM_BATTERY,
    PM_CHARGED,
    PM_CHARGING,
    PM_LOW_POWER,
    PowerMonitor,
)
from cfvision.sim.physics.battery import Battery, BatteryConfig, resting_voltage
from cfvision.sim.physics.charger import ChargePhase, Charger, ChargerConfig
from cfvision.sim.world.scenario import Scenario
from cfvision.sim.world.world import World


def charging_battery(initial_charge: float, **charger: float) -> Battery:
    battery = Battery(BatteryConfig(initial_charge=initial_charge))
    battery.charger = Charger(ChargerConfig(enabled=True, **charger))  # type: ignore[arg-type]
    battery.input_powered = True
    return battery


def test_constant_current_below_the_regulation_voltage() -> None:
    battery = charging_battery(0.5)
    charge0 = battery.charge
    battery.step(60.0, 5.0)  # the load runs from the input: only the charge current counts
    assert battery.charger is not None
    assert battery.charger.phase is ChargePhase.CONSTANT_CURRENT
    assert battery.current_a == pytest.approx(-0.5)
    # 0.5 A for a minute into 250 mAh: 30 C of 900 C
    assert battery.charge - charge0 == pytest.approx(30.0 / 900.0)
    # the terminals read above the resting voltage by the current through the cell
    assert battery.voltage_v == pytest.approx(resting_voltage(battery.charge - 30 / 900) + 0.1)


def test_constant_voltage_tapers_then_terminates_and_recharges() -> None:
    battery = charging_battery(0.85)
    charger = battery.charger
    assert charger is not None
    phases: list[ChargePhase] = []
    currents: list[float] = []
    t = 0.0
    while charger.phase is not ChargePhase.DONE and t < 3600.0:
        battery.step(1.0, 0.0)
        t += 1.0
        if not phases or phases[-1] is not charger.phase:
            phases.append(charger.phase)
        currents.append(-battery.current_a)
    assert phases == [ChargePhase.CONSTANT_CURRENT, ChargePhase.CONSTANT_VOLTAGE, ChargePhase.DONE]
    cv = [i for i in currents if 0.0 < i < 0.5]
    assert cv == sorted(cv, reverse=True)  # the current only tapers in the CV phase
    assert min(cv) == pytest.approx(0.05, abs=0.005)  # ended at a tenth of the current
    assert 0.98 < battery.charge <= 1.0
    # CC from 85 % to about 90 % at 2C takes about a minute and a half; the taper longer
    assert 300.0 < t < 900.0
    assert battery.current_a == 0.0
    # a full cell that sags by the recharge threshold is charged again
    battery.input_powered = False
    battery.step(1.0, 0.0)
    assert charger.phase is ChargePhase.OFF
    battery.charge = 0.8  # resting 4.04 V, below 4.2 - 0.1
    battery.input_powered = True
    battery.step(1.0, 0.0)
    assert charger.phase is ChargePhase.CONSTANT_CURRENT


def test_a_flat_cell_is_precharged_at_a_tenth_of_the_current() -> None:
    battery = charging_battery(0.0)
    battery.charge = -0.01  # run below empty: the cell under 3.0 V
    battery.step(1.0, 0.0)
    assert battery.charger is not None
    assert battery.charger.phase is ChargePhase.PRECHARGE
    assert battery.current_a == pytest.approx(-0.05)


def test_unpowered_the_battery_discharges_as_before() -> None:
    plain, with_charger = Battery(), Battery()
    with_charger.charger = Charger(ChargerConfig(enabled=True))
    for b in (plain, with_charger):
        b.step(10.0, 8.0)
    assert with_charger.charge == plain.charge
    assert with_charger.voltage_v == plain.voltage_v


def test_pm_state_follows_the_firmware() -> None:
    """pmUpdateState (pm_stm32f4.c): powered and charging -> charging, powered and done ->
    charged, never low power while powered; otherwise battery or low power after 5 s."""
    pm = PowerMonitor()
    pm.update(0.0, 3.9, 3.2, 3.0, input_powered=True, charging=True)
    assert pm.state == PM_CHARGING
    pm.update(1.0, 4.2, 3.2, 3.0, input_powered=True, charging=False)
    assert pm.state == PM_CHARGED
    pm.update(2.0, 3.1, 3.2, 3.0, input_powered=True, charging=True)
    pm.update(9.0, 3.1, 3.2, 3.0, input_powered=True, charging=True)
    assert pm.state == PM_CHARGING  # low for 7 s, but on the charger
    pm.update(10.0, 3.1, 3.2, 3.0)
    assert pm.state == PM_LOW_POWER
    pm.update(11.0, 3.9, 3.2, 3.0)
    assert pm.state == PM_BATTERY


def pad_world(x_m: float, y_m: float, **charger: object) -> World:
    table = "\n".join(f"{k} = {str(v).lower()}" for k, v in charger.items())
    text = (
        f"[start]\nx_m = {x_m}\ny_m = {y_m}\nyaw_deg = 180.0\n"
        f"[battery]\ninitial_charge = 0.5\n[charger]\nenabled = true\n{table}\n"
    )
    return World(Scenario.from_text(text))


def test_resting_on_the_pad_charges_and_reports_charging() -> None:
    world = pad_world(0.16, 0.01)  # 1.4 cm from the pad centre at (0.15, 0)
    v0 = world.telemetry()["pm.vbat"]
    world.run_for(2.0)
    tel = world.telemetry()
    assert tel["pm.state"] == PM_CHARGING
    assert tel["pm.chargeCurrent"] == pytest.approx(0.5)
    assert tel["pm.vbat"] > v0 + 0.05
    charge = world.battery.charge
    world.run_for(10.0)
    assert world.battery.charge - charge == pytest.approx(5.0 / 900.0, rel=0.01)


@pytest.mark.parametrize(
    ("x_m", "y_m", "extra"),
    [
        (0.15, 0.05, {}),  # 5 cm beside the pad
        (0.15, 0.0, {"offset_x_m": 0.1}),  # the pad 10 cm further out
        (0.15, 0.02, {"tolerance_m": 0.01}),  # a tight tolerance
    ],
)
def test_off_the_pad_nothing_charges(x_m: float, y_m: float, extra: dict[str, float]) -> None:
    world = pad_world(x_m, y_m, **extra)
    world.run_for(2.0)
    tel = world.telemetry()
    assert tel["pm.state"] == PM_BATTERY
    assert tel["pm.chargeCurrent"] == 0.0
    assert world.battery.charge < 0.5
    assert world.pad_distance_m() > world.charger.config.tolerance_m  # type: ignore[union-attr]


def test_no_pad_by_default() -> None:
    world = World(Scenario())
    assert world.charger is None
    world.run_for(1.0)
    assert world.telemetry()["pm.state"] == PM_BATTERY


def test_bad_charger_keys_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"scenario\.charger\.tolerance_m"):
        Scenario.from_text("[charger]\ntolerance_m = 0.0\n")
    with pytest.raises(ValueError, match=r"scenario\.charger\.current"):
        Scenario.from_text("[charger]\ncurrent = 1.0\n")
    with pytest.raises(ValueError, match=r"scenario\.charger\.enabled"):
        Scenario.from_text("[charger]\nenabled = 1\n")
    s = Scenario.from_text("[charger]\nenabled = true\noffset_y_m = 0.02\n")
    assert s.charger.pad_xy_m() == pytest.approx((0.15, 0.02))
    assert math.isclose(s.charger.tolerance_m, 0.03)
