"""PX4's HOLD entered while moving (sim_bridge/vehicle/autopilot/braking.py, navigation.braking_stop_position): where its
loiter point lies and how the virtual setpoint brakes onto it. Claims from PX4's source (Navigator's
calculate_breaking_stop, TrajMath's computeBrakingDistanceFromVelocity and computeMaxSpeedFromDistance) and from
PX4 v1.17 SITL measured by the differential scenarios hold_from_3m_s / hold_from_6m_s; pure math, no vehicle."""
import math

import numpy as np
import pytest


def test_braking_stop_point_is_px4s_navigator_formula():
    from sim_bridge.vehicle.autopilot.navigation import BRAKING_DELAY_S, braking_stop_position
    p = {"MPC_ACC_HOR": 3.0}
    r = np.array([1.0, 2.0, -5.0])
    # v (v / (2 MPC_ACC_HOR) + 0.6 s): 3 m/s -> 1.5 + 1.8 = 3.3 m, along the horizontal velocity only
    assert braking_stop_position(r, [3.0, 0.0, 1.0], p) == pytest.approx([4.3, 2.0, -5.0])
    assert braking_stop_position(r, [0.0, -6.0, 0.0], p) == pytest.approx([1.0, 2.0 - (6.0 + 3.6), -5.0])
    d = braking_stop_position(r, [3.0, 4.0, 0.0], {"MPC_ACC_HOR": 5.0}) - r          # 5 m/s at 53.13 deg
    assert np.hypot(*d[:2]) == pytest.approx(5.0 * (5.0 / 10.0 + BRAKING_DELAY_S))
    assert d[1] / d[0] == pytest.approx(4.0 / 3.0) and d[2] == 0.0
    assert braking_stop_position(r, [0.0, 0.0, -2.0], p) == pytest.approx(r)          # hovering or climbing


def test_max_speed_from_distance_is_pxs_trajmath_root():
    from sim_bridge.vehicle.autopilot.braking import max_speed_from_distance
    # v^2 + (4 a^2 / j) v - 2 a d = 0 with j = 4, a = 3, d = 3.63 m: v = (-9 + sqrt(81 + 87.12)) / 2
    assert max_speed_from_distance(4.0, 3.0, 3.63) == pytest.approx(0.5 * (-9.0 + math.sqrt(81.0 + 87.12)))
    assert max_speed_from_distance(4.0, 3.0, 0.0) == 0.0
    assert max_speed_from_distance(4.0, 3.0, 0.0, final_speed_m_s=2.0) == pytest.approx(
        0.5 * (-9.0 + math.sqrt(81.0 + 16.0)))
    assert max_speed_from_distance(4.0, 3.0, -1.0) == 0.0                       # behind: no speed towards it


@pytest.mark.parametrize("velocity", [(3.2, 0.0, 0.0), (0.0, -6.3, 0.0), (3.0, 4.0, 0.0), (-2.0, 1.0, 0.5)])
def test_braking_profile_stays_on_the_line_within_px4s_limits_and_ends_on_the_point(velocity):
    from sim_bridge.vehicle.autopilot.braking import BrakingProfile
    from sim_bridge.vehicle.autopilot.navigation import braking_stop_position

    r = np.array([1.0, -2.0, -10.0])
    target = braking_stop_position(r, velocity, {"MPC_ACC_HOR": 3.0})
    b = BrakingProfile(r, velocity, target, 3.0, 4.0, acc_z_m_s2=3.0)
    path = target[:2] - r[:2]
    unit = path / np.linalg.norm(path)
    dt, acc_prev, pos = 0.01, np.zeros(3), []
    for _ in range(2000):
        p, v, a = b.update(dt)
        h = a[:2]
        assert np.linalg.norm(h) <= 3.0 + 1e-9                                 # MPC_ACC_HOR
        assert np.linalg.norm(h - acc_prev[:2]) / dt <= 4.0 + 1e-6             # MPC_JERK_AUTO
        off = (p[:2] - r[:2]) - unit * float((p[:2] - r[:2]) @ unit)
        assert np.linalg.norm(off) < 1e-6                                      # on the line to the point (1 um)
        pos.append(float((p[:2] - r[:2]) @ unit))
        acc_prev = a
        if b.done:
            break
    assert b.done and p == pytest.approx(target) and np.all(v == 0.0)
    assert max(pos) <= np.linalg.norm(path) + 1e-6                             # never beyond the point
    assert min(np.diff(pos)) >= -1e-9                                          # and never back


def test_hold_brake_decelerates_at_px4s_limit_first():
    """From 3.2 m/s the stoppable speed of the 3.63 m to the point is 1.98 m/s: PX4 brakes at once, reaching
    MPC_ACC_HOR after MPC_ACC_HOR / MPC_JERK_AUTO = 0.75 s (15.8 deg of tilt on PX4 v1.17 SITL)."""
    from sim_bridge.vehicle.autopilot.braking import BrakingProfile

    b = BrakingProfile(np.zeros(3), (3.2, 0.0, 0.0), (3.626667, 0.0, 0.0), 3.0, 4.0)
    acc = [b.update(0.01)[2][0] for _ in range(100)]
    assert acc[0] == pytest.approx(-0.04, abs=1e-3)                           # jerk-limited start
    assert min(acc) == pytest.approx(-3.0, abs=1e-3) and int(np.argmin(acc)) * 0.01 == pytest.approx(0.75, abs=0.02)


def _fly(b, dt=0.01, steps=3000):
    rows = [(b.position, b.velocity, b.acceleration)]
    with np.errstate(all="raise"):                  # no 0/0 or inf hidden in an axis that should stand still
        for _ in range(steps):
            rows.append(b.update(dt))
            if b.done:
                break
    return rows


def test_from_rest_towards_a_point_it_moves_smoothly_and_every_axis_continuously():
    """From rest 1 m from the point (no jump to it), and on a path almost along x the small y share still moves
    at its own pace (no axis snapped onto the point)."""
    from sim_bridge.vehicle.autopilot.braking import ARRIVED_M, BrakingProfile

    for start_v, target in (((0.0, 0.0, 0.0), (1.0, 0.0, -5.0)), ((3.0, 0.01, 0.0), (3.3, 0.011, -5.0)),
                            ((0.03, 0.0, 0.0), (0.02, 0.0, -5.0)),         # a 2 cm brake at 3 cm/s
                            ((0.0, 0.0, 0.0), (0.0, 0.0, -4.0))):          # straight up 1 m: no horizontal path
        with np.errstate(all="raise"):
            b = BrakingProfile((0.0, 0.0, -5.0), start_v, target, 3.0, 4.0)
        assert b.position.shape == b.velocity.shape == b.acceleration.shape == (3,)
        rows = _fly(b)
        assert b.done and len(rows) > 30                               # took a while, not a tick
        p = np.array([r[0] for r in rows])
        v = np.array([r[1] for r in rows])
        # every tick within the axis's own top speed, and the end's snap onto the point within ARRIVED_M (1 mm)
        assert np.all(np.abs(np.diff(p, axis=0)) <= np.max(np.abs(v), axis=0) * 0.01 + ARRIVED_M * 1.01)
        assert rows[-1][0] == pytest.approx(target) and rows[-1][1].shape == rows[-1][2].shape == (3,)


def test_setpoint_position_velocity_and_acceleration_are_one_trajectory():
    """Velocity is the integral of the acceleration and position that of velocity, exactly for a constant jerk
    over a tick: checked at the integration step (2 ms, one jerk per tick) to 1e-12."""
    from sim_bridge.vehicle.autopilot.braking import SUBSTEP_S, BrakingProfile

    b = BrakingProfile(np.zeros(3), (3.2, -1.0, 0.0), (3.7, -1.15, 0.0), 3.0, 4.0)
    dt = SUBSTEP_S
    rows = _fly(b, dt, 20000)[:-1]                                      # the last tick snaps onto the point
    assert len(rows) > 1000
    for (p0, v0, a0), (p1, v1, a1) in zip(rows, rows[1:]):
        assert v1 - v0 == pytest.approx(0.5 * dt * (a0 + a1), rel=0, abs=1e-12)
        hermite = 0.5 * dt * (v0 + v1) - dt * dt * (a1 - a0) / 12.0    # exact for a cubic position
        assert p1 - p0 == pytest.approx(hermite, rel=0, abs=1e-12)
