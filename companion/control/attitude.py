"""Desired attitude (eqs. (3.39)-(3.41)) and the geometric attitude PID (eqs. (3.42)-(3.45)).

Corrections to the printed equations (each checked in ``tests/unit/companion/test_control_attitude.py``):

* Eq. (3.41) composes the yaw quaternion as ``[cos(psi/2), 0, 0, -sin(psi/2)]``.
  With the Hamilton, body-to-NED quaternions of ``companion.frames`` (eq. (3.2)),
  a yaw of +psi about the body z axis is ``[cos(psi/2), 0, 0, +sin(psi/2)]``; the
  printed minus sign belongs to the opposite (passive) convention and would yaw the
  vehicle to -psi. We use ``+sin`` so that ``rotation_to_euler(R_des)[2] == psi``
  when the tilt is zero. (Every thesis simulation flies psi = 0.)
* Eq. (3.43) prints ``e_R = 1/2 (R^d R^T - R R^d)^vee``, which is not skew-symmetric
  in general. We use the attitude error of the cited geometric PID (Goodarzi, Lee
  and Leok [53]): ``e_R = 1/2 (R_d^T R - R^T R_d)^vee`` with ``R = R_IQ``.
* Eq. (3.42) is implemented as printed: the feedforward is
  ``J R^T R_d omegadot^Qdf + (R^T R_d omega^Qdf)^x J (R^T R_d omega^Qdf)``.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import quat_to_rows


def desired_attitude_scalar(fx, fy, fz, yaw):
    """Scalar core of :func:`desired_attitude`: returns (q_des tuple, R_des rows).

    Returns identity tilt if ``f_des`` is zero (no thrust direction requested).
    """
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if n < 1e-12:
        tw, tx, ty, tz = 1.0, 0.0, 0.0, 0.0
    else:
        c = -fz / n                                  # (3.39): cos(theta) = -e3 . f_hat
        c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
        theta = math.acos(c)
        ax, ay = fy, -fx                             # (3.40): a = [0,0,-1]^x f
        na = math.sqrt(ax * ax + ay * ay)
        if na < 1e-12 * n:
            ax, ay, na = 1.0, 0.0, 1.0               # f along +-e3: any horizontal axis
        s = math.sin(0.5 * theta) / na
        tw, tx, ty, tz = math.cos(0.5 * theta), s * ax, s * ay, 0.0
    # (3.41) with the sign of the yaw quaternion corrected (see module docstring)
    yw, yz = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    qw = tw * yw - tz * yz
    qx = tx * yw + ty * yz
    qy = ty * yw - tx * yz
    qz = tz * yw + tw * yz
    return (qw, qx, qy, qz), quat_to_rows(qw, qx, qy, qz)


def desired_attitude(f_des, yaw_rad: float = 0.0):
    """Desired attitude from the desired force and yaw, eqs. (3.39)-(3.41).

    Parameters
    ----------
    f_des : array_like (3,)
        Desired force [N] in F_I (NED), eq. (3.34).
    yaw_rad : float
        Desired yaw psi^Qd [rad].

    Returns
    -------
    q_des : ndarray (4,)
        Desired body-to-NED quaternion (w, x, y, z).
    R_des : ndarray (3, 3)
        ``R^d_IQ`` (eq. (3.2)); its body -z axis is parallel to ``f_des``.
    """
    f = [float(v) for v in np.ravel(f_des)]
    q, rows = desired_attitude_scalar(f[0], f[1], f[2], float(yaw_rad))
    return np.array(q), np.array(rows)


def attitude_error(R, R_des):
    """``e_R = 1/2 (R_d^T R - R^T R_d)^vee`` (cited form of eq. (3.43)), R = R_IQ."""
    R = np.asarray(R, dtype=float)
    R_des = np.asarray(R_des, dtype=float)
    m = R_des.T @ R - R.T @ R_des
    return 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])


class AttitudePID:
    """Geometric attitude PID of eqs. (3.42)-(3.45), diagonal gains.

    Parameters
    ----------
    gains : ControllerGains
        Uses ``att_kr_Nm``, ``att_komega_Nm_s``, ``att_ki_Nm``, ``att_c2_per_s``.
    inertia_kg_m2 : sequence of 3 floats
        Diagonal of the controller's model of J^q (already scaled by the model factor).
    """

    __slots__ = ("kr", "kw", "ki", "c2", "J", "e_i")

    def __init__(self, gains, inertia_kg_m2):
        self.kr = tuple(float(v) for v in gains.att_kr_Nm)
        self.kw = tuple(float(v) for v in gains.att_komega_Nm_s)
        self.ki = tuple(float(v) for v in gains.att_ki_Nm)
        self.c2 = tuple(float(v) for v in gains.att_c2_per_s)
        self.J = tuple(float(v) for v in inertia_kg_m2)
        self.e_i = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Zero the integral state e_I of eq. (3.45)."""
        self.e_i = [0.0, 0.0, 0.0]

    def update_rows(self, dt, R, w, Rd, wff, wdff, integrate=True):
        """Scalar core: R, Rd as 3 row tuples; w, wff, wdff 3-sequences. Returns (mx, my, mz), e_R."""
        # M = R_d^T R ; M^T = R^T R_d
        M = [[Rd[0][i] * R[0][j] + Rd[1][i] * R[1][j] + Rd[2][i] * R[2][j] for j in range(3)]
             for i in range(3)]
        er = (0.5 * (M[2][1] - M[1][2]), 0.5 * (M[0][2] - M[2][0]), 0.5 * (M[1][0] - M[0][1]))
        # R^T R_d v = M^T v
        wd = (M[0][0] * wff[0] + M[1][0] * wff[1] + M[2][0] * wff[2],
              M[0][1] * wff[0] + M[1][1] * wff[1] + M[2][1] * wff[2],
              M[0][2] * wff[0] + M[1][2] * wff[1] + M[2][2] * wff[2])
        wdd = (M[0][0] * wdff[0] + M[1][0] * wdff[1] + M[2][0] * wdff[2],
               M[0][1] * wdff[0] + M[1][1] * wdff[1] + M[2][1] * wdff[2],
               M[0][2] * wdff[0] + M[1][2] * wdff[1] + M[2][2] * wdff[2])
        ew = (w[0] - wd[0], w[1] - wd[1], w[2] - wd[2])          # (3.44)
        ei = self.e_i
        if integrate:                                            # (3.45), rectangle rule
            for k in range(3):
                ei[k] += dt * (ew[k] + self.c2[k] * er[k])
        J = self.J
        jw = (J[0] * wd[0], J[1] * wd[1], J[2] * wd[2])
        gyro = (wd[1] * jw[2] - wd[2] * jw[1], wd[2] * jw[0] - wd[0] * jw[2], wd[0] * jw[1] - wd[1] * jw[0])
        m = tuple(-self.kr[k] * er[k] - self.kw[k] * ew[k] - self.ki[k] * ei[k]
                  + J[k] * wdd[k] + gyro[k] for k in range(3))       # (3.42)
        return m, er

    def update(self, dt, R, omega, R_des, omega_ff, omegadot_ff):
        """One step of eq. (3.42).

        Parameters
        ----------
        dt : float
            Time since the previous update [s] (integral of eq. (3.45)).
        R, R_des : array_like (3, 3)
            Measured ``R_IQ`` and desired ``R^d_IQ``.
        omega : array_like (3,)
            Measured body rate [rad/s] (FRD).
        omega_ff, omegadot_ff : array_like (3,)
            Flatness feedforward omega^Qdf [rad/s], omegadot^Qdf [rad/s^2] (Appendix A).

        Returns
        -------
        ndarray (3,)
            Body moment m_Q^T [N m].
        """
        m, _ = self.update_rows(float(dt), np.asarray(R, float).tolist(), np.ravel(omega).tolist(),
                                np.asarray(R_des, float).tolist(), np.ravel(omega_ff).tolist(),
                                np.ravel(omegadot_ff).tolist())
        return np.array(m)
