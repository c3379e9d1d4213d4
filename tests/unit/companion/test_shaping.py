"""Input shapers and residual vibration: thesis sec. 2.2.1, eqs. (2.3)-(2.12)."""
import math

import numpy as np
import pytest

from companion.shaping import (SHAPER_KINDS, damping_factor, insensitivity_width, make_shaper,
                               prv_vs_damping, prv_vs_frequency_ratio, residual_vibration)

T_D = 1.4192  # thesis sec. 2.3.3, l = 0.5 m

# Acceptance widths in omega/omega_IS at zeta = 0, V = 0.05 (Singhose et al. 1997; thesis sec. 2.1)
EXPECTED_WIDTH = {"zv": 0.064, "zvd": 0.287, "zvdd": 0.480, "ei": 0.399, "2ei": 0.725, "3ei": 0.964}


@pytest.mark.parametrize("kind", SHAPER_KINDS)
def test_amplitudes_normalised_positive_and_times_start_at_zero(kind):
    """Sec. 2.2: impulses sum to one (the shaped command never exceeds the original), t_1 = 0."""
    for zeta in ((0.0, 0.05, 0.3) if kind.startswith("zv") else (0.0, 0.05, 0.2)):
        s = make_shaper(kind, T_D, zeta=zeta)
        assert abs(s.amplitudes.sum() - 1.0) <= 1e-12
        assert np.all(s.amplitudes > 0)
        assert s.times[0] == 0.0
        assert np.all(np.diff(s.times) > 0)
        assert s.duration == s.times[-1]
        assert len(s.amplitudes) == len(s.times)


def test_shaper_durations_and_impulse_counts():
    """Eqs. (2.7)-(2.11): ZV lasts T_d/2 (2 impulses) ... 3EI lasts 2 T_d (5 impulses)."""
    expect = {"zv": (2, 0.5), "zvd": (3, 1.0), "zvdd": (4, 1.5), "zvddd": (5, 2.0),
              "ei": (3, 1.0), "2ei": (4, 1.5), "3ei": (5, 2.0)}
    for kind, (n, frac) in expect.items():
        s = make_shaper(kind.upper(), T_D)   # case-insensitive
        assert s.kind == kind
        assert s.n_impulses == n
        assert s.duration == pytest.approx(frac * T_D, rel=1e-15)
    # sec. 2.3.3: T_S = 0.7096 s (ZV) and 2.1288 s (2EI) for T_d = 1.4192 s
    assert make_shaper("zv", T_D).duration == pytest.approx(0.7096, abs=1e-12)
    assert make_shaper("2ei", T_D).duration == pytest.approx(2.1288, abs=1e-12)


@pytest.mark.parametrize("kind", SHAPER_KINDS)
def test_prv_at_design_frequency(kind):
    """Eq. (2.3): PRV = 0 at omega_IS for ZV..ZVDDD and 2EI; PRV = V_tol for EI and 3EI (Fig. 2.3)."""
    s = make_shaper(kind, T_D, vtol=0.05)
    prv = float(residual_vibration(s, s.design_omega_rad_s))
    if kind in ("ei", "3ei"):
        assert prv == pytest.approx(0.05, abs=1e-12)
    else:
        assert prv == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("zeta", [0.02, 0.1, 0.4])
@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd", "zvddd"])
def test_damped_zv_family_cancels_its_damped_mode(kind, zeta):
    """Eqs. (2.4), (2.8): with K = exp(-zeta pi/sqrt(1-zeta^2)) the PRV at (omega_IS, zeta_IS) is 0,
    and the derivative shapers also have dPRV/domega = 0 there (sec. 2.2.1)."""
    s = make_shaper(kind, T_D, zeta=zeta)
    w = s.design_omega_rad_s
    assert w == pytest.approx(2 * math.pi / (T_D * math.sqrt(1 - zeta ** 2)))
    assert float(residual_vibration(s, w, zeta)) == pytest.approx(0.0, abs=1e-12)
    if kind != "zv":
        h = 1e-4 * w
        slope = (residual_vibration(s, w + h, zeta) - residual_vibration(s, w - h, zeta)) / (2 * h)
        assert abs(float(slope)) < 1e-5


def test_zv_amplitudes_eq_2_6():
    """Eq. (2.6): A_1 = 1/(1+K), A_2 = K/(1+K); zeta = 0 gives two halves."""
    assert np.allclose(make_shaper("zv", 2.0).amplitudes, [0.5, 0.5], atol=0)
    k = damping_factor(0.1)
    assert k == pytest.approx(math.exp(-0.1 * math.pi / math.sqrt(0.99)))
    assert np.allclose(make_shaper("zv", 2.0, zeta=0.1).amplitudes, [1 / (1 + k), k / (1 + k)], atol=1e-15)
    zvd = make_shaper("zvd", 2.0, zeta=0.1)  # eq. (2.9)
    assert np.allclose(zvd.amplitudes, np.array([1, 2 * k, k * k]) / (1 + k) ** 2, atol=1e-15)


def test_ei_closed_forms():
    """Eqs. (2.10)-(2.12) and the 3EI closed form of Singhose et al. 1997 (V = 0.05)."""
    v = 0.05
    assert np.allclose(make_shaper("ei", 1.0).amplitudes, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    x = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1 / 3)
    a = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
    assert np.allclose(make_shaper("2ei", 1.0).amplitudes, [a, 0.5 - a, 0.5 - a, a])
    a1 = (1 + 3 * v + 2 * math.sqrt(2 * (v * v + v))) / 16
    s3 = make_shaper("3ei", 1.0).amplitudes
    assert np.allclose(s3[[0, 4]], a1) and np.allclose(s3[[1, 3]], (1 - v) / 4)


@pytest.mark.parametrize("kind", ["ei", "2ei", "3ei"])
def test_ei_humps_reach_exactly_vtol(kind):
    """Sec. 2.2.1 (Fig. 2.3): an EI-family shaper keeps PRV <= V_tol on its insensitive band and its
    humps touch V_tol (2EI near 0.8 and 1.2)."""
    s = make_shaper(kind, T_D)
    half = {"ei": 0.15, "2ei": 0.3, "3ei": 0.4}[kind]   # inside each band (widths 0.399/0.725/0.964)
    r = np.linspace(1 - half, 1 + half, 40001)
    prv = prv_vs_frequency_ratio(s, r)
    assert prv.max() == pytest.approx(0.05, abs=2e-6)
    if kind == "2ei":
        lo = r[r < 1][np.argmax(prv[r < 1])]
        hi = r[r > 1][np.argmax(prv[r > 1])]
        assert 0.75 < lo < 0.85 and 1.15 < hi < 1.25


@pytest.mark.parametrize("kind", sorted(EXPECTED_WIDTH))
def test_insensitivity_widths(kind):
    """Acceptance (thesis sec. 2.1): width of the PRV <= 5 % band at zeta = 0, V = 0.05, +-0.005."""
    s = make_shaper(kind, T_D)
    assert insensitivity_width(s) == pytest.approx(EXPECTED_WIDTH[kind], abs=0.005)


def test_robustness_ordering_of_fig_2_3():
    """Fig. 2.3: more impulses -> wider band; EI beats ZVD and 2EI beats ZVDD at equal duration."""
    w = {k: insensitivity_width(make_shaper(k, T_D)) for k in SHAPER_KINDS}
    assert w["zv"] < w["zvd"] < w["zvdd"] < w["zvddd"]
    assert w["ei"] > w["zvd"] and w["2ei"] > w["zvdd"] and w["3ei"] > w["zvddd"]


def test_prv_vectorised_and_vs_damping():
    """Eq. (2.3) broadcasts over omega and zeta; Fig. 2.4: ZVDD stays under 5 % for zeta up to ~0.2
    while ZV does not (designed for zeta_IS = 0)."""
    s = make_shaper("zvd", T_D)
    w = np.linspace(1.0, 8.0, 7)
    z = np.array([0.0, 0.1, 0.2])[:, None]
    out = residual_vibration(s, w, z)
    assert out.shape == (3, 7)
    for i in range(3):
        for j in range(7):
            assert out[i, j] == pytest.approx(float(residual_vibration(s, w[j], float(z[i, 0]))), abs=1e-15)
    zetas = np.linspace(0, 0.2, 41)
    assert np.all(prv_vs_damping(make_shaper("zvdd", T_D), zetas) < 0.05)
    assert prv_vs_damping(make_shaper("zv", T_D), [0.2])[0] > 0.2
    # unshaped impulse is PRV = 1 at any frequency: a one-impulse check via eq. (2.2)/(2.3)
    assert float(prv_vs_frequency_ratio(make_shaper("zv", T_D), 2.0)) == pytest.approx(1.0, abs=1e-12)


def test_bad_input_raises_value_error_naming_argument():
    """Bad input -> ValueError naming the argument (thesis sec. 2.1)."""
    with pytest.raises(ValueError, match="kind"):
        make_shaper("zvx", 1.0)
    with pytest.raises(ValueError, match="period_s"):
        make_shaper("zv", -1.0)
    with pytest.raises(ValueError, match="period_s"):
        make_shaper("zv", float("nan"))
    with pytest.raises(ValueError, match="zeta"):
        make_shaper("zv", 1.0, zeta=1.0)
    with pytest.raises(ValueError, match="zeta"):
        make_shaper("2ei", 1.0, zeta=0.3)
    with pytest.raises(ValueError, match="vtol"):
        make_shaper("ei", 1.0, vtol=0.0)
    with pytest.raises(ValueError, match="zeta"):
        residual_vibration(make_shaper("zv", 1.0), 1.0, zeta=-0.1)


@pytest.mark.parametrize("zeta", [0.03, 0.12, 0.25])
@pytest.mark.parametrize("kind", ["ei", "2ei", "3ei"])
def test_damped_ei_family_meets_its_defining_conditions(kind, zeta):
    """Damped EI-family shapers (solved numerically): with the true damping equal to the design one,
    PRV (eq. (2.3)) is V_tol (EI, 3EI) or 0 (2EI) at omega_IS, stays <= V_tol over the insensitive band
    and touches it at the humps; they are more robust there than the undamped design."""
    v = 0.05
    s = make_shaper(kind, T_D, zeta=zeta, vtol=v)
    assert abs(s.amplitudes.sum() - 1.0) <= 1e-12 and np.all(s.amplitudes > 0)
    assert s.times[0] == 0.0 and np.all(np.diff(s.times) > 0)
    at_design = float(prv_vs_frequency_ratio(s, 1.0))
    assert at_design == pytest.approx(0.0 if kind == "2ei" else v, abs=1e-10)
    r = np.linspace(0.3, 2.5, 44001)
    prv = prv_vs_frequency_ratio(s, r)
    zeros = r[1:-1][(prv[1:-1] < prv[:-2]) & (prv[1:-1] <= prv[2:]) & (prv[1:-1] < 1e-3)]
    band = (r >= zeros.min()) & (r <= zeros.max())
    assert prv[band].max() == pytest.approx(v, abs=1e-6)          # humps touch, never exceed, V_tol
    undamped = make_shaper(kind, T_D)
    assert float(prv_vs_frequency_ratio(undamped, 1.0, zeta=zeta)) > at_design + 1e-3 or kind != "2ei"
    assert insensitivity_width(s) > insensitivity_width(undamped, zeta=zeta) - 1e-9


def test_damped_ei_tends_to_the_closed_form():
    """As zeta -> 0 the numerical damped design tends to eqs. (2.10)-(2.12) / the 3EI closed form."""
    for kind in ("ei", "2ei", "3ei"):
        a = make_shaper(kind, 1.0, zeta=1e-7)
        b = make_shaper(kind, 1.0)
        assert np.allclose(a.amplitudes, b.amplitudes, atol=1e-5)
        assert np.allclose(a.times, b.times, atol=1e-5)


# ---- added for the mutation report (docs/testing.md)
def test_insensitivity_width_search_limit_is_exact():
    """The upper edge search stops at max_ratio: an edge within the last grid steps below the limit is
    still found (width unchanged), an edge beyond it is cut to the limit (width = max_ratio - lower edge).
    The upper edge comes from an independent root search of PRV(r) = V on (1, 1.5) (ZV: PRV rises there)."""
    from scipy.optimize import brentq

    from companion.shaping import prv_vs_frequency_ratio
    s = make_shaper("zv", T_D)
    hi = brentq(lambda r: float(prv_vs_frequency_ratio(s, r, 0.0)) - s.vtol, 1.0 + 1e-9, 1.5, xtol=1e-14)
    full = insensitivity_width(s)
    lo = hi - full
    step = 1e-3
    for extra in (0.1, 0.6, 1.2, 1.8, 2.5):                      # limit 0.1 to 2.5 grid steps above the edge
        assert insensitivity_width(s, max_ratio=hi + extra * step) == pytest.approx(full, abs=1e-10), extra
    for short in (0.02, 0.005):
        m = hi - short
        assert insensitivity_width(s, max_ratio=m) == pytest.approx(m - lo, abs=1e-10), short
