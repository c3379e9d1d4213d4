"""Oscillation controller, eqs. (3.21)-(3.27) (with the corrected eq. (3.23))."""
import numpy as np
import pytest

from companion.control.oscillation import oscillation_force, unit_and_rate
from companion.control.oscillation import oscillation_force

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


# --- Eqs. (3.21)-(3.27) against independent numpy vector arithmetic, random inputs, swinging reference.
# The oscillation controller's scalar code is checked here against the equations written with np.cross on
# random cable states and a *moving* (swinging) desired cable, where eq. (3.23)'s rate term matters: a sign
# error in ``c_hat_dot - (c_hat_d x c_hat_dot_d) x c_hat`` or a swapped operand changes f^oscil.
def _unit_and_rate(c, cdot):
    n = np.linalg.norm(c)
    u = c / n
    return u, cdot / n - u * (u @ cdot) / n                 # (3.24), (3.25)


def _reference_force(rq, vq, rp, vp, rdq, vdq, rdp, vdp, kp, kd):
    u, ud = _unit_and_rate(rp - rq, vp - vq)                # (3.26)
    w, wd = _unit_and_rate(rdp - rdq, vdp - vdq)
    ep = np.cross(u, np.cross(u, w))                        # (3.22): (c_hat^x)^2 c_hat_d
    ed = ud - np.cross(np.cross(w, wd), u)                  # (3.23), with the desired unit vector's rate
    return kp * ep + kd * ed                                 # (3.21)


def test_random_states_with_a_swinging_reference_match_the_vector_form():
    rng = np.random.default_rng(321)
    worst = 0.0
    for _ in range(500):
        rq, rdq = rng.normal(0, 3, 3), rng.normal(0, 3, 3)
        vq, vdq = rng.normal(0, 2, 3), rng.normal(0, 2, 3)
        # payloads below their quadrotors, swinging up to ~60 deg, with rates
        c = np.array([*rng.uniform(-1.5, 1.5, 2), rng.uniform(0.3, 1.2)])
        cd = np.array([*rng.uniform(-1.5, 1.5, 2), rng.uniform(0.3, 1.2)])
        rp, rdp = rq + c, rdq + cd
        vp, vdp = vq + rng.normal(0, 1.5, 3), vdq + rng.normal(0, 1.5, 3)
        kp, kd = rng.uniform(0.5, 5.0, 3), rng.uniform(0.2, 3.0, 3)
        got = oscillation_force(rq, vq, rp, vp, rdq, vdq, rdp, vdp, kp, kd)
        want = _reference_force(rq, vq, rp, vp, rdq, vdq, rdp, vdp, kp, kd)
        worst = max(worst, float(np.max(np.abs(got - want))))
    assert worst < 1e-12


def test_derivative_error_vanishes_when_the_cable_follows_a_swinging_reference():
    """c = c_d and c_dot = c_dot_d (a rotating reference): eps_p = eps_d = 0, so f^oscil = 0 (the
    property the corrected eq. (3.23) has and the printed form lacks)."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        rq = rng.normal(0, 3, 3)
        vq = rng.normal(0, 2, 3)
        c = np.array([*rng.uniform(-1.0, 1.0, 2), 1.0])
        cdot = rng.normal(0, 1.0, 3)
        f = oscillation_force(rq, vq, rq + c, vq + cdot, rq, vq, rq + c, vq + cdot, [3, 3, 3], [1, 1, 1])
        assert np.max(np.abs(f)) < 1e-12
