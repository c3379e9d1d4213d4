"""Differential-flatness feedforward of thesis Appendix A (NED, U^df < 0).

From the reference acceleration, jerk and snap of the quadrotor and its yaw
(with rate and acceleration), compute the flat attitude ``R^df_IQ`` (eqs.
(A.2)-(A.12)), the body rate ``omega^Qdf`` (eqs. (A.13)-(A.30)) and the body
angular acceleration ``omegadot^Qdf`` (eqs. (A.31)-(A.40)) that feed eq. (3.42).

Two corrections to the appendix, both checked against finite differences of
the flat attitude in ``tests/unit/companion/test_control_flatness.py``:

* eq. (A.10) ``y = z x x_C`` is normalised (it is a unit axis only if z is
  perpendicular to x_C);
* eqs. (A.29) and (A.40) take ``r = psidot z_z`` and ``alpha_3 = psiddot z_z``
  from the claim that omega^QC has no z_Q component. For the C -> D -> Q
  decomposition (x then y rotation) that component is ``phidot sin(theta)``,
  which is not zero when roll and pitch both change. We compute r and
  alpha_3 exactly from ``r = y . xdot`` (``omega^x = R^T Rdot``); they reduce
  to the appendix's values when that term vanishes (e.g. planar motion).

The thrust-to-mass ratio cancels out of the rates (``m^q / U^df`` in (A.16)),
so no mass is needed. Pure scalar math: one call costs a few microseconds.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import GRAVITY_M_S2


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def flat_state(ax, ay, az, jx, jy, jz, sx, sy, sz, yaw, yaw_rate, yaw_acc, g):
    """Scalar core: flat attitude axes, body rate and body angular acceleration.

    Parameters
    ----------
    ax..az : reference acceleration [m/s^2] (NED); jx..jz jerk [m/s^3]; sx..sz snap [m/s^4]
    yaw, yaw_rate, yaw_acc : psi^Qd [rad], its rate [rad/s] and acceleration [rad/s^2]
    g : gravity [m/s^2] (``g_vec = [0, 0, g]``)

    Returns
    -------
    (x, y, z, omega, omegadot) : tuples
        x, y, z: columns of ``R^df_IQ`` (eq. (A.2)); omega = (p, q, r) [rad/s] and
        omegadot = (alpha_1, alpha_2, alpha_3) [rad/s^2], both in F_Q.
    """
    # (A.4)-(A.6): t = rddot - g = (U/m) z, U < 0
    tx, ty, tz = ax, ay, az - g
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    if n < 1e-9:
        raise ValueError("reference acceleration equals gravity: thrust direction undefined")
    z = (-tx / n, -ty / n, -tz / n)
    u_m = -n                                   # U^df / m^q, eq. (A.5)
    cy, sy_ = math.cos(yaw), math.sin(yaw)
    xc = (cy, sy_, 0.0)                        # (A.11)
    w = _cross(z, xc)                          # (A.10), normalised below
    nu = math.sqrt(_dot(w, w))
    if nu < 1e-9:
        raise ValueError("thrust axis parallel to the yaw heading (pitch 90 deg)")
    y = (w[0] / nu, w[1] / nu, w[2] / nu)
    x = _cross(y, z)                           # (A.12)
    jerk = (jx, jy, jz)
    # (A.15)-(A.16): Udot/m = j.z ; h1 = omega_I x z = zdot = (m/U)(j - (j.z) z)
    jz_ = _dot(jerk, z)
    h1 = ((jx - jz_ * z[0]) / u_m, (jy - jz_ * z[1]) / u_m, (jz - jz_ * z[2]) / u_m)
    # (A.20)-(A.21): [q, -p, 0] = R^T h1
    q = _dot(x, h1)
    p = -_dot(y, h1)
    # r exactly: r = y . xdot = -x . ydot, with y = w/|w|, w = z x x_C
    xcd = (-sy_ * yaw_rate, cy * yaw_rate, 0.0)
    zd = h1
    wd_a = _cross(zd, xc)
    wd_b = _cross(z, xcd)
    wd = (wd_a[0] + wd_b[0], wd_a[1] + wd_b[1], wd_a[2] + wd_b[2])
    nud = _dot(y, wd)
    yd = ((wd[0] - nud * y[0]) / nu, (wd[1] - nud * y[1]) / nu, (wd[2] - nud * y[2]) / nu)
    r = -_dot(x, yd)
    # omega in F_I: omega_I = R omega_Q
    om = (x[0] * p + y[0] * q + z[0] * r,
          x[1] * p + y[1] * q + z[1] * r,
          x[2] * p + y[2] * q + z[2] * r)
    # (A.31)-(A.33) (divided by m): s = Uddot z + U h2 + 2 Udot h1 + U omega x h1
    udot = jz_
    oxh1 = _cross(om, h1)                      # omega x (omega x z)
    snap = (sx, sy, sz)
    uddot = _dot(snap, z) - u_m * _dot(z, oxh1)
    h2 = ((sx - uddot * z[0] - 2.0 * udot * h1[0] - u_m * oxh1[0]) / u_m,
          (sy - uddot * z[1] - 2.0 * udot * h1[1] - u_m * oxh1[1]) / u_m,
          (sz - uddot * z[2] - 2.0 * udot * h1[2] - u_m * oxh1[2]) / u_m)
    # (A.34)-(A.36): [alpha_2, -alpha_1, 0] = R^T h2
    a2 = _dot(x, h2)
    a1 = -_dot(y, h2)
    # alpha_3 = d/dt r = -(xdot . ydot + x . yddot), exact
    zdd = (h2[0] + oxh1[0], h2[1] + oxh1[1], h2[2] + oxh1[2])   # zddot = omegadot x z + omega x zdot
    xcdd = (-sy_ * yaw_acc - cy * yaw_rate * yaw_rate, cy * yaw_acc - sy_ * yaw_rate * yaw_rate, 0.0)
    t1 = _cross(zdd, xc)
    t2 = _cross(zd, xcd)
    t3 = _cross(z, xcdd)
    wdd = (t1[0] + 2.0 * t2[0] + t3[0], t1[1] + 2.0 * t2[1] + t3[1], t1[2] + 2.0 * t2[2] + t3[2])
    nudd = (_dot(wd, wd) + _dot(w, wdd) - nud * nud) / nu
    ydd = ((wdd[0] - nudd * y[0] - 2.0 * nud * yd[0]) / nu,
           (wdd[1] - nudd * y[1] - 2.0 * nud * yd[1]) / nu,
           (wdd[2] - nudd * y[2] - 2.0 * nud * yd[2]) / nu)
    xd = _cross(om, x)                         # xdot = omega_I x x
    a3 = -(_dot(xd, yd) + _dot(x, ydd))
    return x, y, z, (p, q, r), (a1, a2, a3)


def flat_feedforward(acceleration, jerk, snap, yaw_rad=0.0, yaw_rate_rad_s=0.0,
                     yaw_acc_rad_s2=0.0, g=GRAVITY_M_S2):
    """Flat attitude, body rate and angular acceleration of Appendix A.

    Parameters
    ----------
    acceleration, jerk, snap : array_like (3,)
        Reference quadrotor acceleration [m/s^2], jerk [m/s^3], snap [m/s^4] (NED).
    yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2 : float
        Desired yaw psi^Qd and its first two derivatives.
    g : float
        Gravity [m/s^2].

    Returns
    -------
    R_df : ndarray (3, 3)
        Flat attitude ``R^df_IQ`` (eq. (A.2)).
    omega : ndarray (3,)
        ``omega^Qdf`` [rad/s] in F_Q (eqs. (A.21), (A.29) exact form).
    omegadot : ndarray (3,)
        ``omegadot^Qdf`` [rad/s^2] in F_Q (eqs. (A.35)-(A.40) exact form).
    """
    a = [float(v) for v in np.ravel(acceleration)]
    j = [float(v) for v in np.ravel(jerk)]
    s = [float(v) for v in np.ravel(snap)]
    x, y, z, om, omd = flat_state(a[0], a[1], a[2], j[0], j[1], j[2], s[0], s[1], s[2],
                                  float(yaw_rad), float(yaw_rate_rad_s), float(yaw_acc_rad_s2), float(g))
    return np.array([x, y, z]).T, np.array(om), np.array(omd)
