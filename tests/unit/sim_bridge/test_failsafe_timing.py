"""Offboard-loss failsafe timing of the emulated autopilot (PX4's COM_OF_LOSS_T), to one autopilot tick.

PX4 (commander, ``COM_OF_LOSS_T``, default 1.0 s; ``COM_OBL_RC_ACT``) leaves OFFBOARD when the newest
offboard setpoint is older than COM_OF_LOSS_T. The emulation (sim_bridge/vehicle/autopilot.py) checks this once per
control tick, so with ticks every 1 / rate_hz the switch must come at the first tick after the timeout:
still OFFBOARD at the last tick with age <= COM_OF_LOSS_T, switched at the next one. Pure logic in
lockstep (no sockets, no wall clock); a timeout off by 5 % fails here (it survived the old +-0.06 s
tolerance of tests/unit/sim_bridge/test_vehicle_protocol.py). Written against the first emulated autopilot; to re-run after
the vehicle/autopilot rewrite (PX4's cascade in ``serve``).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import EmulatedAutopilot, PositionSetpoint
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.plant.dynamics import Plant

RATE_HZ = 100.0
TICK_S = 1.0 / RATE_HZ


def _offboard_autopilot(loss_s: float | None, action: int | None = None):
    """An airborne autopilot streaming position setpoints at the tick rate for 1 s, then switched to OFFBOARD.
    Returns (autopilot, plant state, time of the last setpoint)."""
    vehicle = VehicleParams.from_toml()
    overrides = {}
    if loss_s is not None:
        overrides["COM_OF_LOSS_T"] = loss_s
    if action is not None:
        overrides["COM_OBL_RC_ACT"] = action
    ap = EmulatedAutopilot(vehicle, ParamStore(overrides), rate_hz=RATE_HZ)
    state = Plant(vehicle).state
    ap.reset(0.0, state)
    here = np.asarray(state.quad_position, dtype=float)
    sp = PositionSetpoint(position=here.copy(), velocity=np.full(3, np.nan), acceleration=np.full(3, np.nan),
                          yaw_rad=math.nan, yaw_rate_rad_s=math.nan)
    k = 0
    for k in range(int(RATE_HZ) + 1):
        t = k * TICK_S
        ap.accept_setpoint(t, sp)
        if k == int(RATE_HZ // 2):
            result, why = ap.request_mode("OFFBOARD", t, state)
            assert result == 0, why           # MAV_RESULT_ACCEPTED
        ap.update(t, state)
    assert ap.mode == "OFFBOARD"
    return ap, state, k * TICK_S


def _tick_of_failsafe(ap, state, t_last, horizon_s):
    """Tick on (k, from the last setpoint) until the mode changes; returns (k, events of that tick)."""
    for k in range(1, int(round(horizon_s / TICK_S)) + 1):
        _, events = ap.update(t_last + k * TICK_S, state)
        if ap.mode != "OFFBOARD":
            return k, events
    return None, []


@pytest.mark.parametrize("loss_s", [None, 0.35, 2.5])
def test_failsafe_fires_at_the_first_tick_after_com_of_loss_t(loss_s):
    """Default (1.0 s, PX4's value) and non-default timeouts: OFFBOARD at every tick with setpoint age
    <= COM_OF_LOSS_T, POSCTL (COM_OBL_RC_ACT: PX4's default 0, Position) at the first tick beyond it, with
    PX4's "Failsafe activated" and one failsafe counted."""
    ap, state, t_last = _offboard_autopilot(loss_s)
    timeout = ap.params["COM_OF_LOSS_T"]
    if loss_s is None:
        assert timeout == pytest.approx(1.0)
    k, events = _tick_of_failsafe(ap, state, t_last, timeout + 1.0)
    assert k is not None, "no failsafe"
    age_at_switch = k * TICK_S
    # just below: the previous tick (age <= timeout) was still OFFBOARD; just above: switched within one tick
    assert timeout < age_at_switch <= timeout + TICK_S + 1e-9, (age_at_switch, timeout)
    assert ap.mode == "POSCTL" and ap.counters["failsafes"] == 1
    assert any(e.text == "Failsafe activated" for e in events)


def test_a_setpoint_just_before_the_timeout_keeps_offboard():
    """A setpoint arriving one tick before the timeout restarts the clock (no failsafe until a full
    COM_OF_LOSS_T after it)."""
    ap, state, t_last = _offboard_autopilot(0.5)
    sp = ap.setpoint
    n_before = int(round(0.5 / TICK_S)) - 1
    for k in range(1, n_before + 1):
        ap.update(t_last + k * TICK_S, state)
    assert ap.mode == "OFFBOARD"
    t_new = t_last + n_before * TICK_S
    ap.accept_setpoint(t_new, sp)
    k, _ = _tick_of_failsafe(ap, state, t_new, 2.0)
    assert 0.5 < k * TICK_S <= 0.5 + TICK_S + 1e-9
    assert ap.counters["failsafes"] == 1


def test_failsafe_action_follows_com_obl_rc_act():
    """COM_OBL_RC_ACT = 4 lands instead of holding, at the same tick."""
    ap, state, t_last = _offboard_autopilot(0.8, action=4)
    k, _ = _tick_of_failsafe(ap, state, t_last, 2.0)
    assert 0.8 < k * TICK_S <= 0.8 + TICK_S + 1e-9
    assert ap.mode == "LAND"
