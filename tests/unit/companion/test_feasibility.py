"""Input feasibility of shaped trajectories (thesis sec. 2.3.2, in the manner of Mueller et al. 2015)."""
import warnings

import numpy as np
import pytest

from companion.feasibility import FeasibilityResult, check_feasibility, thrust_and_body_rate
from companion.shaping import make_shaper
from companion.trajectory import AggressivePlanWarning, plan

T_D = 1.4192
G = 9.81


def _dense(tr, n=40001):
    t = np.linspace(0.0, tr.duration, n)
    s = tr.sample(t)
    f, w = thrust_and_body_rate(s.acceleration, s.jerk, G)
    return t, f, w


def _nonrest():
    """The non-rest-to-rest maneuver of sec. 2.3.3 (Fig. 2.9) with the two-hump EI shaper."""
    return plan({"position": [0, 0, 0], "velocity": [-3, 0, 0]},
                {"position": [20, -15, 0], "velocity": [-2, 3, 0]}, 10.0, make_shaper("2ei", T_D))


def test_thrust_and_body_rate_at_hover_and_in_a_tilt():
    """Hover needs f = g and no rate; ||omega_xy|| = ||j_perp|| / f is the tilt rate of the thrust axis."""
    f, w = thrust_and_body_rate([0, 0, 0], [0, 0, 0], G)
    assert f == pytest.approx(G) and w == 0.0
    f, w = thrust_and_body_rate([[1.0, 0, 0]], [[2.0, 0, 0]], G)
    # thrust direction angle theta = atan(a_x / g), theta_dot = j g / (g^2 + a^2) = j_perp / f
    assert f[0] == pytest.approx(np.hypot(1.0, G))
    assert w[0] == pytest.approx(2.0 * G / (G * G + 1.0))


def test_gentle_plan_is_feasible_and_truly_within_bounds():
    """A gentle maneuver (sec. 2.3.3) is proven feasible without splitting; dense sampling agrees."""
    tr = _nonrest()
    r = check_feasibility(tr, thrust_min_m_s2=5.0, thrust_max_m_s2=20.0, body_rate_max_rad_s=3.0, g=G)
    assert isinstance(r, FeasibilityResult)
    assert r.status == "feasible" and r.feasible and r.t_s is None
    assert r.sections_checked == len(tr.breakpoints_s) - 1
    _, f, w = _dense(tr)
    assert f.min() >= 5.0 and f.max() <= 20.0 and w.max() <= 3.0


def test_aggressive_plans_are_infeasible_with_the_reason():
    """A 20 m rest-to-rest hop in 1.2 s needs more thrust than 20 m/s^2; a 6 m drop in 1.6 s needs less
    than 6 m/s^2 (NED z down) but at most 30 m/s^2; a tight body-rate bound is violated by the sec. 2.3.3 maneuver. Each
    reported time is a genuine violation."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AggressivePlanWarning)
        hop = plan({"position": [0, 0, 0]}, {"position": [20, 0, 0]}, 1.2, make_shaper("zv", T_D))
    r = check_feasibility(hop, 6.0, 20.0, 1e4, g=G)
    assert r.status == "infeasible" and "thrust_max_m_s2" in r.reason
    s = hop.sample(r.t_s)
    assert thrust_and_body_rate(s.acceleration, s.jerk, G)[0] > 20.0

    drop = plan({"position": [0, 0, 0]}, {"position": [0, 0, 6.0]}, 1.6)
    r = check_feasibility(drop, 6.0, 30.0, 1e4, g=G)
    assert r.status == "infeasible" and "thrust_min_m_s2" in r.reason
    s = drop.sample(r.t_s)
    assert thrust_and_body_rate(s.acceleration, s.jerk, G)[0] < 6.0

    r = check_feasibility(_nonrest(), 5.0, 20.0, 0.3, g=G)
    assert r.status == "infeasible" and "body_rate_max_rad_s" in r.reason
    s = _nonrest().sample(r.t_s)
    assert thrust_and_body_rate(s.acceleration, s.jerk, G)[1] > 0.3


def test_near_the_bound_splitting_resolves_or_reports_indeterminable():
    """Mueller's recursion: with f_max 0.1 % above the true peak the box test fails on whole pieces but
    halving proves feasibility; 1e-6 above the peak it cannot decide within 0.02 s sections
    (indeterminable) but can with finer sections."""
    tr = _nonrest()
    _, f, _ = _dense(tr, 400001)
    peak = f.max()
    r = check_feasibility(tr, 5.0, peak * 1.001, 3.0, g=G)
    assert r.status == "feasible" and r.sections_checked > len(tr.breakpoints_s) - 1
    r = check_feasibility(tr, 5.0, peak * (1 + 1e-6), 3.0, g=G, min_interval_s=0.02)
    assert r.status == "indeterminable" and "thrust_max_m_s2" in r.reason and r.t_s is not None
    r = check_feasibility(tr, 5.0, peak * (1 + 1e-6), 3.0, g=G, min_interval_s=1e-4)
    assert r.status == "feasible"
    r = check_feasibility(tr, 5.0, peak * (1 - 1e-4), 3.0, g=G)
    assert r.status == "infeasible"


def test_results_are_sound_on_random_plans():
    """Soundness over 150 seeded random plans: 'feasible' never hides a violation seen by dense
    sampling, 'infeasible' always points at a real violation."""
    rng = np.random.default_rng(42)
    kinds = [None, "zv", "zvd", "ei", "2ei", "3ei"]
    seen = set()
    for n in range(150):
        kind = kinds[n % len(kinds)]
        shaper = None if kind is None else make_shaper(kind, rng.uniform(0.8, 2.0))
        dur = (0.0 if shaper is None else shaper.duration) + rng.uniform(1.0, 6.0)
        start = {"position": [0, 0, 0], "velocity": rng.uniform(-4, 4, 3), "acceleration": rng.uniform(-2, 2, 3)}
        end = {"position": rng.uniform(-15, 15, 3), "velocity": rng.uniform(-4, 4, 3)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AggressivePlanWarning)
            tr = plan(start, end, dur, shaper)
        r = check_feasibility(tr, 4.0, 18.0, 2.0, g=G)
        seen.add(r.status)
        _, f, w = _dense(tr, 8001)
        if r.status == "feasible":
            assert f.min() >= 4.0 - 1e-9 and f.max() <= 18.0 + 1e-9 and w.max() <= 2.0 + 1e-9
        elif r.status == "infeasible":
            # jerk (hence the body rate) may jump at a breakpoint: either one-sided value counts
            for t in (r.t_s, r.t_s - 1e-9):
                s = tr.sample(t)
                ff, ww = thrust_and_body_rate(s.acceleration, s.jerk, G)
                if ff > 18.0 or ff < 4.0 or ww > 2.0:
                    break
            else:
                raise AssertionError(f"no violation at the reported time: {r}")
    assert {"feasible", "infeasible"} <= seen


def test_min_thrust_is_not_preserved_by_the_convex_combination():
    """Sec. 2.3.2 argues that feasibility of x_ex implies feasibility of the shaped trajectory. That holds
    for f <= f_max (a convex set, Jensen) but not for f >= f_min: here x_ex keeps f >= 9.6 m/s^2 over its
    whole extended window while the ZV-shaped trajectory dips below 9.0 -- so the shaped pieces must be
    checked themselves, which check_feasibility does."""
    shaper = make_shaper("zv", T_D)
    tr = plan({"position": [0, 0, 0], "velocity": [1.4, 0.1, -1.0], "acceleration": [2.8, -2.9, 0.0]},
              {"position": [-1.4, -4.8, 0.8], "velocity": [-1.6, 0.7, -0.7]}, 2.2, shaper)
    _, f_shaped, _ = _dense(tr)
    tu = np.linspace(-shaper.duration, tr.unshaped_duration_s + shaper.duration, 40001)
    ex = tr.sample_unshaped(tu)
    f_ex, _ = thrust_and_body_rate(ex.acceleration, ex.jerk, G)
    assert f_ex.min() > 9.6 and f_shaped.min() < 9.0
    assert f_shaped.max() <= f_ex.max() + 1e-9          # the max-thrust bound is preserved
    r = check_feasibility(tr, 9.3, 30.0, 20.0, g=G)
    assert r.status == "infeasible" and "thrust_min_m_s2" in r.reason


def test_bad_arguments():
    """Invalid bounds raise ValueError naming the argument."""
    tr = _nonrest()
    with pytest.raises(ValueError, match="thrust_max_m_s2"):
        check_feasibility(tr, 10.0, 5.0, 3.0)
    with pytest.raises(ValueError, match="body_rate_max_rad_s"):
        check_feasibility(tr, 1.0, 5.0, 0.0)
    with pytest.raises(ValueError, match="thrust_min_m_s2"):
        check_feasibility(tr, float("nan"), 5.0, 1.0)
    with pytest.raises(ValueError, match="min_interval_s"):
        check_feasibility(tr, 1.0, 25.0, 1.0, min_interval_s=-1)
    with pytest.raises(ValueError, match="traj"):
        check_feasibility(object(), 1.0, 25.0, 1.0)


def test_result_names_the_bound_and_the_value():
    """The infeasible result carries the violated bound and the value (used by the pre-flight report)."""
    tr = _nonrest()
    r = check_feasibility(tr, 5.0, 20.0, 0.3, g=G)
    assert r.bound == "body_rate_max_rad_s" and r.value > 0.3
    ok = check_feasibility(tr, 0.0, 1e3, 1e3, g=G)
    assert ok.feasible and ok.bound is None and ok.value is None
