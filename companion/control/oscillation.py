"""Oscillation controller: geometric PD law on the cable direction, eqs. (3.21)-(3.27).

``f^oscil = K_p eps_p + K_d eps_d`` (3.21) with ``eps_p = (c_hat^x)^2 c_hat^d`` (3.22) and

    eps_d = c_hat_dot - (c_hat^d x c_hat_dot^d)^x c_hat                 (3.23, corrected)

The thesis prints ``(c_hat^d x c_hat_dot)`` in eq. (3.23); the cited geometric
controller (Sreenath, Lee and Kumar [38]) uses the *desired* unit vector's rate,
``c_hat_dot^d``, obtained from ``c^d`` and ``c_dot^d`` with eq. (3.25). With the
printed form the derivative error would not vanish when the cable follows its
reference exactly; ``tests/unit/companion/test_control_oscillation.py`` checks that ours does.

``c = r^p - r^q`` and ``c^d = r^dp - r^dq`` (3.26) join the centres of mass;
positive gains make the quadrotor move toward the payload (it chases the swing).
"""
from __future__ import annotations

import math

import numpy as np


def unit_and_rate(cx, cy, cz, vx, vy, vz):
    """Unit vector and its rate, eqs. (3.24)-(3.25), for ``c`` and ``c_dot``."""
    n2 = cx * cx + cy * cy + cz * cz
    n = math.sqrt(n2)
    if n < 1e-9:
        raise ValueError("cable vector has zero length")
    k = (cx * vx + cy * vy + cz * vz) / (n2 * n)
    return ((cx / n, cy / n, cz / n),
            (vx / n - cx * k, vy / n - cy * k, vz / n - cz * k))


def oscillation_force_scalar(c, cdot, cd, cddot, kp, kd):
    """Scalar core of :func:`oscillation_force`; all arguments 3-sequences. Returns f^oscil tuple."""
    u, ud = unit_and_rate(c[0], c[1], c[2], cdot[0], cdot[1], cdot[2])
    w, wd = unit_and_rate(cd[0], cd[1], cd[2], cddot[0], cddot[1], cddot[2])
    # (3.22): u x (u x w)
    uw = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    ep = (u[1] * uw[2] - u[2] * uw[1], u[2] * uw[0] - u[0] * uw[2], u[0] * uw[1] - u[1] * uw[0])
    # (3.23) corrected: ud - (w x wd) x u
    k = (w[1] * wd[2] - w[2] * wd[1], w[2] * wd[0] - w[0] * wd[2], w[0] * wd[1] - w[1] * wd[0])
    kxu = (k[1] * u[2] - k[2] * u[1], k[2] * u[0] - k[0] * u[2], k[0] * u[1] - k[1] * u[0])
    ed = (ud[0] - kxu[0], ud[1] - kxu[1], ud[2] - kxu[2])
    return (kp[0] * ep[0] + kd[0] * ed[0], kp[1] * ep[1] + kd[1] * ed[1], kp[2] * ep[2] + kd[2] * ed[2])


def oscillation_force(quad_position, quad_velocity, payload_position, payload_velocity,
                      ref_quad_position, ref_quad_velocity, ref_payload_position, ref_payload_velocity,
                      kp_N, kd_N_s):
    """Oscillation feedback force f^oscil [N] in F_I, eqs. (3.21)-(3.27).

    Parameters
    ----------
    quad_position, quad_velocity : array_like (3,)
        Measured r^q [m], v^q [m/s] (NED).
    payload_position, payload_velocity : array_like (3,)
        Measured r^p [m], v^p [m/s].
    ref_quad_position, ref_quad_velocity : array_like (3,)
        r^dq, v^dq from the trajectory.
    ref_payload_position, ref_payload_velocity : array_like (3,)
        r^dp, v^dp from the swing prediction (eqs. (3.28)-(3.33)).
    kp_N, kd_N_s : sequence of 3 floats
        Diagonals of K_p^oscil [N] and K_d^oscil [N s].

    Returns
    -------
    ndarray (3,)
    """
    a = [np.ravel(v).astype(float) for v in (quad_position, quad_velocity, payload_position, payload_velocity,
                                             ref_quad_position, ref_quad_velocity, ref_payload_position,
                                             ref_payload_velocity)]
    c = (a[2] - a[0]).tolist()
    cdot = (a[3] - a[1]).tolist()
    cd = (a[6] - a[4]).tolist()
    cddot = (a[7] - a[5]).tolist()
    return np.array(oscillation_force_scalar(c, cdot, cd, cddot, tuple(kp_N), tuple(kd_N_s)))
