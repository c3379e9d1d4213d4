"""Closed-loop swing mode (companion/closed_loop_mode.py): the thesis's linear model (sec. 4.2.1) closed
with the controller as flown, against the swing the full nonlinear plant (eqs. (3.5)-(3.19)) shows in `sim`."""
import math
import warnings

import numpy as np
import pytest

from companion.closed_loop_mode import ClosedLoopPredictor, closed_loop_mode, predictor_for_flight
from companion.params import VehicleParams

V = VehicleParams.from_toml(None)


def _decay_mode(controller: str, order: int = 6):
    """Damped period and damping of the payload's free swing after a small kick (Sim 4 style, holding position),
    from an AR(order) fit of the payload's offset from the quadrotor (the slowest lightly damped pair)."""
    from sim_bridge.sim.scenario import Scenario, simulate

    sc = Scenario.from_dict({"name": "decay", "duration_s": 12.0, "noise": {"enabled": False},
                             "initial": {"payload_relative_velocity_m_s": [0.3, 0.0, 0.0]}})
    h = simulate(sc, controller).history
    t, x = h["t_s"], h["payload_x_m"] - h["quad_x_m"]
    sel = t >= 0.3
    tt, xx = t[sel][::10], x[sel][::10]
    dt = tt[1] - tt[0]
    a = np.column_stack([xx[order - 1 - i:len(xx) - 1 - i] for i in range(order)])
    coef = np.linalg.lstsq(a, xx[order:], rcond=None)[0]
    s = np.log(np.roots(np.concatenate([[1.0], -coef])).astype(complex)) / dt
    s = [q for q in s if 2.0 < q.imag < 4.5]
    q = min(s, key=lambda q: -q.real / abs(q))
    return 2 * math.pi / q.imag, -q.real / abs(q)


def test_controller_a_predicts_the_sims_free_swing():
    """Controller A (no swing feedback): predicted 1.926 s, zeta 0.124; the nonlinear sim swings at 1.914 s,
    zeta 0.122 (AR(6)). Faster than the fixed-pivot pendulum of eq. (3.20), 2.057 s: the quadrotor moves."""
    m = closed_loop_mode(V, "A")
    t_sim, z_sim = _decay_mode("A")
    assert m.period_s == pytest.approx(t_sim, rel=0.02)
    assert m.zeta == pytest.approx(z_sim, abs=0.02)
    assert m.period_s < V.swing_period_s


def test_controller_c_damps_its_mode():
    """Controller C at rest feeds the swing back (eq. (3.33)): predicted 1.969 s, zeta 0.32; the sim's fits of its
    heavily damped decay spread over 1.88-2.09 s, zeta 0.29-0.30 (AR orders 4-8): within 5 % and 0.05."""
    m = closed_loop_mode(V, "C")
    t_sim, z_sim = _decay_mode("C")
    assert m.period_s == pytest.approx(t_sim, rel=0.05)
    assert m.zeta == pytest.approx(z_sim, abs=0.05)
    assert m.zeta > 2 * closed_loop_mode(V, "A").zeta


def test_delay_and_rate_move_the_mode_little_and_the_open_loop_is_the_free_pendulum():
    """The same model open loop: the two-body pendulum of a free quadrotor, omega^2 = g/l (1 + m_p/m_q)."""
    m0 = closed_loop_mode(V, "C")
    m2 = closed_loop_mode(V, "C", delay_ticks=2)
    assert abs(m2.period_s - m0.period_s) < 0.01 * m0.period_s
    l, mp, mq = V.pendulum_length_m, V.payload_mass_kg, V.quad_mass_kg
    w_free = math.sqrt(V.gravity_m_s2 / l * (1 + mp / mq))
    assert m0.pendulum_period_s == pytest.approx(2 * math.pi / w_free, rel=0.01)


def test_predictor_interpolates_the_linearisation():
    """The in-flight table equals closed_loop_mode at a pendulum between its grid points (within 0.5 %)."""
    pred = ClosedLoopPredictor(V, "C", n_points=9)
    length = 0.83
    period = 2 * math.pi * math.sqrt(length / V.gravity_m_s2)
    direct = closed_loop_mode(V, "C", pendulum_length_m=length)
    t_cl, z_cl = pred.mode(period)
    assert t_cl == pytest.approx(direct.period_s, rel=0.005)
    assert z_cl == pytest.approx(direct.zeta, abs=0.01)
    assert pred.shaper_period_s(period) == t_cl


def test_predictor_for_flight_output_levels():
    from companion.mavlink.flight_config import FlightConfig

    assert predictor_for_flight(FlightConfig(vehicle=V, output="setpoint")) is None
    p = predictor_for_flight(FlightConfig(vehicle=V, output="actuator", controller="C"))
    assert p.shaper_period_s(V.swing_period_s) == pytest.approx(closed_loop_mode(V, "C").period_s, rel=0.005)


def test_closed_loop_period_for_flight_is_the_predictors_point_and_none_at_setpoint_level():
    import types

    from companion.closed_loop_mode import ClosedLoopPredictor, closed_loop_period_for_flight
    from companion.params import VehicleParams

    v = VehicleParams.from_toml()
    cfg = types.SimpleNamespace(output="actuator", vehicle=v, controller="C", rate_hz=100.0, model_scale=0.9,
                                gains=None)
    t = closed_loop_period_for_flight(cfg)
    assert t == pytest.approx(ClosedLoopPredictor(v, "C").shaper_period_s(v.swing_period_s), rel=1e-3)
    assert t < v.swing_period_s                                           # C's loop swings faster than the pendulum
    longer = closed_loop_period_for_flight(cfg, 1.3 * v.swing_period_s)
    assert longer > 1.2 * t                                               # follows the pendulum it is given
    assert closed_loop_period_for_flight(types.SimpleNamespace(**{**vars(cfg), "output": "setpoint"})) is None
