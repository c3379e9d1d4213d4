"""Shaped stop (companion/shaped_stop.py, beyond the thesis): a non-rest-to-rest plan (Algorithms 1, 2) from a measured
moving state to rest, the shortest the gates allow, and what it leaves swinging in closed loop against HOLD."""
import math
import warnings

import numpy as np
import pytest

from companion.envelope import Envelope, tilt_deg
from companion.params import VehicleParams
from companion.preflight import check_trajectory
from companion.shaped_stop import (ROBUST_KINDS, StopRefused, natural_stop_position, plan_shaped_stop,
                                   stop_reference)
from companion.shaping import make_shaper, residual_vibration

V = VehicleParams.from_toml(None)
ENV = Envelope.from_vehicle(V)
TD = V.swing_period_s
R0 = np.array([0.0, 0.0, -10.0])
ACC, JERK = 3.0, 4.0          # PX4's MPC_ACC_HOR, MPC_JERK_AUTO defaults


def _stop(v, a=(0.0, 0.0, 0.0), p=(5.0, 0.0, -10.0), **kw):
    kw.setdefault("shaper", make_shaper("zv", TD))
    kw.setdefault("max_horizontal_acceleration_m_s2", ACC)
    kw.setdefault("max_jerk_m_s3", JERK)
    return plan_shaped_stop(p, v, a, t_start_s=4.0, envelope=ENV, start_position=R0, g=V.gravity_m_s2, **kw)


@pytest.mark.parametrize("v,a", [((2.0, 0.0, 0.0), (3.0, 0.0, 0.0)), ((6.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                                 ((3.0, -2.0, 0.5), (0.0, 1.0, 0.0))])
def test_starts_at_the_measured_state_and_ends_at_rest(v, a):
    """Algorithm 1's boundary conditions: the shaped plan starts exactly at (p, v, a) and ends with v = a = 0;
    past its end it holds the rest position (eq. (2.30) with zero end states)."""
    s = _stop(v, a)
    traj = s.trajectory
    start = traj.sample(0.0)
    np.testing.assert_allclose(start.position, [5.0, 0.0, -10.0], atol=1e-9)
    np.testing.assert_allclose(start.velocity, v, atol=1e-9)
    np.testing.assert_allclose(start.acceleration, a, atol=1e-9)
    for t in (s.duration_s, s.duration_s + 3.0):
        end = traj.sample(t)
        np.testing.assert_allclose(end.velocity, 0.0, atol=1e-9)
        np.testing.assert_allclose(end.acceleration, 0.0, atol=1e-9)
        np.testing.assert_allclose(end.position, s.stop_position_m, atol=1e-9)
    smp, maneuvering, t_eval = stop_reference(s, s.t_start_s + 0.5)
    assert maneuvering and t_eval == pytest.approx(0.5)
    assert not stop_reference(s, s.end_s + 0.01)[1]


def test_within_the_limits_and_the_shortest_that_is():
    """The plan passes the feasibility and envelope gates (preflight.check_trajectory) and the braking limits;
    the same family with T_U shorter by twice the search resolution does not (shortest duration)."""
    s = _stop((6.0, 0.0, 0.0))
    assert check_trajectory(s.trajectory, 0, 4.0, s.end_s + 1.0, R0, ENV, V.gravity_m_s2) == []
    tau = np.linspace(0.0, s.duration_s, 2001)
    smp = s.trajectory.sample(tau)
    assert np.max(np.hypot(smp.acceleration[:, 0], smp.acceleration[:, 1])) <= ACC + 1e-6
    assert np.max(np.linalg.norm(smp.jerk, axis=1)) <= JERK + 1e-6
    assert s.peak_tilt_deg == pytest.approx(float(np.max(tilt_deg(smp.acceleration, V.gravity_m_s2))), abs=0.2)
    with pytest.raises(StopRefused, match="MPC_"):        # 0.04 s shorter: the braking limits are broken
        _stop((6.0, 0.0, 0.0), max_duration_s=s.duration_s - 0.04)
    # braking from 6 m/s at <= 3 m/s^2 needs at least v^2 / (2 a) = 6 m, and the shaper delays by v * S1
    assert s.stopping_distance_m >= 6.0 ** 2 / (2 * ACC)


def test_free_end_position_is_the_minimum_jerk_quartic():
    """With the end position free, min int jerk^2 makes the quintic's alpha (eq. (2.52)) zero; a vehicle at v
    with no acceleration stops v T_U / 2 beyond the unshaped origin; an axis at rest stays put."""
    sh = make_shaper("2ei", TD)
    p, v, a = np.array([1.0, 2.0, -10.0]), np.array([4.0, 0.0, 0.0]), np.zeros(3)
    t_u = 4.0
    end = natural_stop_position(p, v, a, t_u, sh)
    from companion.trajectory import plan
    traj = plan((p, v, a), {"position": end}, t_u + sh.duration, shaper=sh)
    np.testing.assert_allclose(traj.alpha, 0.0, atol=1e-9)
    s1 = float(sh.amplitudes @ sh.times)
    assert end[0] == pytest.approx(p[0] + v[0] * s1 + v[0] * t_u / 2)     # x0 = p + v S1 (eq. (2.32) inverted)
    assert end[1] == pytest.approx(2.0) and end[2] == pytest.approx(-10.0)


def test_robust_shaper_when_the_schedule_has_none():
    """An unshaped schedule stops with the most robust shaper that passes (2EI first), designed for the period;
    the stop's shaper cancels its design mode (PRV of eq. (2.3) is 0 at omega_IS for ZV-type, <= V_tol for EI)."""
    s = _stop((3.0, 0.0, 0.0), shaper=None, period_s=TD)
    assert s.kind == ROBUST_KINDS[0] == "2ei"
    assert float(residual_vibration(s.shaper, 2 * math.pi / TD)) <= 0.05 + 1e-9
    unshaped = _stop((3.0, 0.0, 0.0), shaper=None, period_s=None)
    assert unshaped.kind == "none" and unshaped.duration_s < s.duration_s


def test_limit_already_broken_is_tolerated_but_never_made_worse():
    """A breach while controllable: the measured acceleration tilts the thrust past a tightened max_tilt_deg;
    the stop is accepted only because it never tilts further than the measured state."""
    env = ENV.tightened({"max_tilt_deg": 15.0})
    a = (3.5, 0.0, 0.0)                                              # 19.6 deg of tilt already
    s = plan_shaped_stop((5.0, 0.0, -10.0), (4.0, 0.0, 0.0), a, t_start_s=1.0, envelope=env, start_position=R0,
                         shaper=make_shaper("zv", TD))
    assert "max_tilt_deg" in s.tolerated
    assert s.peak_tilt_deg <= float(tilt_deg(np.array(a), V.gravity_m_s2)) + 1e-6


def test_refused_when_no_stop_fits():
    """Moving away at 6 m/s 1 m inside max_distance_from_start_m: no stop can stay inside, StopRefused says why."""
    env = ENV.tightened({"max_distance_from_start_m": 6.0})
    with pytest.raises(StopRefused, match="max_distance_from_start_m"):
        plan_shaped_stop((5.0, 0.0, -10.0), (6.0, 0.0, 0.0), (0, 0, 0), t_start_s=1.0, envelope=env,
                         start_position=R0, shaper=make_shaper("zv", TD), max_duration_s=8.0)
    with pytest.raises(ValueError, match="velocity"):
        _stop((math.nan, 0.0, 0.0))


# ----------------------------------------------------------------------------- closed loop
def _interrupt(mode: str, distance_m: float = 31.2):
    from sim_bridge.sim.scenario import Scenario, simulate

    sc = Scenario.from_dict({"name": f"stop-{mode}", "duration_s": 14.0, "noise": {"enabled": False},
                             "shaper": {"kind": "2ei"},
                             "maneuver": [{"start_s": 0.0, "duration_s": 12.0, "position_m": [distance_m, 0, 0]}],
                             "stop": {"mode": mode, "at_s": 6.0}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(sc, "C").metrics


@pytest.mark.parametrize("event, kind", [("interrupt at 3 m/s", "2ei"), ("interrupt at 6 m/s", "zv")])
def test_closed_loop_stop_leaves_a_fifth_of_holds_swing(event, kind):
    """Controller C, interrupted mid-maneuver: the stop (shaped with the schedule's shaper for C's closed-loop swing
    mode, ``[stop] target`` default) leaves at least 5x less residual swing than PX4's HOLD (the same state handed
    to the emulated PX4, which brakes onto its loiter point as PX4 v1.17 SITL does: tests/support/differential) and stops
    within HOLD's distance + one shaper length, at a lower peak tilt. (2EI at 6 m/s misses 5x: 4.7x, in
    docs/shaping_trajectory.md.)"""
    from tools.shaped_stop_table import EVENTS, hold_after, measure

    _, maneuver, stop_s, impulse = next(e for e in EVENTS if e[0] == event)
    shaped = measure(maneuver, stop_s, impulse, "shaped", kind)
    hold = hold_after(maneuver, stop_s, impulse, kind, "px4")
    assert shaped["shaper"] == kind and hold["mode_end"] == "HOLD" and not hold["crashed"]
    assert shaped["period_s"] == pytest.approx(1.969, abs=0.01)           # C's closed-loop mode, not 2.056 s
    assert shaped["residual_deg"] * 5.0 <= hold["residual_deg"]
    shaper_length_m = shaped["speed_m_s"] * make_shaper(kind, TD).duration
    assert shaped["distance_m"] <= hold["distance_m"] + shaper_length_m
    assert shaped["tilt_deg"] < hold["tilt_deg"]
    assert shaped["stable"] is not False


def test_sim_hold_brakes_to_px4s_loiter_point():
    """``[stop] mode = "hold"``: PX4's braking reference (loiter point v (v / (2 MPC_ACC_HOR) + 0.6 s) ahead),
    here flown by Controller C, whose swing feedback (eq. (3.33)) damps what the braking excites."""
    hold = _interrupt("hold")
    v = hold["stop_start_speed_m_s"]
    assert hold["stop_mode"] == "hold"
    assert hold["stop_distance_m"] == pytest.approx(v * (v / 6.0 + 0.6), rel=0.02)
    assert hold["stop_max_excursion_m"] - hold["stop_distance_m"] < 0.1          # no fly-back


def test_scenario_stop_table_is_checked():
    from sim_bridge.sim.scenario import Scenario

    with pytest.raises(ValueError, match="mode"):
        Scenario.from_dict({"stop": {"mode": "brake"}})
    with pytest.raises(ValueError, match="unknown"):
        Scenario.from_dict({"stop": {"when": 3}})
    with pytest.raises(ValueError, match="target"):
        Scenario.from_dict({"stop": {"target": "pendulum"}})
    assert Scenario.from_dict({"stop": {"target": "schedule"}}).stop == {"target": "schedule"}
    assert Scenario.load("sim3").stop == {"mode": "none"}     # the thesis's Sim 3 flies on at its end velocity


def _residual_of_stop(stop, period_s: float, zeta: float) -> float:
    """Residual swing amplitude [deg] a stop's planned acceleration leaves on a linear damped swing mode
    ``theta'' + 2 zeta w theta' + w^2 theta = -a_x / l`` (eq. (2.56)'s pendulum with the loop's damping; at rest
    at the stop's start, as after a constant-velocity cruise), taken at the stop's end: ``|theta + i theta'/w_d|``
    of the free response from there (0 for a shaper that cancels the mode)."""
    w_d = 2.0 * math.pi / period_s
    w = w_d / math.sqrt(1.0 - zeta ** 2)
    length = V.gravity_m_s2 / (2.0 * math.pi / TD) ** 2
    dt = 0.001
    tau = np.arange(0.0, stop.duration_s + dt / 2, dt)
    acc = stop.trajectory.sample(tau).acceleration[:, 0]
    th = om = 0.0
    for a in acc:                                     # semi-implicit Euler at 1 kHz
        om += (-2.0 * zeta * w * om - w * w * th - a / length) * dt
        th += om * dt
    return math.degrees(math.hypot(th, (om + zeta * w * th) / w_d))


def test_flights_stop_with_a_zvd_for_a_zv_schedule():
    """robust_stop_shaper: a ZV schedule's stop flies the ZVD of the same mode (period, zeta, vtol); other kinds and
    None pass through; the ZVD is T_d / 2 longer (eq. (2.9) against (2.7))."""
    from companion.shaped_stop import robust_stop_shaper

    zv = make_shaper("zv", TD, zeta=0.05)
    zvd = robust_stop_shaper(zv)
    assert zvd.kind == "zvd" and zvd.period_s == zv.period_s and zvd.zeta == zv.zeta and zvd.vtol == zv.vtol
    assert zvd.duration == pytest.approx(zv.duration + TD / 2)
    for kind in ("zvd", "ei", "2ei"):
        sh = make_shaper(kind, TD)
        assert robust_stop_shaper(sh) is sh
    assert robust_stop_shaper(None) is None


@pytest.mark.parametrize("ratio,zeta", [(1.0, 0.1), (0.9, 0.08), (1.1, 0.08), (1.0, 0.13)])
def test_zvd_stop_survives_the_damping_and_period_shift_of_the_loop_that_flies_it(ratio, zeta):
    """Why a flight's stop flies a ZVD: the closed loop that flies it damps the swing mode and moves its period
    (measured on real PX4 v1.17: zeta 0.03-0.11 in its HOLD after a stop, docs/shaping_trajectory.md). From
    2.6 m/s the ZV stop cancels an undamped mode at its design period and leaves several degrees on the shifted
    one; the ZVD stop of the same mode leaves at most a third of that, and at most 1 deg."""
    from companion.shaped_stop import robust_stop_shaper

    zv = _stop((2.6, 0.0, 0.0))
    zvd = _stop((2.6, 0.0, 0.0), shaper=robust_stop_shaper(make_shaper("zv", TD)))
    assert zvd.kind == "zvd" and zvd.duration_s > zv.duration_s
    assert _residual_of_stop(zv, TD, 0.0) < 0.05                        # the design mode: cancelled
    r_zv, r_zvd = _residual_of_stop(zv, TD * ratio, zeta), _residual_of_stop(zvd, TD * ratio, zeta)
    assert r_zv > 1.0 and r_zvd <= r_zv / 3.0 and r_zvd <= 1.0, (r_zv, r_zvd)
