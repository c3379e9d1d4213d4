"""Thesis sec. 4.3 acceptance: Sims 4-6 with Controllers C, D, E on the sec. 3.2 plant.

Every claim checked here is a finding of sec. 4.3 (or a constraint of sec. 4.2.2)
reproduced by ``sim_bridge.sim.scenario.simulate`` with the built-in scenarios.
About 10 s in total.
"""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.sim.scenario import Scenario, builtin_path, simulate

_RUNS: dict = {}


def _run(sim: str, ctrl: str, **options):
    key = (sim, ctrl, tuple(sorted(options.items())))
    if key not in _RUNS:
        sc = Scenario.from_toml(builtin_path(sim))
        res = simulate(sc, ctrl, controller_options=options or None)
        assert res.error is None, res.error
        _RUNS[key] = res
    return _RUNS[key]


def _mean_xy(res):
    return float(np.mean(res.history["xy_error_m"]))


def test_scenarios_match_section_4_3():
    """Sec. 4.3: Sim 4 holds with v_rel [-2,-1,0]; Sim 5 flies [6,0,0] -> [3,-4,0] at [-2,4,0] in 7 s
    (2EI), 10 s; Sim 6 adds v_rel [-2,-1,0]; no measurement noise."""
    s4, s5, s6 = (Scenario.from_toml(builtin_path(n)) for n in ("sim4", "sim5", "sim6"))
    assert s4.payload_relative_velocity_m_s == (-2.0, -1.0, 0.0) and s4.schedule is None
    for s in (s5, s6):
        m = s.schedule.maneuvers[0]
        assert s.quad_velocity_m_s == (6.0, 0.0, 0.0) and s.duration_s == 10.0
        assert (m.duration_s, tuple(m.position_m), tuple(m.velocity_m_s)) == (7.0, (3, -4, 0), (-2, 4, 0))
        assert s.schedule.shaper.kind == "2ei"
    assert s5.payload_relative_velocity_m_s == (0.0, 0.0, 0.0)
    assert s6.payload_relative_velocity_m_s == (-2.0, -1.0, 0.0)
    assert not (s4.noise_enabled or s5.noise_enabled or s6.noise_enabled)


def test_sim4_d_and_e_identical_and_c_damps_faster():
    """Sim 4 (Figs. 4.1-4.3): D and E have identical histories (no reference swing without motion);
    C damps the swing to +-3 deg sooner than D."""
    c, d, e = (_run("sim4", k) for k in "CDE")
    for col in d.history:
        assert np.array_equal(d.history[col], e.history[col], equal_nan=True), col
    assert c.metrics["time_to_damp_3deg_s"] < d.metrics["time_to_damp_3deg_s"]


def test_sim5_max_tracking_error_order():
    """Sim 5 (Fig. 4.6): maximum XY tracking error D < C < E."""
    c, d, e = (_run("sim5", k) for k in "CDE")
    assert d.metrics["max_xy_error_m"] < c.metrics["max_xy_error_m"] < e.metrics["max_xy_error_m"]


def test_sim6_mean_tracking_error_of_d_lowest():
    """Sim 6 (Fig. 4.10): mean XY tracking error of D below both C's and E's."""
    c, d, e = (_run("sim6", k) for k in "CDE")
    assert _mean_xy(d) < _mean_xy(c) and _mean_xy(d) < _mean_xy(e)


@pytest.mark.parametrize("sim", ["sim4", "sim5", "sim6"])
def test_mpc_motor_commands_respect_bounds_and_rate_limit(sim):
    """Eq. (4.21) and sec. 4.2.2: every commanded motor thrust of D and E is within
    [k_t Omega_min^2, k_t Omega_max^2] and changes by at most (f_max - f_min) dt / 1 s per step."""
    sc = Scenario.from_toml(builtin_path(sim))
    v = sc.vehicle()
    f_min, f_max = v.thrust_min_N, v.thrust_max_N
    du = (f_max - f_min) / sc.controller_rate_hz / 1.0
    for ctrl in "DE":
        h = _run(sim, ctrl).history
        f = np.column_stack([v.k_t_N_per_rpm2 * h[f"rpm_cmd_{i}"] ** 2 for i in range(4)])
        assert np.all(np.isfinite(f))
        assert f.min() >= f_min * (1 - 1e-12) and f.max() <= f_max * (1 + 1e-12)
        assert np.max(np.abs(np.diff(f, axis=0))) <= du * (1 + 1e-9)
        assert not np.any(h["held"])


def test_mpc_sinks_without_and_holds_altitude_with_the_integral():
    """Sec. 4.2.4: with the 0.9 weight mismatch and no integral action the MPC sinks slightly
    (NED z > 0); the optional altitude integral removes the offset."""
    plain = _run("sim4", "D").history["quad_z_m"]
    integ = _run("sim4", "D", altitude_integral=True).history["quad_z_m"]
    assert 0.05 < plain[-1] < 0.3
    assert abs(integ[-1]) < 0.25 * plain[-1]


def test_reproduce_ch4_covers_the_open_items():
    """Contract of `slungload reproduce ch4`: the studies cover N in {10,20,40} x M in {1,3,5} on Sims 5 and 6, the
    altitude integral, the motor-tau rate bound and Sim 3."""
    from tools.reproduce_ch4 import study_cases
    cases = study_cases()
    nm = {(c["sim"], c["options"]["horizon"], c["options"]["control_horizon"])
          for c in cases if c["study"] == "horizons"}
    assert nm == {(s, n, m) for s in ("sim5", "sim6") for n in (10, 20, 40) for m in (1, 3, 5)}
    assert {c["sim"] for c in cases if c["study"] == "altitude_integral"} == {"sim4", "sim5", "sim6"}
    assert len([c for c in cases if c["study"] == "motor_tau_rate"]) == 12
    assert {c["controller"] for c in cases if c["study"] == "sim3"} == {"C", "D", "E"}
