"""The ground-station link as PX4 v1.17 supervises it (sim_bridge/vehicle/autopilot/datalink.py) and PX4's RTL return
altitude (sim_bridge/vehicle/autopilot/modes.py), in lockstep, no sockets.

The behaviour was measured on the PX4 SITL binary (tests/support/differential: gcs_loss_land, gcs_loss_return,
gcs_loss_ignored, arm_without_gcs): loss declared COM_DL_LOSS_T after the 2.5 s heartbeat timeout,
Return/Land after COM_FAIL_ACT_T of Hold, arming TEMPORARILY_REJECTED without a ground station when
NAV_DLL_ACT > 0, and an RTL from a hover over home that lands without climbing.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import EmulatedAutopilot
from sim_bridge.vehicle.autopilot.datalink import HEARTBEAT_TIMEOUT_S, GcsLink, failsafe_for
from sim_bridge.vehicle.autopilot.modes import rtl_return_altitude_m
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.plant.dynamics import Plant

TICK_S = 0.01
ACCEPTED, TEMPORARILY_REJECTED = 0, 1


def test_gcs_lost_only_after_timeout_plus_com_dl_loss_t_and_regained_at_the_next_heartbeat():
    link = GcsLink()
    assert link.lost and link.update(100.0, 10.0) is None          # no station yet: lost, nothing said
    assert link.heartbeat(1.0) is None and not link.lost           # the first heartbeat is no "regain"
    edge = 1.0 + HEARTBEAT_TIMEOUT_S + 10.0
    assert link.update(edge - 1e-6, 10.0) is None and not link.lost
    assert link.update(edge + 1e-3, 10.0) == "Connection to ground station lost" and link.lost
    assert link.update(edge + 5.0, 10.0) is None                   # said once
    assert link.heartbeat(edge + 6.0) == "GCS connection regained" and not link.lost


@pytest.mark.parametrize("value, action, delay_s", [
    (0, None, None), (1, "HOLD", 0.0), (2, "RTL", 5.0), (3, "LAND", 5.0), (4, "RTL", 5.0),
    (5, "TERMINATE", 0.0), (6, "DISARM", 0.0)])
def test_nav_dll_act_values_and_which_ones_hold_first(value, action, delay_s):
    fs = failsafe_for(value, 20.0, 5.0)
    if action is None:
        assert fs is None
    else:
        assert fs.action == action and fs.due_s == pytest.approx(20.0 + delay_s)
    if action in ("RTL", "LAND"):
        assert failsafe_for(value, 20.0, 0.0).due_s == 20.0     # COM_FAIL_ACT_T 0: no hold first


class _Flight:
    """The emulated autopilot flying the plant, hovering at 10 m to start with."""

    def __init__(self, params):
        vehicle = VehicleParams.from_toml()
        self.ap = EmulatedAutopilot(vehicle, ParamStore(params), rate_hz=1.0 / TICK_S)
        self.plant = Plant(vehicle)
        self.ap.reset(0.0, self.plant.state)
        assert self.ap.armed and not self.ap.landed

    @property
    def state(self):
        return self.plant.state


def _hovering(params):
    f = _Flight(params)
    return f.ap, f


def _run(ap, flight, t0, t1, heartbeat_until=None):
    texts = []
    for k in range(int(round((t1 - t0) / TICK_S))):
        t = t0 + k * TICK_S
        if heartbeat_until is not None and t <= heartbeat_until and abs(t - round(t)) < TICK_S / 2:
            ap.gcs_heartbeat(t)
        rpm, events = ap.update(t, flight.state)
        flight.plant.step(TICK_S, rpm)
        texts += [e.text for e in events]
    return texts


@pytest.mark.parametrize("nav_dll_act, final_mode", [(1, "HOLD"), (2, "RTL"), (3, "LAND")])
def test_gcs_loss_failsafe_holds_then_acts_and_stays_after_the_station_returns(nav_dll_act, final_mode):
    ap, state = _hovering({"NAV_DLL_ACT": nav_dll_act})
    ap.request_mode("POSCTL", 0.0, state.state)
    texts = _run(ap, state, 0.0, 2.05, heartbeat_until=2.0)        # last heartbeat at 2 s
    lost_at = 2.0 + HEARTBEAT_TIMEOUT_S + 10.0
    texts += _run(ap, state, 2.05, lost_at - 0.05)
    assert ap.mode == "POSCTL" and "Connection to ground station lost" not in texts
    texts += _run(ap, state, lost_at - 0.05, lost_at + 0.05)
    assert "Connection to ground station lost" in texts and "Preflight Fail: No connection to the GCS" in texts
    assert ap.mode == "HOLD"                                        # Hold at once (the action, or its delay)
    if nav_dll_act != 1:
        assert "Failsafe activated: entering Hold for 5 seconds" in texts
        texts += _run(ap, state, lost_at + 0.05, lost_at + 4.9)
        assert ap.mode == "HOLD"
        ap.gcs_heartbeat(lost_at + 4.9)                             # back before the action: it runs anyway
        texts += _run(ap, state, lost_at + 4.9, lost_at + 5.2)
    assert ap.mode == final_mode and "Failsafe activated" in texts
    texts += _run(ap, state, lost_at + 5.2, lost_at + 6.0, heartbeat_until=lost_at + 6.0)
    assert ap.mode == final_mode                                    # latched until the user changes mode


def test_no_failsafe_with_nav_dll_act_0_and_none_while_landing():
    ap, state = _hovering({"NAV_DLL_ACT": 0})
    ap.request_mode("POSCTL", 0.0, state.state)
    texts = _run(ap, state, 0.0, 1.0, heartbeat_until=1.0) + _run(ap, state, 1.0, 20.0)
    assert "Connection to ground station lost" in texts and ap.mode == "POSCTL"
    assert "Failsafe activated" not in " ".join(texts)
    ap, state = _hovering({"NAV_DLL_ACT": 2})
    ap.request_mode("LAND", 0.0, state.state)                       # the user's Land is left alone
    texts = _run(ap, state, 0.0, 1.0, heartbeat_until=1.0) + _run(ap, state, 1.0, 14.0)
    assert "Connection to ground station lost" in texts and ap.mode == "LAND"
    assert "Failsafe activated" not in " ".join(texts)


def test_arming_needs_a_ground_station_when_nav_dll_act_is_set():
    vehicle = VehicleParams.from_toml()
    state = Plant(vehicle).state
    for nav_dll_act, without, with_gcs in ((0, ACCEPTED, ACCEPTED), (2, TEMPORARILY_REJECTED, ACCEPTED)):
        ap = EmulatedAutopilot(vehicle, ParamStore({"NAV_DLL_ACT": nav_dll_act}), rate_hz=100.0)
        ap.reset(0.0, state)
        ap.armed = False
        result, text = ap.arm(True, False, 1.0, state)
        assert result == without, text
        ap.armed = False
        ap.gcs_heartbeat(1.5)
        assert ap.arm(True, False, 2.0, state)[0] == with_gcs


@pytest.mark.parametrize("position, cone_deg, expected_m", [
    ((0.0, 0.0, -2.5), 45, 2.5),        # hovering over home (measured: "2 m above destination", no climb)
    ((1.0, 0.0, -0.5), 45, 2.0),        # within NAV_ACC_RAD (2 m): 2 x the distance
    ((5.0, 0.0, -2.0), 45, 5.0),        # inside RTL_MIN_DIST (10 m): the 45 deg cone
    ((3.0, 0.0, -1.0), 80, 4.0),        # a flat cone: at least 2 x NAV_ACC_RAD
    ((70.0, 0.0, -25.0), 45, 30.0),     # far: RTL_RETURN_ALT (measured: "30 m above destination")
    ((5.0, 0.0, -2.0), 0, 30.0),        # no cone: RTL_RETURN_ALT
    ((70.0, 0.0, -40.0), 45, 40.0),     # never below the current height
])
def test_rtl_return_altitude_is_px4s(position, cone_deg, expected_m):
    params = ParamStore({"RTL_CONE_ANG": cone_deg})
    assert rtl_return_altitude_m(np.array(position), params) == pytest.approx(expected_m)
    assert math.isfinite(expected_m)
