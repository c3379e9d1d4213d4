"""The quadrotor-slung-load plant of thesis sec. 3.2: dynamics, motors, disturbances, integrators.

Two rigid bodies, the quadrotor (mass ``m^q``, inertia ``J^q``) and the payload
(``m^p``, ``J^p``), joined by ``N >= 1`` massless elastic, damped, tension-only
cables mounted at arbitrary points on both bodies (Newton-Euler equations
(3.5)-(3.19)). NED inertial frame, FRD body frames, quaternions (w, x, y, z)
body-to-NED (``companion.frames``).

State vector (30 floats, the thesis's core state of sec. 3.2.1 plus rotor speeds)::

    0:3 r^q  3:6 v^q  6:9 r^p  9:12 v^p  12:15 omega^Q  15:18 omega^P
    18:22 q^Q  22:26 q^P  26:30 Omega_0..3 (actual rotor speeds [RPM])

Inputs are the four motor RPM commands, held over ``step(dt, rpm)`` and clipped
to ``[rpm_min, rpm_max]``. Rotor ``i`` produces thrust ``k_t Omega_i^2`` along
``-z_Q`` (eq. (3.46)) and reaction moment ``+-k_q Omega_i^2`` about ``z_Q``
(eq. (3.47)); their sum is eq. (3.48), taken from
:func:`companion.control.allocation.mixer_matrix` so that the plant and the
controllers' allocation agree by construction. With the optional rotor lag
(:class:`PlantConfig.motor_lag`) the actual speeds follow the commands through
``dOmega/dt = (Omega_cmd - Omega) / tau`` with ``tau = tau_up`` when speeding up
and ``tau_down`` when slowing down.

Two implementations of the same right-hand side are kept and compared in the
tests: a numba-compiled scalar kernel (used by the fixed-step RK4 path and by
hover settling) and a plain numpy one (used by the ``"reference"`` mode with
``scipy.integrate.solve_ivp``, the analogue of the thesis's ode15s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from companion.control.allocation import mixer_matrix
from companion.control.interface import Measurement
from companion.frames import quat_multiply, quat_to_rotation
from companion.params import VehicleParams
from sim_bridge.plant.config import PlantConfig

__all__ = ["Plant", "PlantConfig", "PlantState", "NX", "reference_rhs", "pack_parameters"]

# ---------------------------------------------------------------------------
# State and parameter layouts (module constants are compile-time constants in numba)
# ---------------------------------------------------------------------------
RQ, VQ, RP, VP, WQ, WP, QQ, QP, OM = 0, 3, 6, 9, 12, 15, 18, 22, 26
NX = 30

P_MQ, P_MP, P_JQ, P_JP, P_G = 0, 1, 2, 5, 8
P_MIX = 9            # 16 entries, eq. (3.48) row-major
P_WIND = 25          # 3
P_GUST = 28          # 3
P_GUSTW = 31         # gust angular frequency 2 pi / period [rad/s]
P_DRAG = 32          # payload quadratic drag coefficient
P_TAUUP, P_TAUDN, P_LAG = 33, 34, 35
P_NC = 36            # number of cables
P_MODE = 37          # 0: motors; 1: Algorithm-3 hover settling
P_SETTLE_LIN, P_SETTLE_ANG = 38, 39
P_STRICT = 40        # 1: no tension while l < l0
P_RPMMIN, P_RPMMAX = 41, 42
P_MOTOR_STOP = 43    # 1: motors stopped (disarmed): rotor speed commands 0
P_GROUND = 44        # 1: ground contact enabled
P_GZ = 45            # NED z of the ground plane [m]
P_GEAR_K, P_GEAR_B = 46, 47       # per-foot normal stiffness [N/m] and damping [N s/m]
P_GEAR_H, P_GEAR_W = 48, 49       # feet at (+-w, +-w, h) in the quadrotor body frame [m]
P_MU, P_CFR = 50, 51              # Coulomb friction coefficient, largest friction slope [N s/m]
P_PL_R, P_PL_K, P_PL_B = 52, 53, 54   # payload bottom below its CoM [m], stiffness, damping
P_QDRAG = 55         # quadrotor quadratic airframe drag coefficient (vehicle file [aerodynamics]; 0: off)
P_CAB = 56           # cables: l0, k, b, r_Q^{qN} (3), r_P^{pN} (3)
CAB_STRIDE = 9

#: Relative damping used only while settling (Algorithm 3) [1/s]: velocity-
#: proportional, so it vanishes at rest and does not move the equilibrium; it
#: only makes pendulum modes (undamped by the axial cable damping) die out.
SETTLE_LINEAR_DAMPING_1_S = 4.0
SETTLE_ANGULAR_DAMPING_1_S = 20.0


def pack_parameters(vehicle: VehicleParams, config: PlantConfig, settling: bool = False) -> np.ndarray:
    """Flat float64 parameter vector read by both right-hand sides.

    Parameters
    ----------
    vehicle : VehicleParams
        Table 3.1 parameters.
    config : PlantConfig
        Disturbances and cable model.
    settling : bool
        Algorithm 3's hover settling: ``F = (m^q + m^p) g``, ``m_Q^T = -m^{Cq}``,
        no disturbances, no rotor lag, added relative damping.
    """
    n = len(vehicle.cables)
    p = np.zeros(P_CAB + CAB_STRIDE * n)
    p[P_MQ], p[P_MP] = vehicle.quad_mass_kg, vehicle.payload_mass_kg
    p[P_JQ:P_JQ + 3] = vehicle.quad_inertia_kg_m2
    p[P_JP:P_JP + 3] = vehicle.payload_inertia_kg_m2
    p[P_G] = vehicle.gravity_m_s2
    p[P_MIX:P_MIX + 16] = mixer_matrix(vehicle).ravel()
    p[P_RPMMIN], p[P_RPMMAX] = vehicle.rpm_min, vehicle.rpm_max
    p[P_NC] = n
    p[P_STRICT] = 1.0 if config.cable_model == "strict" else 0.0
    if config.ground_z_m is not None:
        p[P_GROUND] = 1.0
        p[P_GZ] = config.ground_z_m
        p[P_GEAR_K], p[P_GEAR_B] = config.gear_stiffness_N_per_m, config.gear_damping_N_s_per_m
        p[P_GEAR_H], p[P_GEAR_W] = config.gear_height_m, config.gear_half_width_m
        p[P_MU], p[P_CFR] = config.ground_friction_coefficient, config.friction_damping_N_s_per_m
        p[P_PL_R] = config.payload_bottom_m
        p[P_PL_K], p[P_PL_B] = config.payload_contact_stiffness_N_per_m, config.payload_contact_damping_N_s_per_m
    for i, c in enumerate(vehicle.cables):
        o = P_CAB + CAB_STRIDE * i
        p[o], p[o + 1], p[o + 2] = c.unstretched_length_m, c.stiffness_N_per_m, c.damping_N_s_per_m
        p[o + 3:o + 6] = c.quad_attachment_m
        p[o + 6:o + 9] = c.payload_attachment_m
    if settling:
        p[P_GROUND] = 0.0
        p[P_MODE] = 1.0
        p[P_SETTLE_LIN] = SETTLE_LINEAR_DAMPING_1_S
        p[P_SETTLE_ANG] = SETTLE_ANGULAR_DAMPING_1_S
        return p
    p[P_WIND:P_WIND + 3] = config.wind_velocity_m_s
    p[P_GUST:P_GUST + 3] = config.gust_vector_m_s
    p[P_GUSTW] = 2.0 * math.pi / config.wind_gust_period_s
    p[P_DRAG] = config.payload_drag_coefficient_N_s2_m2
    p[P_QDRAG] = getattr(vehicle, "quad_drag_coefficient_N_s2_m2", 0.0)
    p[P_TAUUP], p[P_TAUDN] = vehicle.motor_tau_up_s, vehicle.motor_tau_down_s
    lag = config.motor_lag
    if lag is None:
        lag = vehicle.motor_tau_up_s > 0.0 or vehicle.motor_tau_down_s > 0.0
    p[P_LAG] = 1.0 if lag else 0.0
    return p


# ---------------------------------------------------------------------------
# numba kernel: scalar code, no allocation in the hot loop
# ---------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _dcm(w, x, y, z):
    """``R_IQ`` of eq. (3.2) from a (not necessarily unit) quaternion, as 9 scalars."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w /= n
    x /= n
    y /= n
    z /= n
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


@njit(cache=True, inline="always")
def _cable(x, p, o, strict, a00, a01, a02, a10, a11, a12, a20, a21, a22,
           b00, b01, b02, b10, b11, b12, b20, b21, b22, wqx, wqy, wqz, wpx, wpy, wpz):
    """One cable (parameters at ``p[o:]``): length, unit vector, tension and mount points.

    Eqs. (3.9)-(3.14): returns ``(l, e_x, e_y, e_z, T, R_IQ r_Q^{qN}, R_IP r_P^{pN})``
    with ``T = 0`` for a slack cable (and ``l <= 0`` degenerate: ``T = 0``, ``e = 0``).
    """
    l0 = p[o]
    k = p[o + 1]
    b = p[o + 2]
    qx, qy, qz = p[o + 3], p[o + 4], p[o + 5]
    px, py, pz = p[o + 6], p[o + 7], p[o + 8]
    # R_IQ r_Q^{qN}, R_IP r_P^{pN}
    qix = a00 * qx + a01 * qy + a02 * qz
    qiy = a10 * qx + a11 * qy + a12 * qz
    qiz = a20 * qx + a21 * qy + a22 * qz
    pix = b00 * px + b01 * py + b02 * pz
    piy = b10 * px + b11 * py + b12 * pz
    piz = b20 * px + b21 * py + b22 * pz
    # eq. (3.11)
    rx = x[RP] + pix - qix - x[RQ]
    ry = x[RP + 1] + piy - qiy - x[RQ + 1]
    rz = x[RP + 2] + piz - qiz - x[RQ + 2]
    l = math.sqrt(rx * rx + ry * ry + rz * rz)   # eq. (3.10)
    if l <= 0.0:
        return l, 0.0, 0.0, 0.0, 0.0, qix, qiy, qiz, pix, piy, piz
    ex = rx / l                                   # eq. (3.12)
    ey = ry / l
    ez = rz / l
    # eq. (3.14): attachment-point velocities, omega x r in the body frame, then R
    cqx = wqy * qz - wqz * qy
    cqy = wqz * qx - wqx * qz
    cqz = wqx * qy - wqy * qx
    cpx = wpy * pz - wpz * py
    cpy = wpz * px - wpx * pz
    cpz = wpx * py - wpy * px
    dvx = x[VP] + b00 * cpx + b01 * cpy + b02 * cpz - x[VQ] - (a00 * cqx + a01 * cqy + a02 * cqz)
    dvy = x[VP + 1] + b10 * cpx + b11 * cpy + b12 * cpz - x[VQ + 1] - (a10 * cqx + a11 * cqy + a12 * cqz)
    dvz = x[VP + 2] + b20 * cpx + b21 * cpy + b22 * cpz - x[VQ + 2] - (a20 * cqx + a21 * cqy + a22 * cqz)
    ldot = dvx * ex + dvy * ey + dvz * ez         # eq. (3.13)
    tension = k * (l - l0) + b * ldot             # eq. (3.9)
    if tension < 0.0 or (strict and l < l0):
        tension = 0.0
    return l, ex, ey, ez, tension, qix, qiy, qiz, pix, piy, piz


@njit(cache=True, inline="always")
def _contact_force(depth, depth_rate, vx, vy, k, b, mu, cfr):
    """Ground reaction on one contact point (NED): spring-damper normal force and Coulomb friction.

    ``depth`` [m] is how far the point is below the ground plane (> 0 in contact),
    ``depth_rate`` its rate, ``vx, vy`` its horizontal velocity. The normal force
    ``N = max(0, k depth + b depth_rate)`` pushes up (-z); friction opposes sliding
    with magnitude ``min(mu N, cfr |v_t|)``: Coulomb's law, and below the speed
    ``mu N / cfr`` a viscous stick of slope ``cfr`` (bounded, so that the explicit
    integrator stays stable however hard the impact). Returns ``(fx, fy, fz)``.
    """
    if depth <= 0.0:
        return 0.0, 0.0, 0.0
    n = k * depth + b * depth_rate
    if n <= 0.0:
        return 0.0, 0.0, 0.0
    v = math.sqrt(vx * vx + vy * vy)
    if v * cfr <= mu * n:
        return -cfr * vx, -cfr * vy, -n
    s = mu * n / v
    return -s * vx, -s * vy, -n


@njit(cache=True, inline="always")
def _gear_wrench(x, p, a00, a01, a02, a10, a11, a12, a20, a21, a22, wqx, wqy, wqz):
    """Ground reaction on the quadrotor's four feet: total inertial force and body-frame moment.

    Feet at ``(+-w, +-w, h)`` in the body frame (FRD, h below the centre of mass).
    Returns ``(fx, fy, fz, mx, my, mz)``; all zero when no foot touches.
    """
    fx = 0.0
    fy = 0.0
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    w = p[P_GEAR_W]
    h = p[P_GEAR_H]
    gz = p[P_GZ]
    for i in range(4):
        bx = w if i < 2 else -w
        by = w if (i % 2) == 0 else -w
        bz = h
        # foot position below the ground plane (depth) first: cheap rejection
        rz = a20 * bx + a21 * by + a22 * bz
        depth = x[RQ + 2] + rz - gz
        if depth <= 0.0:
            continue
        rx = a00 * bx + a01 * by + a02 * bz
        ry = a10 * bx + a11 * by + a12 * bz
        # foot velocity: v + R (omega x r_body)
        cx = wqy * bz - wqz * by
        cy = wqz * bx - wqx * bz
        cz = wqx * by - wqy * bx
        vx = x[VQ] + a00 * cx + a01 * cy + a02 * cz
        vy = x[VQ + 1] + a10 * cx + a11 * cy + a12 * cz
        vz = x[VQ + 2] + a20 * cx + a21 * cy + a22 * cz
        ffx, ffy, ffz = _contact_force(depth, vz, vx, vy, p[P_GEAR_K], p[P_GEAR_B], p[P_MU], p[P_CFR])
        fx += ffx
        fy += ffy
        fz += ffz
        # moment (R r_body) x F, inertial
        mx += ry * ffz - rz * ffy
        my += rz * ffx - rx * ffz
        mz += rx * ffy - ry * ffx
    # to the body frame: R^T m
    return (fx, fy, fz, a00 * mx + a10 * my + a20 * mz, a01 * mx + a11 * my + a21 * mz,
            a02 * mx + a12 * my + a22 * mz)


@njit(cache=True)
def _rhs(t, x, p, u, dx):
    """Time derivative of the state, eqs. (3.5)-(3.18), (3.46)-(3.48), written into ``dx``.

    ``u`` holds the four (clipped) RPM commands; in settling mode it is unused.
    """
    mq = p[P_MQ]
    mp = p[P_MP]
    g = p[P_G]
    # attitudes, eq. (3.2)
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = _dcm(x[QQ], x[QQ + 1], x[QQ + 2], x[QQ + 3])
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = _dcm(x[QP], x[QP + 1], x[QP + 2], x[QP + 3])
    wqx, wqy, wqz = x[WQ], x[WQ + 1], x[WQ + 2]
    wpx, wpy, wpz = x[WP], x[WP + 1], x[WP + 2]
    # cable forces and moments, eqs. (3.8)-(3.17); moments accumulated in F_I
    fcx = 0.0
    fcy = 0.0
    fcz = 0.0
    mqx = 0.0
    mqy = 0.0
    mqz = 0.0
    mpx = 0.0
    mpy = 0.0
    mpz = 0.0
    strict = p[P_STRICT] > 0.5
    for c in range(int(p[P_NC])):
        l, ex, ey, ez, tension, qix, qiy, qiz, pix, piy, piz = _cable(
            x, p, P_CAB + CAB_STRIDE * c, strict, a00, a01, a02, a10, a11, a12, a20, a21, a22,
            b00, b01, b02, b10, b11, b12, b20, b21, b22, wqx, wqy, wqz, wpx, wpy, wpz)
        if l <= 0.0:
            continue
        tx = tension * ex
        ty = tension * ey
        tz = tension * ez
        fcx += tx                                     # eq. (3.8)
        fcy += ty
        fcz += tz
        mqx += qiy * tz - qiz * ty                    # eq. (3.16), inertial
        mqy += qiz * tx - qix * tz
        mqz += qix * ty - qiy * tx
        mpx -= piy * tz - piz * ty                    # eq. (3.17), inertial
        mpy -= piz * tx - pix * tz
        mpz -= pix * ty - piy * tx
    # resolve tension moments in the body frames: R_QI = R_IQ^T, eq. (3.3)
    mcqx = a00 * mqx + a10 * mqy + a20 * mqz
    mcqy = a01 * mqx + a11 * mqy + a21 * mqz
    mcqz = a02 * mqx + a12 * mqy + a22 * mqz
    mcpx = b00 * mpx + b10 * mpy + b20 * mpz
    mcpy = b01 * mpx + b11 * mpy + b21 * mpz
    mcpz = b02 * mpx + b12 * mpy + b22 * mpz

    jqx, jqy, jqz = p[P_JQ], p[P_JQ + 1], p[P_JQ + 2]
    jpx, jpy, jpz = p[P_JP], p[P_JP + 1], p[P_JP + 2]
    # external payload force (wind drag) and inputs
    fpx = 0.0
    fpy = 0.0
    fpz = 0.0
    if p[P_MODE] > 0.5:
        # Algorithm 3: F = (m^q + m^p) g, m_Q^T = -m^{Cq}, plus relative damping
        thrust = (mq + mp) * g
        mtx = -mcqx
        mty = -mcqy
        mtz = -mcqz
        cl = p[P_SETTLE_LIN] * mp
        fpx = -cl * (x[VP] - x[VQ])
        fpy = -cl * (x[VP + 1] - x[VQ + 1])
        fpz = -cl * (x[VP + 2] - x[VQ + 2])
        ca = p[P_SETTLE_ANG]
        mcpx -= ca * jpx * wpx
        mcpy -= ca * jpy * wpy
        mcpz -= ca * jpz * wpz
        for i in range(4):
            dx[OM + i] = 0.0
        # the damping pair acts equal and opposite on the quadrotor
        fqx = -fpx
        fqy = -fpy
        fqz = -fpz
    else:
        fqx = 0.0
        fqy = 0.0
        fqz = 0.0
        lag = p[P_LAG] > 0.5
        thrust = 0.0
        mtx = 0.0
        mty = 0.0
        mtz = 0.0
        for i in range(4):
            if lag:
                om = x[OM + i]
                err = u[i] - om
                tau = p[P_TAUUP] if err > 0.0 else p[P_TAUDN]
                dx[OM + i] = err / tau if tau > 0.0 else 0.0
            else:
                om = u[i]
                dx[OM + i] = 0.0
            s = om * om
            thrust += p[P_MIX + i] * s                # eq. (3.48)
            mtx += p[P_MIX + 4 + i] * s
            mty += p[P_MIX + 8 + i] * s
            mtz += p[P_MIX + 12 + i] * s
        cd = p[P_DRAG]
        if cd > 0.0:
            sg = math.sin(p[P_GUSTW] * t)
            ax = p[P_WIND] + p[P_GUST] * sg - x[VP]
            ay = p[P_WIND + 1] + p[P_GUST + 1] * sg - x[VP + 1]
            az = p[P_WIND + 2] + p[P_GUST + 2] * sg - x[VP + 2]
            sp = cd * math.sqrt(ax * ax + ay * ay + az * az)
            fpx = sp * ax
            fpy = sp * ay
            fpz = sp * az
        cq = p[P_QDRAG]
        if cq > 0.0:
            # airframe drag of the quadrotor against the air (wind included), f = c |v_air| v_air: not a
            # thesis model (its plant has none, c = 0); PX4's own simulators have some
            sg = math.sin(p[P_GUSTW] * t)
            ax = p[P_WIND] + p[P_GUST] * sg - x[VQ]
            ay = p[P_WIND + 1] + p[P_GUST + 1] * sg - x[VQ + 1]
            az = p[P_WIND + 2] + p[P_GUST + 2] * sg - x[VQ + 2]
            sq = cq * math.sqrt(ax * ax + ay * ay + az * az)
            fqx += sq * ax
            fqy += sq * ay
            fqz += sq * az
        if p[P_GROUND] > 0.5:
            # ground contact: landing gear of the quadrotor, the payload's bottom (force at its CoM)
            gfx, gfy, gfz, gmx, gmy, gmz = _gear_wrench(x, p, a00, a01, a02, a10, a11, a12, a20, a21, a22,
                                                        wqx, wqy, wqz)
            fqx += gfx
            fqy += gfy
            fqz += gfz
            mcqx += gmx
            mcqy += gmy
            mcqz += gmz
            pfx, pfy, pfz = _contact_force(x[RP + 2] + p[P_PL_R] - p[P_GZ], x[VP + 2], x[VP], x[VP + 1],
                                           p[P_PL_K], p[P_PL_B], p[P_MU], p[P_CFR])
            fpx += pfx
            fpy += pfy
            fpz += pfz

    # translational kinematics and eqs. (3.5), (3.7)
    for i in range(3):
        dx[RQ + i] = x[VQ + i]
        dx[RP + i] = x[VP + i]
    dx[VQ] = (-thrust * a02 + fcx + fqx) / mq
    dx[VQ + 1] = (-thrust * a12 + fcy + fqy) / mq
    dx[VQ + 2] = g + (-thrust * a22 + fcz + fqz) / mq
    dx[VP] = (-fcx + fpx) / mp
    dx[VP + 1] = (-fcy + fpy) / mp
    dx[VP + 2] = g + (-fcz + fpz) / mp
    # eq. (3.6) with eq. (3.15): J w_dot = m - w x J w (diagonal inertia)
    dx[WQ] = (mtx + mcqx - (wqy * jqz * wqz - wqz * jqy * wqy)) / jqx
    dx[WQ + 1] = (mty + mcqy - (wqz * jqx * wqx - wqx * jqz * wqz)) / jqy
    dx[WQ + 2] = (mtz + mcqz - (wqx * jqy * wqy - wqy * jqx * wqx)) / jqz
    dx[WP] = (mcpx - (wpy * jpz * wpz - wpz * jpy * wpy)) / jpx
    dx[WP + 1] = (mcpy - (wpz * jpx * wpx - wpx * jpz * wpz)) / jpy
    dx[WP + 2] = (mcpz - (wpx * jpy * wpy - wpy * jpx * wpx)) / jpz
    # eq. (3.18): q_dot = 1/2 q (x) [0, w]  (eq. (3.19))
    _quat_rate(x, QQ, wqx, wqy, wqz, dx)
    _quat_rate(x, QP, wpx, wpy, wpz, dx)


@njit(cache=True, inline="always")
def _quat_rate(x, o, wx, wy, wz, dx):
    """eq. (3.18) with the product (3.19): ``q_dot = 1/2 q (x) [0, w]`` for the quaternion at ``x[o:o+4]``."""
    qw = x[o]
    qx = x[o + 1]
    qy = x[o + 2]
    qz = x[o + 3]
    dx[o] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[o + 1] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[o + 2] = 0.5 * (qw * wy + qz * wx - qx * wz)
    dx[o + 3] = 0.5 * (qw * wz + qx * wy - qy * wx)


@njit(cache=True, inline="always")
def _normalise_quaternions(x):
    for o in (QQ, QP):
        n = math.sqrt(x[o] ** 2 + x[o + 1] ** 2 + x[o + 2] ** 2 + x[o + 3] ** 2)
        for i in range(4):
            x[o + i] /= n


@njit(cache=True)
def _prepare_inputs(x, p, rpm, u):
    """Clip the RPM commands into ``u`` and set non-lagging rotor states; False if non-finite."""
    lo = p[P_RPMMIN]
    hi = p[P_RPMMAX]
    lag = p[P_LAG] > 0.5
    stop = p[P_MOTOR_STOP] > 0.5
    for i in range(4):
        r = rpm[i]
        if not math.isfinite(r):
            return False
        r = 0.0 if stop else min(max(r, lo), hi)
        u[i] = r
        if lag:
            # a zero time constant in this direction means an instant change
            tau = p[P_TAUUP] if r > x[OM + i] else p[P_TAUDN]
            if tau <= 0.0:
                x[OM + i] = r
        else:
            x[OM + i] = r
    return True


@njit(cache=True)
def rk4_advance(x, p, rpm, u, t0, dt, h_max, work):
    """Advance ``x`` in place by ``dt`` with classical RK4 in equal steps ``<= h_max``.

    Returns 0 on success, -1 for a bad ``dt``, -2 for non-finite commands,
    1 if the state became non-finite. Quaternions are renormalised every step.
    """
    if not (dt > 0.0 and math.isfinite(dt)):
        return -1
    if not _prepare_inputs(x, p, rpm, u):
        return -2
    n = int(math.ceil(dt / h_max - 1e-9))
    if n < 1:
        n = 1
    h = dt / n
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    nx = x.shape[0]
    t = t0
    for s in range(n):
        _rhs(t, x, p, u, k1)
        for i in range(nx):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _rhs(t + 0.5 * h, xt, p, u, k2)
        for i in range(nx):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _rhs(t + 0.5 * h, xt, p, u, k3)
        for i in range(nx):
            xt[i] = x[i] + h * k3[i]
        _rhs(t + h, xt, p, u, k4)
        h6 = h / 6.0
        for i in range(nx):
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        _normalise_quaternions(x)
        t = t0 + (s + 1) * h
    for i in range(nx):
        if not math.isfinite(x[i]):
            return 1
    return 0


@njit(cache=True)
def _fd_jacobian(t, x, p, u, jac, f0, f1, xp):
    """Forward-difference Jacobian of the compiled RHS into ``jac`` (Newton matrix of the reference mode)."""
    n = x.shape[0]
    _rhs(t, x, p, u, f0)
    for j in range(n):
        xp[j] = x[j]
    for j in range(n):
        h = 1.49e-8 * max(1.0, abs(x[j]))
        xp[j] = x[j] + h
        _rhs(t, xp, p, u, f1)
        xp[j] = x[j]
        for i in range(n):
            jac[i, j] = (f1[i] - f0[i]) / h


@njit(cache=True)
def rhs_out(t, x, p, u, dx):
    """Jitted RHS callable from Python (tests compare it with :func:`reference_rhs`)."""
    _rhs(t, x, p, u, dx)


@njit(cache=True)
def _swing_angle_deg(x, p):
    """Eq. (3.49): angle [deg] between ``r_p - R_IQ r_Q^{q1} - r_q`` and the inertial z axis."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = _dcm(x[QQ], x[QQ + 1], x[QQ + 2], x[QQ + 3])
    qx, qy, qz = p[P_CAB + 3], p[P_CAB + 4], p[P_CAB + 5]
    cx = x[RP] - (a00 * qx + a01 * qy + a02 * qz) - x[RQ]
    cy = x[RP + 1] - (a10 * qx + a11 * qy + a12 * qz) - x[RQ + 1]
    cz = x[RP + 2] - (a20 * qx + a21 * qy + a22 * qz) - x[RQ + 2]
    cn = math.sqrt(cx * cx + cy * cy + cz * cz)
    if cn == 0.0:
        return math.nan
    return math.degrees(math.acos(min(1.0, max(-1.0, cz / cn))))


@njit(cache=True)
def diagnostics_into(x, p, u, out):
    """``out = [swing_angle_deg, thrust_0..3 [N], T_1..T_N [N], l_1..l_N [m]]``, eqs. (3.9), (3.46), (3.49)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = _dcm(x[QQ], x[QQ + 1], x[QQ + 2], x[QQ + 3])
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = _dcm(x[QP], x[QP + 1], x[QP + 2], x[QP + 3])
    nc = int(p[P_NC])
    out[0] = _swing_angle_deg(x, p)                  # eq. (3.49)
    for i in range(4):
        om = x[OM + i]
        out[1 + i] = p[P_MIX + i] * om * om
    wqx, wqy, wqz = x[WQ], x[WQ + 1], x[WQ + 2]
    wpx, wpy, wpz = x[WP], x[WP + 1], x[WP + 2]
    strict = p[P_STRICT] > 0.5
    for c in range(nc):
        l, _, _, _, tension, _, _, _, _, _, _ = _cable(
            x, p, P_CAB + CAB_STRIDE * c, strict, a00, a01, a02, a10, a11, a12, a20, a21, a22,
            b00, b01, b02, b10, b11, b12, b20, b21, b22, wqx, wqy, wqz, wpx, wpy, wpz)
        out[5 + nc + c] = l
        out[5 + c] = tension


# ---------------------------------------------------------------------------
# numpy reference right-hand side (used by the solve_ivp mode)
# ---------------------------------------------------------------------------
def _rotation(q: np.ndarray) -> np.ndarray:
    """``R_IQ`` of eq. (3.2) for a quaternion normalised first (solve_ivp's states drift off unit norm)."""
    return quat_to_rotation(q / math.sqrt(float(q @ q)))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def reference_cable_terms(x: np.ndarray, p: np.ndarray, r_iq: np.ndarray | None = None,
                          r_ip: np.ndarray | None = None):
    """Cable tensions, lengths, total force and body moments, eqs. (3.8)-(3.17), in numpy.

    Returns
    -------
    tensions : ndarray (N,) [N]
    lengths : ndarray (N,) [m]
    f_c : ndarray (3,) [N]
        Sum of tension forces on the quadrotor, inertial (eq. (3.8)).
    m_cq, m_cp : ndarray (3,) [N m]
        Tension moments on quadrotor and payload in their body frames (eqs. (3.16), (3.17)).
    """
    r_iq = _rotation(x[QQ:QQ + 4]) if r_iq is None else r_iq
    r_ip = _rotation(x[QP:QP + 4]) if r_ip is None else r_ip
    nc = int(p[P_NC])
    tensions, lengths = np.zeros(nc), np.zeros(nc)
    f_c, mq_i, mp_i = np.zeros(3), np.zeros(3), np.zeros(3)
    v_q, v_p = x[VQ:VQ + 3], x[VP:VP + 3]
    w_q, w_p = x[WQ:WQ + 3], x[WP:WP + 3]
    strict = p[P_STRICT] > 0.5
    for c in range(nc):
        o = P_CAB + CAB_STRIDE * c
        l0, k, b = p[o], p[o + 1], p[o + 2]
        r_qn, r_pn = p[o + 3:o + 6], p[o + 6:o + 9]
        rq_i, rp_i = r_iq @ r_qn, r_ip @ r_pn
        r_pq = x[RP:RP + 3] + rp_i - rq_i - x[RQ:RQ + 3]                       # eq. (3.11)
        l = math.sqrt(float(r_pq @ r_pq))                                     # eq. (3.10)
        lengths[c] = l
        if l <= 0.0:
            continue
        e = r_pq / l                                                          # eq. (3.12)
        v_qn = v_q + r_iq @ _cross(w_q, r_qn)                                 # eq. (3.14)
        v_pn = v_p + r_ip @ _cross(w_p, r_pn)
        l_dot = float((v_pn - v_qn) @ e)                                      # eq. (3.13)
        t = max(0.0, k * (l - l0) + b * l_dot)                                # eq. (3.9)
        if strict and l < l0:
            t = 0.0
        tensions[c] = t
        te = t * e
        f_c += te                                                             # eq. (3.8)
        mq_i += _cross(rq_i, te)                                              # eq. (3.16)
        mp_i -= _cross(rp_i, te)                                              # eq. (3.17)
    return tensions, lengths, f_c, r_iq.T @ mq_i, r_ip.T @ mp_i


def reference_contact_force(depth: float, depth_rate: float, v_xy: np.ndarray, k: float, b: float,
                            p: np.ndarray) -> np.ndarray:
    """Ground reaction on one contact point (NED), numpy twin of the kernel's ``_contact_force``."""
    out = np.zeros(3)
    if depth <= 0.0:
        return out
    n = k * depth + b * depth_rate
    if n <= 0.0:
        return out
    v = math.sqrt(float(v_xy @ v_xy))
    out[0:2] = -p[P_CFR] * v_xy if v * p[P_CFR] <= p[P_MU] * n else -p[P_MU] * n * v_xy / v
    out[2] = -n
    return out


def reference_gear_wrench(x: np.ndarray, p: np.ndarray, r_iq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Landing-gear reaction: total inertial force [N] and body-frame moment [N m] (numpy twin)."""
    w, h = p[P_GEAR_W], p[P_GEAR_H]
    f_tot, m_tot = np.zeros(3), np.zeros(3)
    w_q = x[WQ:WQ + 3]
    for bx, by in ((w, w), (w, -w), (-w, w), (-w, -w)):
        rb = np.array([bx, by, h])
        ri = r_iq @ rb
        depth = x[RQ + 2] + ri[2] - p[P_GZ]
        if depth <= 0.0:
            continue
        v = x[VQ:VQ + 3] + r_iq @ _cross(w_q, rb)
        f = reference_contact_force(depth, v[2], v[0:2], p[P_GEAR_K], p[P_GEAR_B], p)
        f_tot += f
        m_tot += _cross(ri, f)
    return f_tot, r_iq.T @ m_tot


def reference_rhs(t: float, x: np.ndarray, p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Time derivative of the state (eqs. (3.5)-(3.18), (3.46)-(3.48)) in plain numpy.

    Parameters
    ----------
    t : float
        Plant time [s] (gusts depend on it).
    x : ndarray (30,)
        State (module docstring layout).
    p : ndarray
        Parameters from :func:`pack_parameters`.
    u : ndarray (4,)
        Clipped RPM commands [RPM].

    Returns
    -------
    ndarray (30,)
    """
    mq, mp, g = p[P_MQ], p[P_MP], p[P_G]
    j_q, j_p = p[P_JQ:P_JQ + 3], p[P_JP:P_JP + 3]
    r_iq, r_ip = _rotation(x[QQ:QQ + 4]), _rotation(x[QP:QP + 4])
    _, _, f_c, m_cq, m_cp = reference_cable_terms(x, p, r_iq, r_ip)
    v_q, v_p = x[VQ:VQ + 3], x[VP:VP + 3]
    w_q, w_p = x[WQ:WQ + 3], x[WP:WP + 3]
    dx = np.zeros_like(x)
    f_p_ext = f_q_ext = 0.0
    if p[P_MODE] > 0.5:                       # Algorithm 3 hover settling
        thrust, m_t = (mq + mp) * g, -m_cq
        f_p_ext = -p[P_SETTLE_LIN] * mp * (v_p - v_q)
        f_q_ext = -f_p_ext
        m_cp = m_cp - p[P_SETTLE_ANG] * j_p * w_p
    else:
        if p[P_LAG] > 0.5:
            om = x[OM:OM + 4]
            err = u - om
            tau = np.where(err > 0.0, p[P_TAUUP], p[P_TAUDN])
            dx[OM:OM + 4] = np.divide(err, tau, out=np.zeros(4), where=tau > 0.0)
        else:
            om = np.asarray(u, dtype=float)
        wrench = p[P_MIX:P_MIX + 16].reshape(4, 4) @ (om * om)               # eq. (3.48)
        thrust, m_t = wrench[0], wrench[1:]
        if p[P_DRAG] > 0.0:
            wind = p[P_WIND:P_WIND + 3] + p[P_GUST:P_GUST + 3] * math.sin(p[P_GUSTW] * t)
            v_air = wind - v_p
            f_p_ext = p[P_DRAG] * math.sqrt(float(v_air @ v_air)) * v_air
        if p[P_QDRAG] > 0.0:
            wind = p[P_WIND:P_WIND + 3] + p[P_GUST:P_GUST + 3] * math.sin(p[P_GUSTW] * t)
            v_air_q = wind - v_q
            f_q_ext = f_q_ext + p[P_QDRAG] * math.sqrt(float(v_air_q @ v_air_q)) * v_air_q
        if p[P_GROUND] > 0.5:
            f_g, m_g = reference_gear_wrench(x, p, r_iq)
            f_q_ext = f_q_ext + f_g
            m_cq = m_cq + m_g
            f_p_ext = f_p_ext + reference_contact_force(x[RP + 2] + p[P_PL_R] - p[P_GZ], x[VP + 2], x[VP:VP + 2],
                                                        p[P_PL_K], p[P_PL_B], p)
    dx[RQ:RQ + 3] = v_q
    dx[RP:RP + 3] = v_p
    dx[VQ:VQ + 3] = (-thrust * r_iq[:, 2] + f_c + f_q_ext) / mq               # eqs. (3.5), (3.7)
    dx[VP:VP + 3] = (-f_c + f_p_ext) / mp
    dx[VQ + 2] += g
    dx[VP + 2] += g
    dx[WQ:WQ + 3] = (m_t + m_cq - _cross(w_q, j_q * w_q)) / j_q               # eqs. (3.6), (3.15)
    dx[WP:WP + 3] = (m_cp - _cross(w_p, j_p * w_p)) / j_p
    for o, w in ((QQ, w_q), (QP, w_p)):                                       # eq. (3.18) with (3.19)
        qw, qv = x[o], x[o + 1:o + 4]
        dx[o] = -0.5 * float(qv @ w)
        dx[o + 1:o + 4] = 0.5 * (qw * w + _cross(qv, w))
    return dx


# ---------------------------------------------------------------------------
# state snapshot
# ---------------------------------------------------------------------------
@dataclass(slots=True)
class PlantState:
    """Snapshot of the plant (NED, SI; quaternions w-x-y-z body-to-NED).

    The arrays are read-only views of one private copy of the state vector
    (a snapshot costs one 30-float copy, ~2 us), so a stored snapshot never
    changes when the plant steps on. Also indexable like a dict: ``s["quad_position"]``.
    """

    time_s: float
    quad_position: np.ndarray         # r^q [m]
    quad_velocity: np.ndarray         # v^q [m/s]
    quad_quaternion: np.ndarray       # q^Q
    quad_body_rate: np.ndarray        # omega^Q [rad/s], body frame
    payload_position: np.ndarray      # r^p [m]
    payload_velocity: np.ndarray      # v^p [m/s]
    payload_quaternion: np.ndarray    # q^P
    payload_body_rate: np.ndarray     # omega^P [rad/s], body frame
    motor_rpm: np.ndarray             # actual rotor speeds Omega_0..3 [RPM]

    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (arrays are the same read-only views)."""
        return {name: getattr(self, name) for name in self.__slots__}

    def measurement(self) -> Measurement:
        """The true state as a controller's input (``companion.control.interface.Measurement``; the same
        read-only arrays, no noise: ``sim_bridge.plant.payload_noise`` adds the payload's)."""
        return Measurement(self.quad_position, self.quad_velocity, self.quad_quaternion, self.quad_body_rate,
                           self.payload_position, self.payload_velocity)

    @classmethod
    def from_vector(cls, t: float, x: np.ndarray) -> "PlantState":
        x = x.copy()
        x.flags.writeable = False
        return cls(t, x[RQ:RQ + 3], x[VQ:VQ + 3], x[QQ:QQ + 4], x[WQ:WQ + 3],
                   x[RP:RP + 3], x[VP:VP + 3], x[QP:QP + 4], x[WP:WP + 3], x[OM:OM + 4])


# hover-settling results (Algorithm 3) per (vehicle, cable model): offset d, payload attitude
_SETTLED: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _vec(name: str, v: Any, n: int = 3) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected {n} finite numbers, got {v!r}")
    return a


def cable_rate_bound(vehicle: VehicleParams) -> float:
    """Upper bound [1/s] on the cable modes' eigenvalue magnitude, for any attitude of the bodies.

    Each cable acts along one line; through it the two bodies have inverse
    effective mass at most ``1/m^q + 1/m^p + |r_Q^{qN}|^2 / min J^q + |r_P^{pN}|^2 / min J^p``.
    The axial modes obey ``s^2 + beta s + omega^2 = 0`` with ``beta <= sum b_N / m_eff``
    and ``omega^2 <= sum k_N / m_eff``, so ``|s| <= max(beta, omega)``.
    """
    beta, omega2 = 0.0, 0.0
    jq, jp = min(vehicle.quad_inertia_kg_m2), min(vehicle.payload_inertia_kg_m2)
    for c in vehicle.cables:
        inv_m = (1.0 / vehicle.quad_mass_kg + 1.0 / vehicle.payload_mass_kg
                 + float(np.dot(c.quad_attachment_m, c.quad_attachment_m)) / jq
                 + float(np.dot(c.payload_attachment_m, c.payload_attachment_m)) / jp)
        beta += c.damping_N_s_per_m * inv_m
        omega2 += c.stiffness_N_per_m * inv_m
    return max(beta, math.sqrt(omega2), 1.0)


def contact_rate_bound(vehicle: VehicleParams, config: PlantConfig) -> float:
    """Upper bound [1/s] on the contact modes' eigenvalues (normal spring-damper, friction slope, rocking)."""
    mq, mp = vehicle.quad_mass_kg, vehicle.payload_mass_kg
    jq = min(vehicle.quad_inertia_kg_m2)
    k, b, c = config.gear_stiffness_N_per_m, config.gear_damping_N_s_per_m, config.friction_damping_N_s_per_m
    arm2 = config.gear_half_width_m ** 2 * 2 + config.gear_height_m ** 2
    rates = [math.sqrt(4 * k / mq), 4 * b / mq, 4 * c / mq, math.sqrt(4 * k * arm2 / jq), 4 * (b + c) * arm2 / jq,
             math.sqrt(config.payload_contact_stiffness_N_per_m / mp), config.payload_contact_damping_N_s_per_m / mp,
             c / mp]
    return max(rates)


def linearised_eigenvalues(x: np.ndarray, p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Eigenvalues of the finite-difference Jacobian of the compiled RHS at state ``x``, inputs ``u``."""
    f0, f1 = np.zeros(NX), np.zeros(NX)
    jac = np.zeros((NX, NX))
    rhs_out(0.0, x, p, u, f0)
    for i in range(NX):
        h = 1e-7 * max(1.0, abs(x[i]))
        xp = x.copy()
        xp[i] += h
        rhs_out(0.0, xp, p, u, f1)
        jac[:, i] = (f1 - f0) / h
    return np.linalg.eigvals(jac)


def _check_dt(dt: Any) -> float:
    try:
        f = float(dt)
    except (TypeError, ValueError):
        f = math.nan
    if not (math.isfinite(f) and f > 0.0):
        raise ValueError(f"dt: expected a finite time step > 0 [s], got {dt!r}")
    return f


# ---------------------------------------------------------------------------
# the plant
# ---------------------------------------------------------------------------
class Plant:
    """Quadrotor with a slung payload, integrated in fixed RK4 steps or by solve_ivp.

    Parameters
    ----------
    vehicle : VehicleParams
        Table 3.1 parameters (any number of cables).
    config : PlantConfig, optional
        Integrator, physics step and disturbances (defaults: RK4 at 1 kHz, none).

    The plant starts settled in hover at the origin (:meth:`reset` with defaults).
    """

    def __init__(self, vehicle: VehicleParams, config: PlantConfig | None = None):
        if not isinstance(vehicle, VehicleParams):
            raise ValueError(f"vehicle: expected VehicleParams, got {type(vehicle).__name__}")
        config = PlantConfig() if config is None else config
        if not isinstance(config, PlantConfig):
            raise ValueError(f"config: expected PlantConfig, got {type(config).__name__}")
        self.vehicle = vehicle
        self.config = config
        self.n_cables = len(vehicle.cables)
        self._p = pack_parameters(vehicle, config)
        self._x = np.zeros(NX)
        self._rpm = np.zeros(4)
        self._u = np.zeros(4)
        self._work = np.zeros((5, NX))
        self._jac_buf = np.zeros((3, NX))
        self._diag = np.zeros(5 + 2 * self.n_cables)
        self._fast = config.integrator == "rk4"
        self._h_max = float(config.physics_dt_s)
        self._cache: PlantState | None = None
        self.time_s = 0.0
        self._impulse_pending = False
        self.reset()
        # RK4 is stable for |lambda h| below ~2.8: take 2 / max|lambda| of the linearised hover as the cap,
        # so stiffer vehicles (e.g. several cables on a light payload) get a smaller physics step
        p_air = self._p.copy()
        p_air[P_GROUND] = 0.0          # the hover linearisation without contact; contact modes bounded apart
        lam = float(np.abs(linearised_eigenvalues(self._x, p_air, self._u)).max())
        if config.ground_z_m is not None:
            lam = max(lam, contact_rate_bound(vehicle, config))
        if self._p[P_LAG] > 0.5:          # rotor lag poles -1/tau (the hover linearisation sees one direction)
            lam = max([lam] + [1.0 / tau for tau in (vehicle.motor_tau_up_s, vehicle.motor_tau_down_s) if tau > 0])
        #: physics step actually used by the fixed-step mode [s] (<= config.physics_dt_s)
        self.physics_step_s = min(float(config.physics_dt_s), 2.0 / lam) if lam > 0 else float(config.physics_dt_s)
        self._h_max = self.physics_step_s

    @classmethod
    def from_toml(cls, path: str | Path | None = None, **config_overrides: Any) -> "Plant":
        """Plant of a vehicle file (``None``: the shipped Pelican, Table 3.1).

        Keyword arguments are :class:`PlantConfig` fields.
        """
        return cls(VehicleParams.from_toml(path), PlantConfig(**config_overrides))

    # -- hover settling (Algorithm 3) ---------------------------------------
    def hover_rpm(self) -> np.ndarray:
        """Per-motor RPM giving thrust ``(m^q + m^p) g`` and zero moment via eq. (3.48), clipped."""
        m = mixer_matrix(self.vehicle)
        w = np.array([self.vehicle.total_mass_kg * self.vehicle.gravity_m_s2, 0.0, 0.0, 0.0])
        sq = np.linalg.solve(m, w)
        return np.clip(np.sqrt(np.maximum(sq, 0.0)), self.vehicle.rpm_min, self.vehicle.rpm_max)

    def settled_offset(self) -> tuple[np.ndarray, np.ndarray]:
        """Hover equilibrium of Algorithm 3: payload offset ``d = r^p - r^q`` [m] and payload quaternion.

        Integrates the system with ``F = (m^q + m^p) g`` and ``m_Q^T = -m^{Cq}``
        from the quadrotor level at the origin and the payload at rest with its
        cable(s) unstretched (above the hanging equilibrium) until it settles.
        A velocity-proportional relative damping (zero at rest) is added so
        that swing modes, which the axial cable damping does not reach, also
        die out. Cached per vehicle.
        """
        key = (self.vehicle, self.config.cable_model)
        hit = _SETTLED.get(key)
        if hit is not None:
            return hit[0].copy(), hit[1].copy()
        v = self.vehicle
        p = pack_parameters(v, self.config, settling=True)
        x = np.zeros(NX)
        x[QQ] = x[QP] = 1.0
        guess = np.mean([np.asarray(c.quad_attachment_m) + np.array([0.0, 0.0, c.unstretched_length_m])
                         - np.asarray(c.payload_attachment_m) for c in v.cables], axis=0)
        x[RP:RP + 3] = guess
        work, u, zero = np.zeros((5, NX)), np.zeros(4), np.zeros(4)
        # RK4 step stable for any attitude of the bodies relative to the cables
        h = min(self._h_max, 1e-3, 2.0 / cable_rate_bound(v))
        d_prev = x[RP:RP + 3] - x[RQ:RQ + 3]
        scale = max(1.0, float(np.linalg.norm(guess)))
        for _ in range(400):                                  # at most 200 s
            status = rk4_advance(x, p, zero, u, 0.0, 0.5, h, work)
            if status != 0:
                raise RuntimeError(f"hover settling (Algorithm 3) diverged (status {status})")
            d = x[RP:RP + 3] - x[RQ:RQ + 3]
            rel_v = np.linalg.norm(x[VP:VP + 3] - x[VQ:VQ + 3])
            if (np.linalg.norm(d - d_prev) < 1e-12 * scale and rel_v < 1e-10
                    and np.linalg.norm(x[WP:WP + 3]) < 1e-9):
                break
            d_prev = d
        else:
            raise RuntimeError("hover settling (Algorithm 3) did not converge within 200 s")
        q_p = x[QP:QP + 4] / np.linalg.norm(x[QP:QP + 4])
        _SETTLED[key] = (d.copy(), q_p.copy())
        return d.copy(), q_p.copy()

    def reset(self, quad_position=(0.0, 0.0, 0.0), quad_velocity=(0.0, 0.0, 0.0),
              payload_relative_velocity=(0.0, 0.0, 0.0), quad_quaternion=None,
              quad_body_rate=(0.0, 0.0, 0.0)) -> PlantState:
        """Start a run from the hover equilibrium (Algorithm 3).

        Parameters
        ----------
        quad_position, quad_velocity : (3,) [m], [m/s]
            Initial ``r^q_0``, ``v^q_0`` (NED).
        payload_relative_velocity : (3,) [m/s]
            ``v^p_0 - v^q_0``: the thesis's swing disturbance (Sim. 1 uses [4, 0, 0]).
        quad_quaternion : (4,), optional
            Initial ``q^Q_0`` (w, x, y, z); level by default.
        quad_body_rate : (3,) [rad/s]
            Initial ``omega^Q_0``.

        The payload starts at ``r^q_0 + d`` with the settled attitude and zero
        body rate, ``d`` from :meth:`settled_offset` (the level hover), so that
        every cable starts at its settled length: a yawed start rotates the
        settled configuration about the vertical; a tilted start (one cable only)
        hangs the payload straight below the moved mount point
        ``R_IQ r_Q^{q1}``; the rotors at the hover
        speed; ``time_s = 0``.
        """
        r_q = _vec("quad_position", quad_position)
        v_q = _vec("quad_velocity", quad_velocity)
        v_rel = _vec("payload_relative_velocity", payload_relative_velocity)
        w_q = _vec("quad_body_rate", quad_body_rate)
        if quad_quaternion is None:
            q_q = np.array([1.0, 0.0, 0.0, 0.0])
        else:
            q_q = _vec("quad_quaternion", quad_quaternion, 4)
            n = np.linalg.norm(q_q)
            if n == 0.0:
                raise ValueError("quad_quaternion: must be non-zero")
            q_q = q_q / n
        d, q_p = self.settled_offset()
        if quad_quaternion is not None:
            d, q_p = self._posed_offset(d, q_p, q_q)
        x = self._x
        x[:] = 0.0
        self.motors_stopped = False
        x[RQ:RQ + 3] = r_q
        x[VQ:VQ + 3] = v_q
        x[RP:RP + 3] = r_q + d
        x[VP:VP + 3] = v_q + v_rel
        x[WQ:WQ + 3] = w_q
        x[QQ:QQ + 4] = q_q
        x[QP:QP + 4] = q_p
        hover = self.hover_rpm()
        x[OM:OM + 4] = hover
        self._u[:] = hover
        self.time_s = 0.0
        self._impulse_pending = self.config.impulse_time_s is not None
        self._cache = None
        return self.state

    def _posed_offset(self, d: np.ndarray, q_p: np.ndarray, q_q: np.ndarray):
        """Settled payload offset and attitude for a quadrotor started at attitude ``q_q``.

        The level settling of Algorithm 3 gives ``d`` for ``q = 1``. Gravity is
        vertical, so a yaw ``psi`` rotates the whole settled configuration about
        ``z``. A tilt moves the mount point ``R_IQ r_Q^{q1}`` (eq. (3.11)); with one
        cable the payload then hangs straight below it at the settled cable vector.
        """
        r_iq = quat_to_rotation(q_q)
        yaw = math.atan2(r_iq[1, 0], r_iq[0, 0])
        q_yaw = np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])
        r_yaw = quat_to_rotation(q_yaw)
        tilted = not np.allclose(r_iq, r_yaw, atol=1e-12)
        if not tilted:
            return r_yaw @ d, quat_multiply(q_yaw, q_p)
        if len(self.vehicle.cables) != 1:
            raise ValueError("quad_quaternion: a tilted start is supported for one cable only "
                             "(use set_state for other configurations)")
        mount = np.asarray(self.vehicle.cables[0].quad_attachment_m, dtype=float)
        return d - mount + r_iq @ mount, q_p

    def set_state(self, **fields: Any) -> PlantState:
        """Overwrite parts of the state (names as in :class:`PlantState`, e.g. ``payload_velocity=``).

        Quaternions are normalised. ``time_s`` may also be given.
        """
        sizes = {"quad_position": (RQ, 3), "quad_velocity": (VQ, 3), "quad_quaternion": (QQ, 4),
                 "quad_body_rate": (WQ, 3), "payload_position": (RP, 3), "payload_velocity": (VP, 3),
                 "payload_quaternion": (QP, 4), "payload_body_rate": (WP, 3), "motor_rpm": (OM, 4)}
        for name, value in fields.items():
            if name == "time_s":
                self.time_s = float(value)
                continue
            if name not in sizes:
                raise ValueError(f"set_state: unknown field {name!r}; known: {sorted(sizes)} and time_s")
            o, n = sizes[name]
            a = _vec(name, value, n)
            if n == 4 and name.endswith("quaternion"):
                norm = np.linalg.norm(a)
                if norm == 0.0:
                    raise ValueError(f"{name}: must be non-zero")
                a = a / norm
            self._x[o:o + n] = a
        self._cache = None
        return self.state

    # -- ground ----------------------------------------------------------------
    @property
    def motors_stopped(self) -> bool:
        """True while the rotors are commanded to 0 RPM (a disarmed vehicle), whatever ``step`` is given."""
        return bool(self._p[P_MOTOR_STOP] > 0.5)

    @motors_stopped.setter
    def motors_stopped(self, stopped: bool) -> None:
        self._p[P_MOTOR_STOP] = 1.0 if stopped else 0.0

    @property
    def ground_z_m(self) -> float | None:
        """NED z of the ground plane [m] (None: no ground)."""
        return self.config.ground_z_m

    def reset_on_ground(self, north_m: float = 0.0, east_m: float = 0.0, yaw_rad: float = 0.0,
                        motors_stopped: bool = True) -> PlantState:
        """Start at rest on the ground: quadrotor standing on its gear, payload on the ground below it, cable slack.

        Both bodies start at their static contact depth (weight / stiffness), so
        they are at rest from the first step. The rotors are stopped (or at
        ``rpm_min`` with ``motors_stopped=False``).

        Raises
        ------
        ValueError
            Without a ground plane (``PlantConfig.ground_z_m`` None).
        """
        cfg, v = self.config, self.vehicle
        if cfg.ground_z_m is None:
            raise ValueError("reset_on_ground: the plant has no ground (PlantConfig.ground_z_m is None)")
        g = v.gravity_m_s2
        sink_q = v.quad_mass_kg * g / (4.0 * cfg.gear_stiffness_N_per_m)
        sink_p = v.payload_mass_kg * g / cfg.payload_contact_stiffness_N_per_m
        x = self._x
        x[:] = 0.0
        x[RQ:RQ + 3] = (north_m, east_m, cfg.ground_z_m - cfg.gear_height_m + sink_q)
        x[QQ:QQ + 4] = (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))
        x[RP:RP + 3] = (north_m, east_m, cfg.ground_z_m - cfg.payload_bottom_m + sink_p)
        x[QP:QP + 4] = x[QQ:QQ + 4]
        self.motors_stopped = motors_stopped
        rpm = 0.0 if motors_stopped else v.rpm_min
        x[OM:OM + 4] = rpm
        self._u[:] = rpm
        self.time_s = 0.0
        self._impulse_pending = self.config.impulse_time_s is not None
        self._cache = None
        return self.state

    def ground_reaction_N(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground reaction forces (NED) [N] on the quadrotor's gear (sum of the feet) and on the payload.

        Both are zero without a ground or while nothing touches it.
        """
        x, p = self._x, self._p
        if p[P_GROUND] < 0.5:
            return np.zeros(3), np.zeros(3)
        f_q, _ = reference_gear_wrench(x, p, _rotation(x[QQ:QQ + 4]))
        f_p = reference_contact_force(x[RP + 2] + p[P_PL_R] - p[P_GZ], x[VP + 2], x[VP:VP + 2],
                                      p[P_PL_K], p[P_PL_B], p)
        return f_q, f_p

    def ground_clearance_m(self) -> tuple[float, float]:
        """Height above the ground plane [m] of the lowest foot and of the payload bottom (< 0: penetration)."""
        x, p = self._x, self._p
        if self.config.ground_z_m is None:
            return math.inf, math.inf
        r_iq = _rotation(x[QQ:QQ + 4])
        w, h = p[P_GEAR_W], p[P_GEAR_H]
        lowest = max(float(x[RQ + 2] + (r_iq @ np.array([bx, by, h]))[2])
                     for bx in (w, -w) for by in (w, -w))
        return p[P_GZ] - lowest, p[P_GZ] - float(x[RP + 2] + p[P_PL_R])

    # -- stepping --------------------------------------------------------------
    def step(self, dt: float, rpm) -> None:
        """Advance by ``dt`` [s] with the four RPM commands held (clipped to [rpm_min, rpm_max]).

        The fixed-step mode subdivides ``dt`` into equal RK4 steps no longer
        than ``physics_dt_s``; the reference mode integrates the segment with
        ``solve_ivp``. An impulse due inside the segment splits it.
        """
        rpm_arr = self._rpm
        try:
            rpm_arr[:] = rpm
        except (ValueError, TypeError):
            raise ValueError(f"rpm: expected 4 motor speeds [RPM], got {rpm!r}") from None
        if self._impulse_pending and self.config.impulse_time_s < self.time_s + dt:
            # an impulse due inside this segment (or already due): split the segment there
            dt = _check_dt(dt)
            first = max(0.0, self.config.impulse_time_s - self.time_s)
            if first > 0.0:
                self._advance(first, rpm_arr)
            self._x[VP:VP + 3] += np.asarray(self.config.impulse_N_s) / self.vehicle.payload_mass_kg
            self._impulse_pending = False
            if dt - first > 0.0:
                self._advance(dt - first, rpm_arr)
            self.time_s += dt
            self._cache = None
            return
        self._advance(dt, rpm_arr)
        self.time_s += dt
        self._cache = None

    def _advance(self, dt: float, rpm_arr: np.ndarray) -> None:
        if self._fast:
            try:
                dtf = float(dt)
            except (TypeError, ValueError):
                dtf = math.nan
            status = rk4_advance(self._x, self._p, rpm_arr, self._u, float(self.time_s), dtf, self._h_max,
                                 self._work)
            if status == 0:
                return
            self._raise(status, dt)
        else:
            self._advance_reference(dt, rpm_arr)

    def _raise(self, status: int, dt: Any) -> None:
        if status == -1:
            raise ValueError(f"dt: expected a finite time step > 0 [s], got {dt!r}")
        if status == -2:
            raise ValueError(f"rpm: motor commands must be finite, got {self._rpm.tolist()}")
        raise RuntimeError(f"plant state became non-finite near t = {self.time_s:.6f} s")

    def _advance_reference(self, dt: float, rpm_arr: np.ndarray) -> None:
        from scipy.integrate import solve_ivp

        dt = _check_dt(dt)
        if not _prepare_inputs(self._x, self._p, rpm_arr, self._u):
            self._raise(-2, dt)
        p, u = self._p, self._u.copy()
        cfg = self.config
        t0 = self.time_s
        buf = self._jac_buf

        def jac(t, x):
            # only the Newton iteration's matrix: the solution is fixed by the numpy reference RHS
            out = np.empty((NX, NX))
            _fd_jacobian(t, x, p, u, out, buf[0], buf[1], buf[2])
            return out

        kwargs = {"jac": jac} if cfg.reference_method in ("Radau", "BDF") else {}
        sol = solve_ivp(lambda t, x: reference_rhs(t, x, p, u), (t0, t0 + dt), self._x.copy(),
                        method=cfg.reference_method, rtol=cfg.reference_rtol, atol=cfg.reference_atol, **kwargs)
        if not sol.success:
            raise RuntimeError(f"reference integrator failed near t = {t0:.6f} s: {sol.message}")
        x = sol.y[:, -1]
        if not np.all(np.isfinite(x)):
            self._raise(1, dt)
        x[QQ:QQ + 4] /= np.linalg.norm(x[QQ:QQ + 4])
        x[QP:QP + 4] /= np.linalg.norm(x[QP:QP + 4])
        self._x[:] = x

    # -- compiled loops that step the plant themselves (sim_bridge.sim.fast_loop) ------------
    def compiled_arrays(self):
        """``(x, p, u, work, h_max)``: what ``rk4_advance`` advances in place, for a compiled loop that
        steps the plant between controller ticks exactly as :meth:`step` would; None in the reference
        mode or while an impulse is due (:meth:`step` splits the segment at it). End the loop with
        :meth:`end_compiled_segment`."""
        if not self._fast or self._impulse_pending:
            return None
        return self._x, self._p, self._u, self._work, self._h_max

    def kernel_arrays(self):
        """``(x, p, u)``: the live state, parameter and rotor-input arrays the compiled kernels take
        (:func:`diagnostics_into`, ``sim_bridge.sim.history.fill_plant_row``). Not copies: read, never write."""
        return self._x, self._p, self._u

    def set_physics_step(self, step_s: float) -> None:
        """Integrate in RK4 steps of at most ``step_s`` [s] (``physics_step_s``): for a caller that sized
        the step for another state than the hover linearisation ``Plant()`` sizes it from."""
        self.physics_step_s = self._h_max = step_s

    def end_compiled_segment(self, time_s: float, rpm) -> None:
        """After a compiled loop advanced the arrays of :meth:`compiled_arrays`: the plant's time [s] and
        the last RPM commands, as :meth:`step` leaves them."""
        self.time_s = float(time_s)
        self._rpm[:] = rpm
        self._cache = None

    def raise_step_status(self, status: int, dt: Any) -> None:
        """The exception :meth:`step` raises for a nonzero ``rk4_advance`` status."""
        self._raise(status, dt)

    # -- outputs ---------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        """Current :class:`PlantState` (cached until the next step)."""
        s = self._cache
        if s is None:
            s = self._cache = PlantState.from_vector(self.time_s, self._x)
        return s

    @property
    def state_vector(self) -> np.ndarray:
        """Copy of the 30-element state vector (module docstring layout)."""
        return self._x.copy()

    @property
    def parameters(self) -> np.ndarray:
        """Copy of the flat parameter vector of :func:`pack_parameters`."""
        return self._p.copy()

    def diagnostics(self) -> np.ndarray:
        """``[swing_angle_deg, motor thrusts (4) [N], tensions (N) [N], lengths (N) [m]]`` in one call."""
        diagnostics_into(self._x, self._p, self._u, self._diag)
        return self._diag.copy()

    def cable_tensions(self) -> np.ndarray:
        """Tension ``T_N`` of each cable [N], eq. (3.9) (never negative)."""
        diagnostics_into(self._x, self._p, self._u, self._diag)
        return self._diag[5:5 + self.n_cables].copy()

    def cable_lengths_m(self) -> np.ndarray:
        """Length ``l_N`` between the attachment points of each cable [m], eq. (3.10)."""
        diagnostics_into(self._x, self._p, self._u, self._diag)
        return self._diag[5 + self.n_cables:].copy()

    def swing_angle_deg(self) -> float:
        """Angle between ``r_cable = r^p - R_IQ r_Q^{q1} - r^q`` and the NED z axis [deg], eq. (3.49)."""
        return _swing_angle_deg(self._x, self._p)

    def motor_rpm(self) -> np.ndarray:
        """Actual rotor speeds ``Omega_0..3`` [RPM] (equal to the clipped commands without lag)."""
        return self._x[OM:OM + 4].copy()

    def commanded_rpm(self) -> np.ndarray:
        """Last clipped RPM commands [RPM]."""
        return self._u.copy()

    def motor_thrusts_N(self) -> np.ndarray:
        """Per-rotor thrust ``k_t Omega_i^2`` [N], eq. (3.46)."""
        om = self._x[OM:OM + 4]
        return self.vehicle.k_t_N_per_rpm2 * om * om

    def wind_velocity_m_s(self, t_s: float | None = None) -> np.ndarray:
        """Wind velocity (mean plus gust) at plant time ``t_s`` (default: now) [m/s]."""
        t = self.time_s if t_s is None else float(t_s)
        p = self._p
        return p[P_WIND:P_WIND + 3] + p[P_GUST:P_GUST + 3] * math.sin(p[P_GUSTW] * t)

    # -- conserved quantities ------------------------------------------------
    def _body_terms(self):
        x = self._x
        v = self.vehicle
        r_iq, r_ip = quat_to_rotation(x[QQ:QQ + 4]), quat_to_rotation(x[QP:QP + 4])
        j_q, j_p = np.asarray(v.quad_inertia_kg_m2), np.asarray(v.payload_inertia_kg_m2)
        return x, v, r_iq, r_ip, j_q, j_p

    def total_energy_J(self) -> float:
        """Kinetic + gravitational (``-m g z`` in NED) + cable elastic energy [J].

        The elastic energy of cable N is ``k_N (l_N - l_N^0)^2 / 2`` while
        stretched and 0 while slack (the potential of eq. (3.9) with ``b = 0``).
        """
        x, v, _, _, j_q, j_p = self._body_terms()
        w_q, w_p = x[WQ:WQ + 3], x[WP:WP + 3]
        kin = 0.5 * (v.quad_mass_kg * x[VQ:VQ + 3] @ x[VQ:VQ + 3] + v.payload_mass_kg * x[VP:VP + 3] @ x[VP:VP + 3]
                     + w_q @ (j_q * w_q) + w_p @ (j_p * w_p))
        grav = -v.gravity_m_s2 * (v.quad_mass_kg * x[RQ + 2] + v.payload_mass_kg * x[RP + 2])
        lengths = self.cable_lengths_m()
        elastic = sum(0.5 * c.stiffness_N_per_m * max(0.0, l - c.unstretched_length_m) ** 2
                      for c, l in zip(v.cables, lengths))
        return float(kin + grav + elastic)

    def linear_momentum(self) -> np.ndarray:
        """Total linear momentum ``m^q v^q + m^p v^p`` [kg m/s] (NED); conserved by eq. (3.5) without external forces."""
        x, v = self._x, self.vehicle
        return v.quad_mass_kg * x[VQ:VQ + 3] + v.payload_mass_kg * x[VP:VP + 3]

    def angular_momentum(self) -> np.ndarray:
        """Total angular momentum about the inertial origin [kg m^2/s] (NED); conserved by eqs. (3.5), (3.6).

        ``sum m r x v + R_IB J omega_B`` over both bodies.
        """
        x, v, r_iq, r_ip, j_q, j_p = self._body_terms()
        return (v.quad_mass_kg * np.cross(x[RQ:RQ + 3], x[VQ:VQ + 3]) + r_iq @ (j_q * x[WQ:WQ + 3])
                + v.payload_mass_kg * np.cross(x[RP:RP + 3], x[VP:VP + 3]) + r_ip @ (j_p * x[WP:WP + 3]))
