"""PX4's multicopter land detector (MulticopterLandDetector.cpp), each threshold from both sides.

The detector is three hystereses of LNDMC_TRIG_TIME / 3 in a row (ground contact, maybe landed, landed);
every condition is tested just inside and just outside its limit, on each axis it reads, with the
widening (x2.5) that PX4 applies once maybe-landed.
"""
from __future__ import annotations

import math

import pytest

from sim_bridge.vehicle.autopilot.land_detector import LandDetector

P = {"LNDMC_TRIG_TIME": 0.3, "MPC_THR_MIN": 0.12, "MPC_THR_HOVER": 0.5, "LNDMC_Z_VEL_MAX": 0.25,
     "LNDMC_XY_VEL_MAX": 1.5, "LNDMC_ROT_MAX": 20.0}
TRIG = P["LNDMC_TRIG_TIME"] / 3.0
CONTACT_THRUST = P["MPC_THR_MIN"] + 0.3 * (P["MPC_THR_HOVER"] - P["MPC_THR_MIN"])     # 0.234
MAYBE_THRUST = P["MPC_THR_MIN"] + 0.1 * (P["MPC_THR_HOVER"] - P["MPC_THR_MIN"])       # 0.158
REST = dict(thrust=0.13, velocity=(0.0, 0.0, 0.0), body_rate=(0.0, 0.0, 0.0), specific_force=(0.0, 0.0, -9.8),
            descending=True)
DT = 0.01


def _run(ld, seconds, t0=0.0, **kw):
    """Feed ``seconds`` of one condition at 100 Hz; returns (end time, landed)."""
    args = {**REST, **kw}
    n = int(round(seconds / DT))
    landed = False
    for k in range(n + 1):
        landed = ld.update(t0 + k * DT, P, True, **args)
    return t0 + n * DT, landed


def _stage_after(seconds, **kw):
    ld = LandDetector()
    ld.reset(False)
    _run(ld, seconds, **kw)
    return ld


def test_landed_after_three_trigger_thirds_and_not_before():
    ld = LandDetector()
    ld.reset(False)
    t, landed = _run(ld, 2 * TRIG)
    assert ld.ground_contact.state and ld.maybe_landed.state and not landed
    t, landed = _run(ld, TRIG - 2 * DT, t0=t + DT)
    assert not landed
    t, landed = _run(ld, 2 * DT, t0=t + DT)
    assert landed


def test_disarmed_is_landed():
    ld = LandDetector()
    ld.reset(False)
    assert ld.update(0.0, P, False, **REST) is True
    assert ld.landed.state and ld.maybe_landed.state and ld.ground_contact.state


@pytest.mark.parametrize("thrust, contact", [(CONTACT_THRUST - 1e-6, True), (CONTACT_THRUST + 1e-3, False)])
def test_ground_contact_needs_thrust_below_30_percent_of_the_hover_range(thrust, contact):
    ld = _stage_after(1.5 * TRIG, thrust=thrust)
    assert ld.ground_contact.state is contact


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("speed, contact", [(1.4, True), (1.6, False)])
def test_ground_contact_needs_horizontal_speed_within_lndmc_xy_vel_max_on_each_axis(axis, speed, contact):
    v = [0.0, 0.0, 0.0]
    v[axis] = speed
    assert _stage_after(1.5 * TRIG, velocity=tuple(v)).ground_contact.state is contact
    diag = (speed / math.sqrt(2.0), speed / math.sqrt(2.0), 0.0)      # the norm counts, not each axis alone
    assert _stage_after(1.5 * TRIG, velocity=diag).ground_contact.state is contact


@pytest.mark.parametrize("vz, contact", [(0.24, True), (-0.24, True), (0.26, False), (-0.26, False)])
def test_ground_contact_needs_vertical_speed_within_lndmc_z_vel_max(vz, contact):
    assert _stage_after(1.5 * TRIG, velocity=(0.0, 0.0, vz)).ground_contact.state is contact


def test_vertical_limit_widens_2_5_times_once_maybe_landed():
    ld = _stage_after(2.5 * TRIG)
    assert ld.maybe_landed.state
    t, _ = _run(ld, 0.05, t0=3.0, velocity=(0.0, 0.0, 0.6))          # 0.6 < 2.5 * 0.25
    assert ld.ground_contact.state
    _run(ld, 0.05, t0=t + DT, velocity=(0.0, 0.0, 0.65))              # 0.65 > 0.625
    assert not ld.ground_contact.state


def test_climb_rate_control_needs_a_descent_commanded_until_maybe_landed():
    assert not _stage_after(1.5 * TRIG, descending=False).ground_contact.state
    ld = LandDetector()
    ld.reset(False)
    ld.update(0.0, P, True, climb_rate_control=False, **{**REST, "descending": False})
    ld.update(1.5 * TRIG, P, True, climb_rate_control=False, **{**REST, "descending": False})
    assert ld.ground_contact.state                                     # not in a mode without climb-rate control
    ld = _stage_after(2.5 * TRIG)
    _run(ld, 0.1, t0=3.0, descending=False)                            # once maybe landed no descent is needed
    assert ld.ground_contact.state


@pytest.mark.parametrize("thrust, maybe", [(MAYBE_THRUST - 1e-6, True), (MAYBE_THRUST + 1e-3, False)])
def test_maybe_landed_needs_thrust_below_10_percent(thrust, maybe):
    ld = _stage_after(2.5 * TRIG, thrust=thrust)
    assert ld.ground_contact.state and ld.maybe_landed.state is maybe


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("rate_deg_s, maybe", [(19.0, True), (21.0, False)])
def test_maybe_landed_needs_roll_and_pitch_rate_within_lndmc_rot_max(axis, rate_deg_s, maybe):
    w = [0.0, 0.0, 0.0]
    w[axis] = math.radians(rate_deg_s)
    ld = _stage_after(2.5 * TRIG, body_rate=tuple(w))
    assert ld.ground_contact.state and ld.maybe_landed.state is maybe


def test_yaw_rate_does_not_block_maybe_landed_and_rotation_limit_widens():
    assert _stage_after(2.5 * TRIG, body_rate=(0.0, 0.0, math.radians(90.0))).maybe_landed.state
    ld = _stage_after(2.5 * TRIG)
    _run(ld, 0.05, t0=3.0, body_rate=(math.radians(45.0), 0.0, 0.0))   # 45 < 2.5 * 20
    assert ld.maybe_landed.state
    _run(ld, 0.05, t0=3.2, body_rate=(math.radians(55.0), 0.0, 0.0))
    assert not ld.maybe_landed.state


@pytest.mark.parametrize("g_m_s2, maybe", [(1.9, False), (2.1, True)])
def test_freefall_below_2_m_s2_blocks_maybe_landed(g_m_s2, maybe):
    ld = _stage_after(2.5 * TRIG, specific_force=(0.0, 0.0, -g_m_s2))
    assert ld.ground_contact.state and ld.maybe_landed.state is maybe


def test_hysteresis_drops_at_once_and_restarts_its_timer():
    ld = _stage_after(1.5 * TRIG)
    assert ld.ground_contact.state
    ld.update(1.0, P, True, **{**REST, "thrust": 0.5})
    assert not ld.ground_contact.state and not ld.maybe_landed.state
    ld.update(1.01, P, True, **REST)
    ld.update(1.01 + TRIG - 2 * DT, P, True, **REST)
    assert not ld.ground_contact.state
    ld.update(1.01 + TRIG, P, True, **REST)
    assert ld.ground_contact.state
