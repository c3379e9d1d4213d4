"""In-flight swing-frequency estimation (beyond the thesis): model (E1) by RLS on state-variable-filtered signals.

Claims checked: the estimate of a pendulum's natural frequency converges to eq. (2.56)/(3.20) (point mass) or
the lower root of eq. (2.73) (rigid body, eq. (2.76)) within 2 % two swing periods after a disturbance, from a
30 % wrong prior, with the sim's measurement noise (sec. 3.4.3), in closed loop with the plant.
"""
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from companion.estimation.swing_frequency import SwingFrequencyEstimator
from companion.trajectory import plan
from sim_bridge.plant.gantry import simulate_gantry


@pytest.mark.parametrize("length_m", [0.3, 1.0, 3.0])
def test_exact_pendulum_on_a_gantry_converges_even_at_large_swing(length_m):
    """The exact gantry pendulum (eqs. 2.53-2.54 unexpanded) swings up to 52 deg after an unshaped move;
    keeping sin(theta) in (E1) recovers the small-amplitude frequency sqrt(g/l) / 2 pi within 0.5 %."""
    rng = np.random.default_rng(7)
    traj = plan({"position": [0.0, 0.0, 0.0]}, {"position": [8.0, 0.0, 0.0]}, 4.0, None)
    omega = math.sqrt(9.8 / length_m)
    period = 2.0 * math.pi / omega
    res = simulate_gantry(traj, 4.0 + 3.0 * period, cable_length_m=length_m, model="exact", sample_dt_s=0.01)
    est = SwingFrequencyEstimator(2.0 * math.pi * math.sqrt(1.0 / 9.8), g=9.8)   # prior: a 1 m cable
    rel = res.payload_position_m - res.gantry_position_m
    for k, t in enumerate(res.t_s):
        e = est.update(t, rel[k] + rng.normal(0.0, 0.0016, 3), res.gantry_velocity_m_s[k])
    assert e.frequency_hz == pytest.approx(omega / (2.0 * math.pi), rel=0.005)
    assert e.confident
    assert e.cable_length_m == pytest.approx(length_m, rel=0.01)


def test_no_data_means_the_prior_and_no_confidence():
    est = SwingFrequencyEstimator(2.0)
    e = est.estimate()
    assert e.period_s == pytest.approx(2.0) and not e.confident and e.samples == 0
    e = est.update(0.0, [np.nan, 0.0, 1.0], [0.0, 0.0, 0.0])      # dropout: ignored
    assert e.samples == 0


def test_unknown_keywords_and_bad_values_raise():
    with pytest.raises(TypeError):
        SwingFrequencyEstimator(2.0, lambda_rad_s=3.0)
    with pytest.raises(ValueError, match="initial_period_s"):
        SwingFrequencyEstimator(0.0)


@pytest.mark.slow
@pytest.mark.parametrize("length_m,mass_kg,rigid", [(0.3, 0.4, False), (3.0, 1.5, False), (1.0, 0.8, True)])
def test_closed_loop_estimate_within_2_percent_after_two_periods(length_m, mass_kg, rigid):
    """Sim-1 disturbance (payload kicked at 1.5 m/s) on the full plant of eqs. (3.5)-(3.19), Controller A
    holding position; the payload estimate carries the sim's noise."""
    from tools.swing_frequency_table import Case, run_case

    with tempfile.TemporaryDirectory() as tmp:
        row = run_case(Case(length_m, mass_kg, rigid, "A"), Path(tmp))
    assert row["stable"]
    assert abs(row["error_after_two_periods"]) < 0.02
    assert row["confident_after_two_periods"]


# ---- added for the mutation report (docs/testing.md): each pins a survivor of tools/mutation.py
def test_filter_is_unit_dc_gain_triple_pole_and_level_payload_is_skipped():
    """F(s) = lambda^3 / (s + lambda)^3: triple pole at -lambda, DC gain 1 (the filters start at steady
    state on that assumption). A payload level with the quadrotor (r_d = 0) is not 'below' and is skipped;
    min_periods = 0 is allowed."""
    from companion.estimation.swing_frequency import SwingFrequencyEstimator
    est = SwingFrequencyEstimator(2.0, filter_rad_s=20.0, min_periods=0.0)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(est._a).real), [-20.0] * 3, rtol=1e-4)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(est._a).imag), 0.0, atol=1e-2)
    np.testing.assert_allclose(-np.linalg.solve(est._a, est._b), [1.0, 0.0, 0.0], atol=1e-12)
    ref = SwingFrequencyEstimator(2.0, filter_rad_s=20.0, min_periods=0.0)
    est.update(0.0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])              # level: skipped
    for k in range(1, 200):
        t = 0.01 * k
        r = [0.3 * math.sin(math.pi * t), 0.1 * math.cos(math.pi * t), 1.0]
        a, b = est.update(t, r, [0.0, 0.0, 0.0]), ref.update(t, r, [0.0, 0.0, 0.0])
    assert a == b and a.samples == b.samples > 0


def test_estimate_falls_back_to_the_prior_and_clamps_damping():
    """A non-positive omega^2 estimate reports the prior frequency 1 / T0; zeta is clamped to [0, 0.99];
    the residual variance divides by max(weight - 2, 1)."""
    from companion.estimation.swing_frequency import SwingFrequencyEstimator
    est = SwingFrequencyEstimator(2.0)
    est._theta = np.array([-1.0, 0.0])
    assert est.estimate().frequency_hz == pytest.approx(0.5, rel=1e-12)
    w = 3.0
    est._theta = np.array([w * w, 2.0 * 1.5 * w])                  # zeta 1.5: clamped
    assert est.estimate().damping_ratio == 0.99
    est._theta = np.array([w * w, 0.0])
    est._weight, est._resid_ss, est._p = 2.5, 4.0, np.diag([9.0, 1.0])
    assert est.estimate().relative_std == pytest.approx(0.5 * math.sqrt(9.0 * 4.0 / 1.0) / (w * w), rel=1e-12)
