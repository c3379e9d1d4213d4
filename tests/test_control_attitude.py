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
