"""Gantry-crane payload model of thesis sec. 2.3.3, eqs. (2.53)-(2.54)."""
import collections
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_bridge.plant import gantry as G

Sample = collections.namedtuple("Sample", "position velocity acceleration")
L, GRAV = 0.5, 9.80
OMEGA = math.sqrt(GRAV / L)


def still(t):
    z = np.zeros(3)
    return Sample(z, z, z)


def test_thesis_period_of_the_half_metre_cable():
    """Sec. 2.3.3: l = 0.5 m, g = 9.80 gives omega = 4.427 rad/s, T_d = 1.4192 s (eqs. (2.55), (2.56))."""
    assert math.sqrt(G.THESIS_GRAVITY_M_S2 / G.THESIS_CABLE_LENGTH_M) == pytest.approx(4.427, abs=5e-4)
    assert 2 * math.pi * math.sqrt(G.THESIS_CABLE_LENGTH_M / G.THESIS_GRAVITY_M_S2) == pytest.approx(1.4192, abs=5e-5)


def test_payload_at_rest_under_a_stationary_gantry_stays_at_rest():
    """Equilibrium of eqs. (2.53)-(2.54): d = 0, ddot = 0, gantry at rest -> no motion, no swing."""
    for model in G.MODELS:
        r = G.simulate_gantry(still, 5.0, cable_length_m=L, g_m_s2=GRAV, model=model)
        assert np.max(np.abs(r.payload_position_m[:, :2])) == 0.0
        assert np.max(r.swing_angle_deg) == 0.0
        assert np.allclose(r.payload_position_m[:, 2], L)   # hangs l below the gantry (NED z down)


def test_constant_velocity_gantry_carries_a_hanging_payload_without_swing():
    """Galilean invariance: a gantry at constant velocity with the payload moving with it excites nothing."""
    v = np.array([-3.0, 2.0, 0.0])
    traj = lambda t: Sample(v * t, v, np.zeros(3))
    r = G.simulate_gantry(traj, 5.0, cable_length_m=L, g_m_s2=GRAV)
    assert np.max(r.swing_angle_deg) < 1e-9


def test_small_free_swing_is_the_linear_pendulum():
    """Small offsets: eqs. (2.53)-(2.54) reduce to xddot + omega^2 x = omega^2 xi, x(t) = x0 cos(omega t)."""
    x0, y0dot = 1e-4, 2e-4
    r = G.simulate_gantry(still, 10.0, cable_length_m=L, g_m_s2=GRAV,
                          initial_offset_m=(x0, 0.0), initial_offset_rate_m_s=(0.0, y0dot))
    t = r.t_s
    # amplitude 0.2 mrad: the cubic terms shift the phase by ~1e-7 rad over 10 s
    assert np.allclose(r.payload_position_m[:, 0], x0 * np.cos(OMEGA * t), atol=1e-6 * x0, rtol=0)
    assert np.allclose(r.payload_position_m[:, 1], y0dot / OMEGA * np.sin(OMEGA * t), atol=1e-6 * x0, rtol=0)


def test_small_gantry_motion_matches_the_driven_linear_pendulum():
    """Small gantry motion: payload follows the linear model xddot = omega^2 (xi - x) to second order."""
    amp = 2e-3   # 2 mm gantry excursion, swing ~0.1 deg

    def traj(t):
        w = 2.0
        return Sample(np.array([amp * (1 - math.cos(w * t)), 0.5 * amp * math.sin(w * t), 0.0]),
                      np.array([amp * w * math.sin(w * t), 0.5 * amp * w * math.cos(w * t), 0.0]),
                      np.array([amp * w * w * math.cos(w * t), -0.5 * amp * w * w * math.sin(w * t), 0.0]))

    r = G.simulate_gantry(traj, 8.0, cable_length_m=L, g_m_s2=GRAV)

    def lin(t, y):
        p = traj(t).position
        return [y[2], y[3], OMEGA ** 2 * (p[0] - y[0]), OMEGA ** 2 * (p[1] - y[1])]

    p0, v0 = traj(0.0).position, traj(0.0).velocity
    ref = solve_ivp(lin, (0, 8.0), [p0[0], p0[1], v0[0], v0[1]], t_eval=r.t_s, rtol=1e-11, atol=1e-13)
    err = np.max(np.abs(ref.y[:2].T - r.payload_position_m[:, :2]))
    swing = np.max(np.abs(ref.y[:2].T - r.gantry_position_m[:, :2]))
    assert err < 1e-4 * swing   # the neglected terms are O((d/l)^2) relative


def test_free_swing_conserves_the_models_energy():
    """Energy check: with the gantry at rest, eqs. (2.53)-(2.54) conserve their (expanded) Lagrangian's energy;
    the exact model conserves the exact pendulum energy. Swing here is ~15 deg, a coupled 2-D (conical) motion."""
    for model, energy in (("thesis", G.thesis_energy_per_mass), ("exact", G.exact_energy_per_mass)):
        r = G.simulate_gantry(still, 15.0, cable_length_m=L, g_m_s2=GRAV, model=model,
                              initial_offset_m=(0.12, 0.03), initial_offset_rate_m_s=(0.1, 0.5))
        e = energy(r.payload_position_m[:, :2], r.payload_velocity_m_s[:, :2], L, GRAV)
        assert np.ptp(e) < 1e-7 * e[0], model
        assert r.max_swing_deg() > 10.0


def test_thesis_model_is_the_third_order_expansion_of_the_exact_pendulum():
    """Eqs. (2.53)-(2.54) are the exact constrained pendulum to third order in d/l (horizontal gantry
    acceleration): their difference is O((d/l)^3) relative to the restoring term g d / l."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        eps = 10 ** rng.uniform(-3, -1.3)
        d = rng.normal(size=2) * eps * L
        dd = rng.normal(size=2) * eps * OMEGA * L
        ag = np.array([*rng.normal(size=2) * 5.0, 0.0])
        a_t = G.payload_acceleration(d, dd, ag, L, GRAV, "thesis")
        a_e = G.payload_acceleration(d, dd, ag, L, GRAV, "exact")
        scale = GRAV * np.linalg.norm(d) / L + 1e-300
        rel = np.linalg.norm(d) / L
        assert np.linalg.norm(a_t - a_e) / scale < 5 * rel ** 3 * (1 + np.linalg.norm(ag) / GRAV) + 1e-13


def test_vertical_gantry_acceleration_changes_the_swing_frequency_ned():
    """Eq. (2.53)'s -(x - xi) etaddot / l term, eta up: a gantry accelerating up (NED zddot < 0)
    stiffens the pendulum, omega_eff^2 = (g + etaddot) / l."""
    up = 2.0
    traj = lambda t: Sample(np.array([0, 0, -0.5 * up * t * t]), np.array([0, 0, -up * t]), np.array([0, 0, -up]))
    x0 = 1e-3
    r = G.simulate_gantry(traj, 5.0, cable_length_m=L, g_m_s2=GRAV, initial_offset_m=(x0, 0.0))
    w = math.sqrt((GRAV + up) / L)
    assert np.allclose(r.payload_position_m[:, 0], x0 * np.cos(w * r.t_s), atol=1e-8, rtol=0)


def test_bad_arguments_raise_value_errors_naming_them():
    """Contract: clear ValueError naming the argument."""
    with pytest.raises(ValueError, match="cable_length_m"):
        G.simulate_gantry(still, 1.0, cable_length_m=-1.0)
    with pytest.raises(ValueError, match="t_end_s"):
        G.simulate_gantry(still, -1.0)
    with pytest.raises(ValueError, match="model"):
        G.simulate_gantry(still, 1.0, model="rigid")
    with pytest.raises(ValueError, match="initial_offset_m"):
        G.simulate_gantry(still, 1.0, initial_offset_m=(np.nan, 0.0))
