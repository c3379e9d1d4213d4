"""Frames, units and rotation helpers: the one place these conventions are stated.

Conventions used everywhere in slungload
----------------------------------------
* Inertial frame F_I is **NED** (x north, y east, z down), origin at the start
  (or home) position. Gravity is ``+g`` along ``z``: ``g_vec = [0, 0, g]``.
* Body frames F_Q (quadrotor) and F_P (payload) are **FRD** (x forward,
  y right, z down). Thrust acts along ``-z_Q`` (eq. (3.7)).
* Quaternions are Hamilton, scalar first, ``q = (w, x, y, z) = (eta, eps)``,
  and map body to inertial: ``v_I = R_IQ v_Q`` with ``R_IQ`` from eq. (3.2).
  Their kinematics are eq. (3.18), ``q_dot = 1/2 q (x) [0, omega_body]``.
* Body rates are resolved in the body frame (rad/s).
* Units are SI (m, s, kg, N, N m, rad). Motor speed is in RPM, as the thesis's
  k_t [N/RPM^2] and k_q [N m/RPM^2] are (eqs. (3.46)-(3.48), (5.11)-(5.13)).
  Angles shown to people (logs, metrics, plots) are in degrees and say so
  in their names (``swing_angle_deg``).
* The only exception is Chapter 4's internal MPC model, which the thesis
  writes in ENU; ``companion.control.mpc`` documents its own conversion.

All functions take and return numpy arrays; none does I/O.
"""
from __future__ import annotations

import math

import numpy as np

#: Default gravitational acceleration [m/s^2]. The thesis's figures imply
#: 9.80 (T_d = 1.4192 s for l = 0.5 m) and Appendix A says 9.8; scenario files
#: that reproduce the thesis set it explicitly.
GRAVITY_M_S2 = 9.81

E3 = np.array([0.0, 0.0, 1.0])


def skew(v) -> np.ndarray:
    """Cross-product matrix ``v^x`` of eq. (3.4): ``skew(a) @ b == cross(a, b)``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(m) -> np.ndarray:
    """Inverse of :func:`skew`: the vector of a skew-symmetric 3x3 matrix."""
    m = np.asarray(m, dtype=float)
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a (x) b`` of eq. (3.19); quaternions are (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        ax * bw + aw * bx - az * by + ay * bz,
        ay * bw + az * bx + aw * by - ax * bz,
        az * bw - ay * bx + ax * by + aw * bz,
    ])


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (inverse for unit quaternions) of ``q = (w, x, y, z)``."""
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quat_normalize(q) -> np.ndarray:
    """Unit quaternion with non-negative scalar part (the same rotation)."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n == 0.0:
        raise ValueError("quaternion must be finite and non-zero")
    q = q / n
    return -q if q[0] < 0 else q


def quat_from_axis_angle(axis, angle_rad: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle_rad`` about unit ``axis``, eq. (3.1)."""
    axis = np.asarray(axis, dtype=float)
    n = np.linalg.norm(axis)
    if n == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    half = 0.5 * angle_rad
    return np.concatenate(([math.cos(half)], math.sin(half) * axis / n))


def quat_to_rows(qw: float, qx: float, qy: float, qz: float):
    """Rows of ``R_IQ`` of eq. (3.2) as a tuple of 3 tuples (scalar math, for hot loops).

    Eq. (3.2), ``(1 - 2 eps^T eps) 1 + 2 eps eps^T + 2 eta eps^x``, written out.
    """
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return ((1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
            (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
            (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)))


def quat_to_rotation(q) -> np.ndarray:
    """Direction cosine matrix ``R_IQ`` (body to inertial) of eq. (3.2)."""
    return np.array(quat_to_rows(float(q[0]), float(q[1]), float(q[2]), float(q[3])))


def rotation_to_quat(r) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix ``R_IQ`` (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    return quat_normalize(q)


def euler_to_rotation(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """``R_IQ`` from Z-Y-X (yaw, pitch, roll) Euler angles, eq. (4.9).

    Also valid for complex arguments (the MPC's complex-step linearisation).
    """
    cf, sf = np.cos(roll_rad), np.sin(roll_rad)
    ct, st = np.cos(pitch_rad), np.sin(pitch_rad)
    cp, sp = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([
        [ct * cp, -cf * sp + sf * st * cp, sf * sp + cf * st * cp],
        [ct * sp, cf * cp + sf * st * sp, -sf * cp + cf * st * sp],
        [-st, sf * ct, cf * ct],
    ])


def rotation_to_euler(r) -> np.ndarray:
    """Z-Y-X Euler angles ``(roll, pitch, yaw)`` [rad] of ``R_IQ`` (inverse of eq. (4.9))."""
    r = np.asarray(r, dtype=float)
    pitch = -math.asin(max(-1.0, min(1.0, r[2, 0])))
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return np.array([roll, pitch, yaw])


def quat_to_euler(q) -> np.ndarray:
    """Z-Y-X Euler angles ``(roll, pitch, yaw)`` [rad] of a body-to-NED quaternion."""
    return rotation_to_euler(quat_to_rotation(q))


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Body-to-NED quaternion of Z-Y-X Euler angles."""
    return rotation_to_quat(euler_to_rotation(roll_rad, pitch_rad, yaw_rad))


def angle_from_down_deg(vectors) -> np.ndarray:
    """Angle [deg] between each vector and the NED down axis ``+z``.

    This is the swing angle of eq. (3.49) when given the cable vector
    ``r_cable = r_p - R_IQ r_Q^{q1} - r_q``. Accepts shape (3,) or (n, 3).
    """
    v = np.asarray(vectors, dtype=float)
    norm = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.clip(v[..., 2] / norm, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def ned_to_enu(v) -> np.ndarray:
    """Swap a NED vector (or (n, 3) array) to ENU: ``(x, y, z) -> (y, x, -z)``."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v) -> np.ndarray:
    """Inverse of :func:`ned_to_enu` (the map is its own inverse)."""
    return ned_to_enu(v)
