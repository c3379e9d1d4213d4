"""Oscillation controller, eqs. (3.21)-(3.27) (with the corrected eq. (3.23))."""
import numpy as np
import pytest

from companion.control.oscillation import oscillation_force, unit_and_rate

KP, KD = (3.0, 3.0, 0.0), (1.0, 1.0, 0.0)


def test_unit_rate_is_derivative():
    """(3.25) is the time derivative of c / |c|."""
    c0, cd = np.array([0.3, -0.2, 1.1]), np.array([0.5, 0.4, -0.1])
    h = 1e-6
    u1, _ = unit_and_rate(*(c0 + h * cd), *cd)
    u0, _ = unit_and_rate(*(c0 - h * cd), *cd)
    _, ud = unit_and_rate(*c0, *cd)
    np.testing.assert_allclose(ud, (np.array(u1) - np.array(u0)) / (2 * h), atol=1e-8)


def test_zero_when_cable_follows_reference():
    """With the corrected (3.23) (c_hat_dot^d in the cross product) both errors vanish when the
    measured cable equals its reference, also while swinging, and a rate mismatch is seen. The
    printed form does not depend on c_dot^d at all, so it cannot see a rate mismatch."""
    rq, vq = np.zeros(3), np.array([1.0, 0, 0])
    c, cdot = np.array([0.4, 0.1, 0.95]), np.array([0.8, -0.3, -0.3])
    f = oscillation_force(rq, vq, rq + c, vq + cdot, rq, vq, rq + c, vq + cdot, KP, KD)
    np.testing.assert_allclose(f, 0.0, atol=1e-14)
    f_mis = oscillation_force(rq, vq, rq + c, vq + cdot, rq, vq, rq + c, vq, KP, KD)
    assert np.linalg.norm(f_mis) > 0.1     # reference cable at rest, measured one moving


def test_chases_the_payload():
    """Sign of (3.21)-(3.22): with the payload swung north of the quadrotor and the at-rest
    reference, f^oscil points north (the quadrotor moves under the payload)."""
    z = np.zeros(3)
    f = oscillation_force(z, z, [0.3, 0, 1.0], z, z, z, [0, 0, 1.05], z, KP, KD)
    assert f[0] > 0 and f[1] == 0.0 and f[2] == 0.0
    f = oscillation_force(z, z, [0.0, 0, 1.1], [0, 2.0, 0], z, z, [0, 0, 1.05], z, KP, KD)
    assert f[1] > 0
