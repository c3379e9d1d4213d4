"""Thrust allocation and saturation, eq. (3.48) and sec. 3.3.4."""
import numpy as np
import pytest

from companion.control.allocation import Allocator, allocate, mixer_matrix
from companion.params import VehicleParams

VEH = VehicleParams.from_toml()


def test_closed_form_inverse_matches_mixer():
    """Eq. (3.48): the allocator's inverse times the mixer is the identity (unsaturated)."""
    M = mixer_matrix(VEH)
    rng = np.random.default_rng(1)
    al = Allocator(VEH)
    for _ in range(20):
        w2 = rng.uniform(2000.0 ** 2, 6000.0 ** 2, 4)
        f, mx, my, mz = M @ w2
        np.testing.assert_allclose(al.squared_speeds(f, mx, my, mz), w2, rtol=1e-12)
        rpm, f2, m2 = allocate(f, [mx, my, mz], VEH)
        np.testing.assert_allclose(rpm ** 2, w2, rtol=1e-12)
        assert f2 == pytest.approx(f, rel=1e-12)
        np.testing.assert_allclose(m2, [mx, my, mz], rtol=1e-9, atol=1e-12)


def test_saturation_clips_and_back_substitutes():
    """Sec. 3.3.4: RPM clipped to [rpm_min, rpm_max]; achieved F, m = eq. (3.48) of the clipped speeds."""
    al = Allocator(VEH)
    M = mixer_matrix(VEH)
    for req in [(200.0, 0, 0, 0), (0.0, 0, 0, 0), (-5.0, 1, -1, 0.5), (15.0, 3.0, 0, 0), (15.0, 0, 0, 1.0),
                (float("nan"), 0, 0, 0)]:
        rpm, f, m, sat = al.allocate(*req)
        rpm = np.array(rpm)
        assert np.all(rpm >= VEH.rpm_min - 1e-9) and np.all(rpm <= VEH.rpm_max + 1e-9)
        assert np.all(np.isfinite(rpm))
        back = M @ rpm ** 2
        assert f == pytest.approx(back[0], rel=1e-12)
        np.testing.assert_allclose(m, back[1:], rtol=1e-9, atol=1e-15)
        assert sat
    # a nominal hover request is not saturated
    _, _, _, sat = al.allocate(17.0, 0.0, 0.0, 0.0)
    assert not sat


# ---- added for the mutation report (docs/testing.md): each pins a survivor of tools/mutation.py
def test_normalized_thrust_maps_the_collective_range_onto_0_1():
    """(F - 4 k_t Omega_min^2) / (4 k_t (Omega_max^2 - Omega_min^2)), clipped: ends, interior, NaN, arrays."""
    import math

    from companion.control.allocation import normalized_thrust
    lo, hi = 4.0 * VEH.thrust_min_N, 4.0 * VEH.thrust_max_N
    assert 0.0 < lo < hi
    for f, want in [(lo, 0.0), (hi, 1.0), (lo + 0.25 * (hi - lo), 0.25), (lo + 0.7 * (hi - lo), 0.7),
                    (lo - 1.0, 0.0), (hi + 1.0, 1.0)]:
        assert normalized_thrust(f, VEH) == pytest.approx(want, abs=1e-12), f
        assert normalized_thrust(np.array([f, f]), VEH) == pytest.approx([want, want], abs=1e-12)
    assert math.isnan(normalized_thrust(float("nan"), VEH))


def test_esc_curve_eq_5_13_and_its_rising_branch_inverse():
    """Eq. (5.13) PWM = a RPM^2 + b RPM + c against the polynomial; the inverse on the rising branch,
    the linear case a = 0, and NaN beyond the vertex."""
    import math

    from companion.control.allocation import pwm_from_rpm, rpm_from_pwm
    rpm = np.array([1000.0, 4000.0, 7800.0])
    for a, b, c in [(-1.661e-6, 0.149847, 931.336), (2.0e-6, 0.1, 900.0)]:
        np.testing.assert_allclose(pwm_from_rpm(rpm, (a, b, c)), a * rpm ** 2 + b * rpm + c, rtol=1e-14)
        assert pwm_from_rpm(7800.0, (a, b, c)) == pytest.approx(a * 7800.0 ** 2 + b * 7800.0 + c, rel=1e-14)
        np.testing.assert_allclose(rpm_from_pwm(a * rpm ** 2 + b * rpm + c, (a, b, c)), rpm, rtol=1e-10)
    assert rpm_from_pwm(1200.0, (0.0, 0.2, 1000.0)) == pytest.approx(1000.0, rel=1e-14)
    a, b, c = -1.661e-6, 0.149847, 931.336
    vertex_pwm = c - b * b / (4.0 * a)
    assert math.isnan(rpm_from_pwm(vertex_pwm + 1.0, (a, b, c)))
