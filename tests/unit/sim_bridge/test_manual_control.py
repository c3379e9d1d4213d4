"""POSCTL flown by MANUAL_CONTROL (sim_bridge/vehicle/autopilot/manual.py) and the manual-control-loss failsafe, in
lockstep on the plant. The figures PX4 v1.17 SITL gave for the same inputs (tests/support/differential
``posctl_sticks``, ``manual_control_loss``) are in docs/sim_bridge.md; here the model's own physics:
steady speeds, braking, stick mapping, deadzone and the failsafe's timing and exemptions.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import EmulatedAutopilot
from sim_bridge.vehicle.autopilot.manual import STICK_EXPO, ManualPosition, StickInput, expo_deadzone
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.plant.dynamics import Plant

TICK_S = 0.01


def test_expo_deadzone_is_pxs():
    assert expo_deadzone(0.05, STICK_EXPO, 0.1) == 0.0                      # inside the deadzone
    assert expo_deadzone(1.0, STICK_EXPO, 0.1) == pytest.approx(1.0)
    v = (0.5 - 0.1) / 0.9
    assert expo_deadzone(0.5, STICK_EXPO, 0.1) == pytest.approx(0.4 * v + 0.6 * v ** 3)
    assert expo_deadzone(-0.5, STICK_EXPO, 0.1) == pytest.approx(-(0.4 * v + 0.6 * v ** 3))
    assert expo_deadzone(3.0, STICK_EXPO, 0.1) == pytest.approx(1.0)       # clipped


def test_manual_control_axes_map_as_px4s_receiver():
    s = StickInput.from_manual_control(500, -250, 800, 1000, 2.0)
    assert (s.pitch, s.roll, s.yaw) == (0.5, -0.25, 1.0)
    assert s.throttle == pytest.approx(0.6)                                  # z 0..1000, 500 centred
    assert StickInput.from_manual_control(0, 0, 500, 0, 0.0).throttle == 0.0
    assert StickInput.from_manual_control(2000, 0, -100, 0, 0.0).pitch == 1.0


def _setpoints(ticks, sticks, params, velocity=np.zeros(3), yaw=0.0):
    """The model alone, its velocity setpoint fed back as the vehicle's velocity (a perfect tracker)."""
    m = ManualPosition()
    pos, vel = np.zeros(3), np.array(velocity, dtype=float)
    m.reset(pos, vel, yaw)
    out = None
    for _ in range(ticks):
        out = m.update(TICK_S, sticks, pos, vel, yaw, params)
        vel = np.where(np.isfinite(out[1]), out[1], 0.0)
        pos = pos + vel * TICK_S
    return out, pos, vel


def test_forward_stick_reaches_stick_times_mpc_vel_manual_and_release_brakes_to_a_locked_position():
    params = ParamStore({})
    full = StickInput(1.0, 0.0, 0.0, 0.0, 0.0)
    _, _, vel = _setpoints(2000, full, params)
    assert vel[0] == pytest.approx(params["MPC_VEL_MANUAL"], rel=0.01) and abs(vel[1]) < 1e-9
    half = StickInput(0.5, 0.0, 0.0, 0.0, 0.0)
    _, _, vel = _setpoints(2000, half, params)
    assert vel[0] == pytest.approx(expo_deadzone(0.5, STICK_EXPO, params["MAN_DEADZONE"]) * 10.0, rel=0.01)
    # released at 2.3 m/s: stops (and locks the position) within 3 s, having braked harder than it accelerated
    m = ManualPosition()
    m.reset(np.zeros(3), np.array([2.3, 0.0, 0.0]), 0.0)
    centred = StickInput(0.0, 0.0, 0.0, 0.0, 0.0)
    pos, vel = np.zeros(3), np.array([2.3, 0.0, 0.0])
    for k in range(300):
        p_sp, v_sp, _, _, _ = m.update(TICK_S, centred, pos, vel, 0.0, params)
        vel = np.where(np.isfinite(v_sp), v_sp, 0.0)
        pos = pos + vel * TICK_S
    assert np.all(np.isfinite(p_sp[0:2])) and np.allclose(v_sp[0:2], 0.0)
    assert 0.5 < pos[0] < 2.3 * 3.0


def test_the_stick_is_in_the_heading_frame():
    params = ParamStore({})
    _, _, vel = _setpoints(1500, StickInput(1.0, 0.0, 0.0, 0.0, 0.0), params, yaw=math.pi / 2)   # facing east
    assert vel[1] == pytest.approx(10.0, rel=0.02) and abs(vel[0]) < 0.1


def test_throttle_climbs_and_descends_at_mpc_z_vel_max_and_centred_locks_the_altitude():
    params = ParamStore({})
    (_, v, _, _, _), _, _ = _setpoints(500, StickInput(0.0, 0.0, 1.0, 0.0, 0.0), params)
    assert v[2] == pytest.approx(-params["MPC_Z_VEL_MAX_UP"], rel=0.01)
    (_, v, _, _, _), _, _ = _setpoints(500, StickInput(0.0, 0.0, -1.0, 0.0, 0.0), params)
    assert v[2] == pytest.approx(params["MPC_Z_VEL_MAX_DN"], rel=0.01)
    (p, v, _, _, _), _, _ = _setpoints(10, StickInput(0.0, 0.0, 0.05, 0.0, 0.0), params)   # in the deadzone
    assert math.isfinite(p[2]) and v[2] == 0.0


def test_yaw_stick_is_a_rate_and_centred_holds_the_heading():
    params = ParamStore({})
    m = ManualPosition()
    m.reset(np.zeros(3), np.zeros(3), 0.3)
    for _ in range(100):
        _, _, _, yaw, rate = m.update(TICK_S, StickInput(0.0, 0.0, 0.0, 1.0, 0.0), np.zeros(3), np.zeros(3), 0.3,
                                      params)
    assert math.isnan(yaw) and rate == pytest.approx(math.radians(params["MPC_MAN_Y_MAX"]), rel=0.01)
    for _ in range(200):
        _, _, _, yaw, rate = m.update(TICK_S, StickInput(0.0, 0.0, 0.0, 0.0, 0.0), np.zeros(3), np.zeros(3), 1.2,
                                      params)
    assert yaw == pytest.approx(1.2) and rate == 0.0


class _Flight:
    def __init__(self, params):
        self.vehicle = VehicleParams.from_toml()
        self.ap = EmulatedAutopilot(self.vehicle, ParamStore(params), rate_hz=1.0 / TICK_S)
        self.plant = Plant(self.vehicle)
        self.ap.reset(0.0, self.plant.state)
        self.t = 0.0

    def fly(self, seconds, sticks=None):
        texts = []
        for _ in range(int(round(seconds / TICK_S))):
            if sticks is not None and abs(self.t * 20 - round(self.t * 20)) < 1e-6:     # 20 Hz
                self.ap.manual_control(*sticks, self.t)
            rpm, events = self.ap.update(self.t, self.plant.state)
            self.plant.step(TICK_S, rpm)
            texts += [e.text for e in events]
            self.t = round(self.t + TICK_S, 9)
        return texts


def test_sticks_fly_posctl_on_the_plant_and_are_ignored_when_com_rc_in_mode_refuses_a_joystick():
    f = _Flight({})
    f.ap.request_mode("POSCTL", 0.0, f.plant.state)
    f.fly(4.0, (500, 0, 500, 0))
    north = float(f.plant.state.quad_position[0])
    assert 3.5 < north < 6.0                       # PX4 v1.17: 4.61 m in 4 s from a hover (docs/sim_bridge.md)
    g = _Flight({"COM_RC_IN_MODE": 0})             # RC transmitter only
    g.ap.request_mode("POSCTL", 0.0, g.plant.state)
    g.fly(4.0, (500, 0, 500, 0))
    assert abs(float(g.plant.state.quad_position[0])) < 0.05 and g.ap.sticks is None


@pytest.mark.parametrize("mode, except_bits, failsafe", [("POSCTL", 0, True), ("HOLD", 0, True),
                                                         ("HOLD", 2, False), ("POSCTL", 2, True)])
def test_manual_control_loss_is_nav_rcl_act_unless_com_rcl_except_names_the_mode(mode, except_bits, failsafe):
    f = _Flight({"COM_RCL_EXCEPT": except_bits})
    f.ap.request_mode(mode, 0.0, f.plant.state)
    f.fly(1.0, (0, 0, 500, 0))
    texts = f.fly(0.45)
    assert "Manual control lost" not in texts       # COM_RC_LOSS_T 0.5 s after the last message (0.95 s)
    texts += f.fly(0.2)
    assert "Manual control lost" in texts
    if not failsafe:
        texts += f.fly(6.0)
        assert f.ap.mode == mode and "Failsafe activated" not in texts
        return
    assert "Failsafe activated: entering Hold for 5 seconds" in texts and f.ap.mode == "HOLD"
    texts += f.fly(5.1)
    assert f.ap.mode == "RTL" and "Failsafe activated" in texts          # NAV_RCL_ACT 2, PX4's default


def test_without_sticks_ever_there_is_no_manual_control_loss():
    f = _Flight({})
    f.fly(2.0)                                      # never had sticks: nothing to lose
    assert not f.ap.manual_link.lost and f.ap.mode == "HOLD"
