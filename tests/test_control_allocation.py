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
