"""Desired attitude (eqs. 3.39-3.41) and geometric attitude PID (eqs. 3.42-3.45)."""
import math

import numpy as np
import pytest

from companion.control.attitude import AttitudePID, attitude_error, desired_attitude
from companion.control.gains import ControllerGains
from companion.frames import euler_to_rotation, quat_from_axis_angle, quat_to_rotation, rotation_to_euler, skew


def _rand_rot(rng):
    return quat_to_rotation(quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, math.pi)))


def test_error_properties():
    """e_R = 1/2 (R_d^T R - R^T R_d)^vee [53]: zero at R = R_d, odd in the swap, equal to the
    rotation vector (in F_Q) for small errors. The printed (3.43) form is not skew-symmetric."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        Rd = _rand_rot(rng)
        np.testing.assert_allclose(attitude_error(Rd, Rd), 0.0, atol=1e-14)
        R = _rand_rot(rng)
        np.testing.assert_allclose(attitude_error(R, Rd), -attitude_error(Rd, R), atol=1e-14)
        phi = 1e-4 * rng.normal(size=3)
        R_small = Rd @ quat_to_rotation(quat_from_axis_angle(phi, np.linalg.norm(phi)))
        np.testing.assert_allclose(attitude_error(R_small, Rd), phi, rtol=1e-6, atol=1e-12)
    # the printed (3.43) matrix R_d R^T - R R_d is not skew-symmetric in general (a typo)
    R, Rd = _rand_rot(rng), _rand_rot(rng)
    printed = Rd @ R.T - R @ Rd
    assert np.max(np.abs(printed + printed.T)) > 1e-3


def test_desired_attitude_thrust_axis_and_yaw_sign():
    """Eqs. (3.39)-(3.41): body -z axis along f_des; yaw +psi with the corrected (+sin) quaternion."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        f = np.array([rng.normal(), rng.normal(), -abs(rng.normal()) - 5.0])
        psi = rng.uniform(-1.0, 1.0)
        q, R = desired_attitude(f, psi)
        np.testing.assert_allclose(-R[:, 2], f / np.linalg.norm(f), atol=1e-12)
        np.testing.assert_allclose(R, quat_to_rotation(q), atol=1e-12)
    q, R = desired_attitude([0.0, 0.0, -10.0], 0.7)
    assert rotation_to_euler(R)[2] == pytest.approx(0.7, abs=1e-12)
    # hover, zero yaw: identity
    q, R = desired_attitude([0.0, 0.0, -17.0], 0.0)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)
    # a northward force tilts the nose down (negative pitch in NED/FRD)
    _, R = desired_attitude([2.0, 0.0, -17.0], 0.0)
    assert rotation_to_euler(R)[1] < 0


def test_pid_zero_error_gives_feedforward_only():
    """Eq. (3.42): with R = R_d and omega = omega^Qdf the moment is J omegadot + omega x J omega."""
    J = (0.054, 0.054, 0.054)
    pid = AttitudePID(ControllerGains(), J)
    R = euler_to_rotation(0.1, -0.2, 0.3)
    w = np.array([0.3, -0.2, 0.1])
    wd = np.array([1.0, 2.0, -0.5])
    m = pid.update(0.01, R, w, R, w, wd)
    expected = np.array(J) * wd + np.cross(w, np.array(J) * w)
    np.testing.assert_allclose(m, expected, atol=1e-14)


def test_pid_restoring_and_no_yaw_integral():
    """Eqs. (3.42)-(3.45): a roll error gives a restoring roll moment; C_2, K_I have no yaw entry."""
    pid = AttitudePID(ControllerGains(), (0.054,) * 3)
    R = euler_to_rotation(0.1, 0.0, 0.2)
    for _ in range(100):
        m = pid.update(0.01, R, np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3))
    assert m[0] < 0
    # C_2 has no yaw entry and e_Omega = 0, so nothing accumulates about yaw; K_I yaw = 0 anyway
    assert pid.e_i[2] == 0.0
    assert pid.e_i[0] != 0.0


def _sampled_loop_matrix(T, J, kr, kw, ki, c2):
    """Exact discrete closed loop of one tilt axis: rigid body J theta'' = M, M held over T
    (zero-order hold), eq. (3.42) with the rectangle-rule integral (3.45) updated before use."""
    K = np.array([-kr - ki * T * c2, -kw - ki * T, -ki])
    Ad = np.array([[1.0, T], [0.0, 1.0]])
    Bd = np.array([[T * T / (2 * J)], [T / J]])
    Phi = np.zeros((3, 3))
    Phi[:2, :2] = Ad + Bd @ K[None, :2]
    Phi[:2, 2:] = Bd * K[2]
    Phi[2] = [T * c2, T, 1.0]
    return Phi


def test_pid_sampled_at_100hz_is_the_plain_zoh_loop():
    """Eqs. (3.42)-(3.45) sampled at 100 Hz on a rigid body (J = 0.06 kg m^2, Table 3.1) with the
    moment held between samples: the implementation follows the exact discrete closed loop of the
    standard sampled PID step by step (no hidden delay, integral sign and C_2 as printed). That loop's
    damping ratio is 0.176 against 0.218 in continuous time (the sampling cost of Table 3.2's
    lightly damped attitude gains, docs/controllers.md)."""
    g = ControllerGains()
    J, T = 0.06, 0.01
    pid = AttitudePID(g, (0.054, 0.054, 0.054))
    theta, w = 1e-3, 0.0
    Phi = _sampled_loop_matrix(T, J, g.att_kr_Nm[1], g.att_komega_Nm_s[1], g.att_ki_Nm[1], g.att_c2_per_s[1])
    z = np.array([theta, w, 0.0])
    for _ in range(200):
        R = euler_to_rotation(0.0, theta, 0.0)
        m = pid.update(T, R, [0.0, w, 0.0], np.eye(3), np.zeros(3), np.zeros(3))
        assert abs(m[0]) < 1e-12 and abs(m[2]) < 1e-12
        theta, w = theta + T * w + T * T / (2 * J) * m[1], w + T / J * m[1]
        z = Phi @ z
        assert theta == pytest.approx(z[0], abs=1e-9)
        assert w == pytest.approx(z[1], abs=1e-8)
    s = np.log(np.linalg.eigvals(Phi).astype(complex)) / T
    osc = s[s.imag > 1e-6][0]
    assert -osc.real / abs(osc) == pytest.approx(0.176, abs=0.002)
    Ac = np.array([[0, 1, 0], [-20 / J, -0.5 / J, -1 / J], [4, 1, 0]])
    sc = np.linalg.eigvals(Ac)
    osc_c = sc[sc.imag > 1e-6][0]
    assert -osc_c.real / abs(osc_c) == pytest.approx(0.218, abs=0.002)


# ---- added for the mutation report (docs/testing.md)
def test_desired_attitude_for_a_thrust_straight_down_is_a_proper_rotation():
    """(3.39)-(3.41) at theta = pi (f^des along +e3, the degenerate axis): still a unit quaternion whose
    thrust axis -R e3 points along f^des."""
    from companion.control.attitude import desired_attitude_scalar
    q, rows = desired_attitude_scalar(0.0, 0.0, 5.0, 0.3)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    R = np.array(rows)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(-R[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_pid_moment_matches_independent_matrix_form_on_random_inputs():
    """Eqs. (3.42)-(3.45) in matrix form (numpy, written independently of the scalar core) on random
    attitudes, rates and feedforwards over 5 steps: e_R = (R_d^T R - R^T R_d)^vee / 2, e_Omega =
    Omega - R^T R_d Omega_d, e_I += dt (e_Omega + C_2 e_R), m = -K_R e_R - K_Omega e_Omega - K_I e_I
    + J R^T R_d Omegadot_d + (R^T R_d Omega_d) x J (R^T R_d Omega_d)."""
    from companion.frames import vee
    g = ControllerGains()
    J = np.array([0.05, 0.06, 0.09])
    pid = AttitudePID(g, tuple(J))
    rng = np.random.default_rng(7)
    e_i = np.zeros(3)
    dt = 0.01
    for _ in range(5):
        R = euler_to_rotation(*rng.uniform(-0.6, 0.6, 3))
        Rd = euler_to_rotation(*rng.uniform(-0.6, 0.6, 3))
        w, wff, wdff = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        m, er = pid.update_rows(dt, R.tolist(), w.tolist(), Rd.tolist(), wff.tolist(), wdff.tolist())
        e_R = 0.5 * vee(Rd.T @ R - R.T @ Rd)
        wd = R.T @ Rd @ wff
        e_w = w - wd
        e_i += dt * (e_w + np.array(g.att_c2_per_s) * e_R)
        want = (-np.array(g.att_kr_Nm) * e_R - np.array(g.att_komega_Nm_s) * e_w - np.array(g.att_ki_Nm) * e_i
                + J * (R.T @ Rd @ wdff) + np.cross(wd, J * wd))
        np.testing.assert_allclose(er, e_R, atol=1e-12)
        np.testing.assert_allclose(m, want, rtol=1e-10, atol=1e-12)
