"""Specified-insensitivity shapers (beyond the thesis; sec. 2.2.4, ref. [16]): PRV <= V_tol over a range."""
import math

import numpy as np
import pytest

from companion.shaping import (length_range_to_frequency_range_hz, make_shaper, residual_vibration,
                               specified_insensitivity_shaper)

T_D = 1.4192  # s, the 0.5 m gantry cable of ch. 2 (g = 9.80)
F0 = 1.0 / T_D


def test_si_for_plus_minus_30_percent_keeps_prv_below_5_percent():
    sh = make_shaper("si", T_D, vtol=0.05, frequency_range_hz=(0.7 * F0, 1.3 * F0))
    w = 2.0 * math.pi * np.linspace(0.7 * F0, 1.3 * F0, 4001)
    assert float(np.max(residual_vibration(sh, w))) <= 0.05 * 1.001
    assert sh.amplitudes.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(sh.amplitudes > 0.0) and sh.times[0] == 0.0 and np.all(np.diff(sh.times) > 0.0)


def test_si_is_shorter_than_the_ei_shaper_that_covers_the_same_range():
    # 2EI's 5 % band is +-0.36 around omega_IS (width 0.7245); it is the closed-form shaper
    # that covers +-30 %, in 1.5 T_d. The SI design for exactly that range must be shorter.
    sh = specified_insensitivity_shaper((0.7 * F0, 1.3 * F0), vtol=0.05)
    two_ei = make_shaper("2ei", T_D)
    w = 2.0 * math.pi * np.linspace(0.7 * F0, 1.3 * F0, 2001)
    assert float(np.max(residual_vibration(two_ei, w))) <= 0.05 * 1.001
    assert sh.duration < two_ei.duration


def test_a_narrower_range_gives_a_shorter_shaper():
    narrow = specified_insensitivity_shaper((0.9 * F0, 1.1 * F0))
    wide = specified_insensitivity_shaper((0.7 * F0, 1.3 * F0))
    assert narrow.duration < wide.duration


def test_cable_length_range_maps_to_pendulum_frequencies_eq_2_56():
    lo, hi = length_range_to_frequency_range_hz((0.7, 1.3), g=9.80)
    assert lo == pytest.approx(math.sqrt(9.80 / 1.3) / (2 * math.pi))
    assert hi == pytest.approx(math.sqrt(9.80 / 0.7) / (2 * math.pi))


@pytest.mark.parametrize("bad", [None, (0.5,), (0.6, 0.5), (0.0, 1.0), (math.nan, 1.0), (0.1, 5.0)])
def test_bad_ranges_are_refused(bad):
    with pytest.raises(ValueError, match="frequency_range_hz"):
        make_shaper("si", T_D, frequency_range_hz=bad)


def test_range_only_for_si():
    with pytest.raises(ValueError, match="only an 'si' shaper"):
        make_shaper("zv", T_D, frequency_range_hz=(0.5, 0.8))


def test_si_shaper_drives_algorithm_1_like_every_other_shaper():
    """Algorithms 1-2 (plan/sample) accept an SI shaper: boundary conditions are met exactly."""
    from companion.trajectory import plan

    sh = specified_insensitivity_shaper((0.7 * F0, 1.3 * F0))
    start = {"position": [0.0, 0.0, -10.0], "velocity": [1.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0]}
    end = {"position": [16.0, 2.0, -10.0], "velocity": [3.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0]}
    tr = plan(start, end, 8.0, sh)
    s0, s1 = tr.sample(0.0), tr.sample(8.0)
    for key, got0, got1 in (("position", s0.position, s1.position), ("velocity", s0.velocity, s1.velocity),
                            ("acceleration", s0.acceleration, s1.acceleration)):
        assert np.allclose(got0, start[key], atol=1e-9) and np.allclose(got1, end[key], atol=1e-9)
