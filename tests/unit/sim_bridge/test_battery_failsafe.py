"""PX4 SITL's simulated pack on ``serve`` (sim_bridge/vehicle/battery.py SitlBattery) and PX4's battery warnings and
COM_LOW_BAT_ACT failsafe (sim_bridge/vehicle/autopilot/battery_checks.py), in lockstep. The differential scenario
``battery_critical_return`` flies the same against PX4 v1.17 SITL."""
from __future__ import annotations

import pytest

from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import EmulatedAutopilot
from sim_bridge.vehicle.autopilot.battery_checks import (
    CRITICAL, EMERGENCY, LOW, NONE, low_battery_action, warning_level,
)
from sim_bridge.vehicle.battery import SitlBattery
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.plant.dynamics import Plant

TICK_S = 0.01


def test_sitl_pack_drains_linearly_while_armed_floors_and_is_full_again_when_disarmed():
    params = ParamStore({})                          # PX4's SIM_BAT_DRAIN 60 s, SIM_BAT_MIN_PCT 50 %
    b = SitlBattery()
    for _ in range(1500):                            # 15 s armed
        b.update(TICK_S, True, params)
    assert b.remaining == pytest.approx(0.75, abs=1e-6)
    assert b.voltage_v == pytest.approx(4 * (3.6 + 0.45 * 0.75), rel=1e-4)     # BAT1_N_CELLS 4, V_EMPTY..V_CHARGED
    assert b.current_a == -1.0                      # no current sensor, as PX4 SITL
    for _ in range(3000):
        b.update(TICK_S, True, params)
    assert b.remaining == pytest.approx(0.5)        # floored at SIM_BAT_MIN_PCT
    b.update(TICK_S, False, params)
    assert b.remaining == 1.0


@pytest.mark.parametrize("remaining, level", [(0.5, NONE), (0.149, LOW), (0.069, CRITICAL), (0.049, EMERGENCY),
                                              (-1.0, NONE)])
def test_warning_levels_are_pxs_thresholds(remaining, level):
    assert warning_level(remaining, ParamStore({})) == level


@pytest.mark.parametrize("act, critical, emergency", [(0, None, None), (1, "RTL", "RTL"), (2, "LAND", "LAND"),
                                                      (3, "RTL", "LAND")])
def test_com_low_bat_act(act, critical, emergency):
    assert low_battery_action(act, LOW) is None
    assert low_battery_action(act, CRITICAL) == critical
    assert low_battery_action(act, EMERGENCY) == emergency


def _hover(params):
    vehicle = VehicleParams.from_toml()
    ap = EmulatedAutopilot(vehicle, ParamStore(params), rate_hz=1.0 / TICK_S)
    plant = Plant(vehicle)
    ap.reset(0.0, plant.state)
    return ap, plant


def _fly(ap, plant, t0, seconds, remaining):
    texts = []
    for k in range(int(round(seconds / TICK_S))):
        ap.battery_remaining = remaining(t0 + k * TICK_S)
        rpm, events = ap.update(t0 + k * TICK_S, plant.state)
        plant.step(TICK_S, rpm)
        texts += [e.text for e in events]
    return texts


def test_critical_battery_warns_holds_then_returns_and_emergency_lands():
    ap, plant = _hover({})
    drain = lambda t: 0.2 - 0.01 * t                 # noqa: E731  (LOW at 5 s, CRITICAL at 13 s, EMERGENCY 15 s)
    texts = _fly(ap, plant, 0.0, 12.0, drain)
    assert "Low battery" in texts and ap.mode == "HOLD" and "Failsafe" not in " ".join(texts)
    texts = _fly(ap, plant, 12.0, 1.2, drain)
    assert "Critical battery" in texts and "Failsafe activated: entering Hold for 5 seconds" in texts
    texts = _fly(ap, plant, 13.2, 1.5, drain)
    assert ap.mode == "HOLD"
    texts = _fly(ap, plant, 14.7, 0.6, drain)        # EMERGENCY before the Return was due: Land (more severe)
    assert "Emergency battery" in texts
    texts = _fly(ap, plant, 15.3, 5.0, drain)
    assert ap.mode == "LAND" and "Failsafe activated" in texts


def test_a_level_no_worse_than_at_arming_only_warns():
    ap, plant = _hover({})
    ap.armed = False
    _fly(ap, plant, 0.0, 0.1, lambda t: 0.06)        # CRITICAL already on the ground
    ap.arm(True, False, 0.1, plant.state)
    texts = _fly(ap, plant, 0.1, 8.0, lambda t: 0.06)
    assert "Failsafe" not in " ".join(texts)
    assert ap.armed
