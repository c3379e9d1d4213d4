"""Input-shaped trajectory generator: thesis sec. 2.3, eqs. (2.30)-(2.52), Algorithms 1 and 2."""
import math
import warnings

import numpy as np
import pytest

from companion.shaping import SHAPER_KINDS, make_shaper, residual_vibration
from companion.trajectory import (AggressivePlanWarning, TrajectorySample, plan,
                                  quintic_coefficients, shaped_boundary_conditions,
                                  unshaped_boundary_conditions)

T_D = 1.4192
KINDS = (None,) + SHAPER_KINDS
KEYS = ("position", "velocity", "acceleration")


def _piece_values(traj, k, u):
    """Position, velocity, acceleration of piece k at local time u, straight from its coefficients."""
    c = traj.piece_coefficients[k]
    p = sum(c[j] * u ** j for j in range(6))
    v = sum(j * c[j] * u ** (j - 1) for j in range(1, 6))
    a = sum(j * (j - 1) * c[j] * u ** (j - 2) for j in range(2, 6))
    return np.array([p, v, a])


def _random_state(rng):
    return {"position": rng.uniform(-100, 100, 3), "velocity": rng.uniform(-10, 10, 3),
            "acceleration": rng.uniform(-5, 5, 3)}


@pytest.mark.parametrize("kind,zeta,count", [(k, 0.0, 600) for k in KINDS] + [("zvd", 0.1, 200), ("2ei", 0.1, 200)])
def test_random_boundary_conditions_met_and_continuous(kind, zeta, count):
    """Acceptance: for 600 seeded random boundary states per shaper (5200 in all, including T_U <= T_S
    cases and two damped designs) the shaped trajectory meets start/end p, v, a to 1e-9 relative, lasts
    exactly T_F, and p, v, a are continuous at every impulse time t_i and at T_U + t_i (left vs right
    limits)."""
    rng = np.random.default_rng(20190 + (0 if kind is None else SHAPER_KINDS.index(kind) + 1) + int(100 * zeta))
    worst = 0.0
    for _ in range(count):
        period = rng.uniform(0.4, 3.0)
        shaper = None if kind is None else make_shaper(kind, period, zeta=zeta)
        t_s = 0.0 if shaper is None else shaper.duration
        duration = t_s + rng.uniform(0.3, 12.0)
        start, end = _random_state(rng), _random_state(rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AggressivePlanWarning)
            tr = plan(start, end, duration, shaper)
        assert tr.duration == duration
        assert tr.breakpoints_s[0] == 0.0 and tr.breakpoints_s[-1] == duration
        scale = np.array([1.0 + max(np.abs(start[k]).max(), np.abs(end[k]).max()) for k in KEYS])[:, None]
        want0 = np.array([start[k] for k in KEYS])
        wantf = np.array([end[k] for k in KEYS])
        b = tr.breakpoints_s
        m = len(b) - 1
        # start: first interior piece at its left end; end: last interior piece at its right end
        worst = max(worst, np.max(np.abs(_piece_values(tr, 1, 0.0) - want0) / scale))
        worst = max(worst, np.max(np.abs(_piece_values(tr, m, b[m] - tr.piece_origins_s[m]) - wantf) / scale))
        # continuity at every breakpoint (includes all t_i and T_U + t_i) and at 0 / T_F
        for k in range(0, m + 1):
            left = _piece_values(tr, k, b[k] - tr.piece_origins_s[k])
            right = _piece_values(tr, k + 1, b[k] - tr.piece_origins_s[k + 1])
            worst = max(worst, np.max(np.abs(left - right) / scale))
        # Algorithm 2 at the ends, and the literal convolution (2.24)/(2.26) at the ends
        for t, want in ((0.0, want0), (duration, wantf)):
            for smp in (tr.sample(t), tr.sample_convolution(t)):
                got = np.array([smp.position, smp.velocity, smp.acceleration])
                worst = max(worst, np.max(np.abs(got - want) / scale))
    print(f"worst relative boundary/continuity error {kind} zeta={zeta}: {worst:.2e}")
    assert worst <= 1e-9, worst


@pytest.mark.parametrize("kind", KINDS)
def test_piecewise_table_equals_literal_convolution(kind):
    """Algorithm 2's precomputed pieces equal sum_i A_i x_ex(t - t_i) of eqs. (2.24)-(2.27), (2.30)
    for all five derivatives, inside, before and after the maneuver."""
    rng = np.random.default_rng(7)
    shaper = None if kind is None else make_shaper(kind, T_D)
    tr = plan(_random_state(rng), _random_state(rng), 9.0, shaper)
    t = np.linspace(-3.0, 12.0, 3001)
    t = np.concatenate([t, tr.breakpoints_s])
    a, b = tr.sample(t), tr.sample_convolution(t)
    # jerk/snap may jump at breakpoints: there both sides are right-continuous, but rounding of
    # t - t_i may pick the other side, so those points are compared for p, v, a only
    near = np.min(np.abs(t[:, None] - tr.breakpoints_s[None, :]), axis=1) < 1e-9
    for name, x, y in zip(TrajectorySample._fields, a, b):
        assert x.shape == (t.size, 3)
        sel = slice(None) if name in KEYS else ~near
        assert np.max(np.abs(x[sel] - y[sel])) <= 1e-9 * (1 + np.max(np.abs(y))), name


def test_sample_shapes_and_scalar_array_agreement():
    """Interface: (3,) for scalar t, t.shape + (3,) for arrays; scalar and array paths agree."""
    tr = plan(([0, 0, 0], [1, 2, 0], [0, 0, 0]), ([5, -3, 1], [0, 0, 0], [0, 0, 0]), 6.0,
              make_shaper("zvd", 1.0))
    s = tr.sample(2.5)
    assert isinstance(s, TrajectorySample)
    assert all(x.shape == (3,) for x in s)
    arr = tr.sample(np.array([2.5, 3.0]))
    assert all(x.shape == (2, 3) for x in arr)
    assert all(np.allclose(x[0], y, atol=1e-13) for x, y in zip(arr, s))
    # a TrajectorySample (e.g. the current reference) or an (p, v, a) array is a valid start state
    again = plan(s, ([5, -3, 1], [0, 0, 0], [0, 0, 0]), 3.0, make_shaper("zv", 1.0))
    assert np.allclose(again.sample(0.0).velocity, s.velocity, atol=1e-12)
    again = plan(np.array([s.position, s.velocity, s.acceleration]), {"position": [5, -3, 1]}, 3.0)
    assert np.allclose(again.sample(0.0).acceleration, s.acceleration, atol=1e-12)
    grid = tr.sample(np.zeros((2, 4)))
    assert grid.position.shape == (2, 4, 3)
    assert tr(2.5).position.tolist() == s.position.tolist()


def test_derivatives_are_consistent():
    """Velocity, acceleration, jerk and snap are the time derivatives of position (central
    differences away from the breakpoints, where jerk may jump)."""
    rng = np.random.default_rng(3)
    tr = plan(_random_state(rng), _random_state(rng), 8.0, make_shaper("2ei", T_D))
    h = 1e-5
    for t in np.linspace(0.05, 7.95, 37):
        if np.min(np.abs(tr.breakpoints_s - t)) < 1e-3:
            continue
        s0, sp, sm = tr.sample(t), tr.sample(t + h), tr.sample(t - h)
        for lower, upper in ((0, 1), (1, 2), (2, 3), (3, 4)):
            fd = (sp[lower] - sm[lower]) / (2 * h)
            assert np.allclose(fd, s0[upper], rtol=1e-5, atol=1e-4 * (1 + np.abs(s0[upper]).max()))


def test_extension_velocity_typo_of_eq_2_30_corrected():
    """Eq. (2.30) prints xdot_ex = xdot_U (t - T_U) + xddot_U (t - T_U) for t > T_U; the derivative
    of its position extension is xdot_U + xddot_U (t - T_U). The corrected form is implemented, the
    printed one would violate d/dt position = velocity."""
    tr = plan({"position": [0, 0, 0], "velocity": [1, 0, 0]},
              {"position": [10, 2, 0], "velocity": [2, -1, 0.5], "acceleration": [0.3, 0.2, -0.1]},
              7.0, make_shaper("zv", T_D))
    t_u = tr.unshaped_duration_s
    xu, vu, au = (tr.unshaped_end[k] for k in KEYS)
    for t in (t_u + 0.1, t_u + 2.0, t_u + 5.0):   # (d = 1 s would coincide)
        s = tr.sample_unshaped(t)
        d = t - t_u
        assert np.allclose(s.velocity, vu + au * d, atol=1e-12)
        assert np.allclose(s.position, xu + vu * d + 0.5 * au * d * d, atol=1e-12)
        printed = vu * d + au * d
        assert not np.allclose(printed, s.velocity)
        h = 1e-6
        fd = (tr.sample_unshaped(t + h).position - tr.sample_unshaped(t - h).position) / (2 * h)
        assert np.allclose(fd, s.velocity, atol=1e-6)
        assert np.all(s.jerk == 0) and np.all(s.snap == 0)
    # before 0 the extension is x0 + v0 t + a0 t^2 / 2 (eq. (2.30))
    x0, v0, a0 = (tr.unshaped_start[k] for k in KEYS)
    s = tr.sample_unshaped(-0.7)
    assert np.allclose(s.position, x0 - 0.7 * v0 + 0.5 * a0 * 0.49, atol=1e-12)
    assert np.allclose(s.velocity, v0 - 0.7 * a0, atol=1e-12)


def test_shaped_trajectory_continues_beyond_its_ends():
    """The scheduler samples outside [0, T_F]: there the trajectory is its end state propagated with
    constant acceleration (a consequence of eq. (2.30)), jerk and snap are zero."""
    end = {"position": [3, 7, 0], "velocity": [-3, 0, 0], "acceleration": [0, 0, 0]}
    start = {"position": [0, 0, 0], "velocity": [6, 0, 0], "acceleration": [0.5, 0, 0]}
    tr = plan(start, end, 7.0, make_shaper("2ei", T_D))   # thesis Simulation 2 (sec. 3.3) u-turn
    for dt in (0.0, 0.5, 3.0):
        s = tr.sample(7.0 + dt)
        assert np.allclose(s.position, np.array(end["position"]) + dt * np.array(end["velocity"]), atol=1e-9)
        assert np.allclose(s.velocity, end["velocity"], atol=1e-9)
        assert np.all(s.jerk == 0)
        b = tr.sample(-dt)
        p0 = np.array(start["position"]) - dt * np.array(start["velocity"]) + 0.5 * dt * dt * np.array(start["acceleration"])
        assert np.allclose(b.position, p0, atol=1e-9)
        assert np.allclose(b.acceleration, start["acceleration"], atol=1e-12)


def test_mapping_matches_printed_two_and_four_impulse_forms():
    """The n-impulse mapping reproduces eqs. (2.32)-(2.37) for ZV and (2.39)-(2.44) for 2EI, and
    the inverse used by Algorithm 1 undoes it."""
    rng = np.random.default_rng(11)
    x0, v0, a0, xu, vu, au = rng.normal(size=(6, 3))
    zv = make_shaper("zv", T_D, zeta=0.05)
    (a1, a2), (_, t2) = zv.amplitudes, zv.times
    got = shaped_boundary_conditions(zv.amplitudes, zv.times, x0, v0, a0, xu, vu, au)
    want = (x0 + a2 * (-v0 * t2 + 0.5 * a0 * t2 ** 2), v0 - a2 * a0 * t2, a0,
            xu + a1 * (vu * t2 + 0.5 * au * t2 ** 2), vu + a1 * au * t2, au)
    assert all(np.allclose(g, w, atol=1e-13) for g, w in zip(got, want))
    ei = make_shaper("2ei", T_D)
    A1, A2, A3, A4 = ei.amplitudes
    _, t2, t3, t4 = ei.times
    got = shaped_boundary_conditions(ei.amplitudes, ei.times, x0, v0, a0, xu, vu, au)
    want = (x0 + sum(A * (-v0 * t + 0.5 * a0 * t * t) for A, t in ((A2, t2), (A3, t3), (A4, t4))),
            v0 - a0 * (A2 * t2 + A3 * t3 + A4 * t4), a0,
            A1 * (vu * t4 + 0.5 * au * t4 ** 2) + A2 * (vu * (t4 - t2) + 0.5 * au * (t4 - t2) ** 2)
            + A3 * (vu * (t4 - t3) + 0.5 * au * (t4 - t3) ** 2) + xu,
            vu + A1 * au * t4 + A2 * au * (t4 - t2) + A3 * au * (t4 - t3), au)
    assert all(np.allclose(g, w, atol=1e-13) for g, w in zip(got, want))
    back = unshaped_boundary_conditions(ei.amplitudes, ei.times, *got)
    assert all(np.allclose(g, w, atol=1e-13) for g, w in zip(back, (x0, v0, a0, xu, vu, au)))


def test_quintic_closed_form_inverse_eq_2_52():
    """Eq. (2.52) is the inverse of the matrix of eq. (2.51) (determinant -T_U^9/8640) and the
    quintic (2.45) meets its boundary conditions."""
    for t in (0.3, 1.0, 7.5):
        m = np.array([[t ** 5 / 120, t ** 4 / 24, t ** 3 / 6], [t ** 4 / 24, t ** 3 / 6, t ** 2 / 2],
                      [t ** 3 / 6, t ** 2 / 2, t]])
        inv = np.array([[720, -360 * t, 60 * t ** 2], [-360 * t, 168 * t ** 2, -24 * t ** 3],
                        [60 * t ** 2, -24 * t ** 3, 3 * t ** 4]]) / t ** 5
        assert np.allclose(inv @ m, np.eye(3), atol=1e-9)
        assert np.linalg.det(m) == pytest.approx(-t ** 9 / 8640, rel=1e-9)
    x0, v0, a0, xu, vu, au, t = 1.0, -2.0, 0.5, 4.0, 1.0, -0.3, 2.5
    al, be, ga = quintic_coefficients(x0, v0, a0, xu, vu, au, t)
    assert al / 120 * t ** 5 + be / 24 * t ** 4 + ga / 6 * t ** 3 + a0 / 2 * t ** 2 + v0 * t + x0 == pytest.approx(xu)
    assert al / 24 * t ** 4 + be / 6 * t ** 3 + ga / 2 * t ** 2 + a0 * t + v0 == pytest.approx(vu)
    assert al / 6 * t ** 3 + be / 2 * t ** 2 + ga * t + a0 == pytest.approx(au)


def test_unshaped_baseline_is_one_quintic_over_the_full_duration():
    """Sec. 2.3.3: the fair baseline is a single quintic lasting the whole T_F (no shaper)."""
    start = {"position": [0, 0, 0], "velocity": [-3, 0, 0]}
    end = {"position": [20, -15, 0], "velocity": [-2, 3, 0]}
    tr = plan(start, end, 10.0)
    assert tr.shaper is None and tr.unshaped_duration_s == 10.0 and tr.shaper_duration_s == 0.0
    assert tr.breakpoints_s.tolist() == [0.0, 10.0]
    assert tr.warnings == []
    t = np.linspace(0, 10, 11)
    s = tr.sample(t)
    al, be, ga = tr.alpha, tr.beta, tr.gamma
    tt = t[:, None]
    quintic = al / 120 * tt ** 5 + be / 24 * tt ** 4 + ga / 6 * tt ** 3 + np.array([-3.0, 0, 0]) * tt
    assert np.allclose(s.position, quintic, atol=1e-10)


def test_rest_to_rest_recovers_eqs_2_28_2_29():
    """Rest to rest: the unshaped and shaped boundary conditions coincide (eqs. (2.28)-(2.29))."""
    tr = plan({"position": [0, 0, 0]}, {"position": [20, 0, 0]}, 5.0, make_shaper("2ei", T_D))
    assert np.allclose(tr.unshaped_start["position"], 0) and np.allclose(tr.unshaped_end["position"], [20, 0, 0])
    assert np.allclose(tr.unshaped_start["velocity"], 0) and np.allclose(tr.unshaped_end["velocity"], 0)


@pytest.mark.parametrize("kind", ["zv", "zvd", "2ei", "3ei"])
def test_shaping_scales_residual_swing_by_prv(kind):
    """Linear pendulum theta'' + w^2 theta = -x''(t)/l: with a compactly supported acceleration the
    residual swing amplitude after the maneuver is |int x''(t) e^{-i w t} dt| / (w l). Shaping
    multiplies it by exactly PRV(w) of eq. (2.3) -- zero at the design frequency for ZV/ZVD/2EI."""
    shaper = make_shaper(kind, T_D)
    tr = plan({"position": [0, 0, 0], "velocity": [3, 0, 0]},
              {"position": [25, 4, 0], "velocity": [-1, 2, 0]}, 9.0, shaper)
    t = np.linspace(-0.5, 9.5, 200001)
    for ratio in (1.0, 0.85, 1.2):
        w = ratio * shaper.design_omega_rad_s
        z_shaped = np.trapezoid(tr.sample(t).acceleration * np.exp(-1j * w * t)[:, None], t, axis=0)
        z_ex = np.trapezoid(tr.sample_unshaped(t).acceleration * np.exp(-1j * w * t)[:, None], t, axis=0)
        prv = float(residual_vibration(shaper, w))
        assert np.allclose(np.abs(z_shaped), prv * np.abs(z_ex), atol=2e-6 * np.abs(z_ex).max())


def test_aggressive_plan_warns_but_works():
    """Sec. 2.3: T_U <= T_S still yields a valid plan but carries a warning."""
    shaper = make_shaper("2ei", T_D)
    with pytest.warns(AggressivePlanWarning, match="T_U"):
        tr = plan({"position": [0, 0, 0]}, {"position": [5, 0, 0]}, 3.0, shaper)
    assert tr.warnings and "T_U" in tr.warnings[0]
    assert np.allclose(tr.sample(3.0).position, [5, 0, 0], atol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert plan({"position": [0, 0, 0]}, {"position": [5, 0, 0]}, 4.5, shaper).warnings == []


def test_bad_input_raises_value_error_naming_argument():
    """Bad input (Algs. 1, 2): negative/zero/NaN duration, unknown shaper, NaN/inf state, wrong shapes."""
    ok = {"position": [0, 0, 0]}
    with pytest.raises(ValueError, match="duration_s"):
        plan(ok, ok, -1.0)
    with pytest.raises(ValueError, match="duration_s"):
        plan(ok, ok, 0.0)
    with pytest.raises(ValueError, match="duration_s"):
        plan(ok, ok, float("nan"))
    with pytest.raises(ValueError, match="duration_s"):
        plan(ok, ok, 1.0, make_shaper("2ei", T_D))     # shorter than T_S
    with pytest.raises(ValueError, match="shaper"):
        plan(ok, ok, 5.0, "zv")
    with pytest.raises(ValueError, match=r"start\['velocity'\]"):
        plan({"position": [0, 0, 0], "velocity": [0, float("nan"), 0]}, ok, 5.0)
    with pytest.raises(ValueError, match=r"end\['position'\]"):
        plan(ok, {"position": [0, math.inf, 0]}, 5.0)
    with pytest.raises(ValueError, match=r"start\['position'\]"):
        plan({"position": [0, 0]}, ok, 5.0)
    with pytest.raises(ValueError, match="end"):
        plan(ok, ([0, 0, 0], [0, 0, 0]), 5.0)
    with pytest.raises(ValueError, match="start"):
        plan({"positon": [0, 0, 0]}, ok, 5.0)
    with pytest.raises(ValueError, match="t must be finite"):
        plan(ok, ok, 5.0).sample(float("nan"))


# ---- added for the mutation report (docs/testing.md)
def test_unshaped_derivatives_are_consistent_and_match_its_boundary_states():
    """sample_unshaped (the quintic (2.45)-(2.47) with its (2.30) extensions): every derivative is the
    central difference of the one before it on [0, T_U] and beyond, and the ends are the boundary states."""
    rng = np.random.default_rng(5)
    start, end = _random_state(rng), _random_state(rng)
    tr = plan(start, end, 8.0, make_shaper("zv", T_D))
    t_u = tr.unshaped_duration_s
    h = 1e-5
    for t in np.concatenate([np.linspace(0.05, t_u - 0.05, 23), [-0.5, t_u + 0.7]]):
        s0, sp, sm = tr.sample_unshaped(t), tr.sample_unshaped(t + h), tr.sample_unshaped(t - h)
        for lower, upper in ((0, 1), (1, 2), (2, 3), (3, 4)):
            fd = (sp[lower] - sm[lower]) / (2 * h)
            assert np.allclose(fd, s0[upper], rtol=1e-5, atol=1e-4 * (1 + np.abs(s0[upper]).max())), (t, upper)
    for t, state in ((0.0, tr.unshaped_start), (t_u, tr.unshaped_end)):
        s = tr.sample_unshaped(t)
        for i, key in enumerate(("position", "velocity", "acceleration")):
            np.testing.assert_allclose(s[i], state[key], atol=1e-9)
