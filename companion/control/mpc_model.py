"""Prediction model of the model predictive Controllers D and E (thesis sec. 4.2.1).

The thesis writes its MPC model (eqs. (4.8)-(4.18)) in East-North-Up with a
Forward-Left-Up body frame. slungload uses NED/FRD everywhere (see
``companion/frames.py``), so this module states the *same physics* in NED:

==========================  =======================================  ======================================
quantity                    thesis (ENU / FLU)                       here (NED / FRD)
==========================  =======================================  ======================================
gravity                     ``-g z^I``                               ``+g e3``
thrust force                ``+f R_IQ z_Q``                          ``F = -f R_IQ e3`` (eq. (3.7))
hover cable direction       ``c_hat = [0, 0, -1]`` (eq. (4.18))      ``c_hat = [0, 0, +1]``
Euler angles, eq. (4.9)     Z-Y-X                                    Z-Y-X, ``frames.euler_to_rotation``
motor mixing, eq. (4.16)    rows [1; -a a a -a; -a a -a a; +kq/kt]   eq. (3.48) divided by ``k_t``:
                                                                     rows [1; -a a a -a; a -a a -a; kq/kt]
==========================  =======================================  ======================================

The mixing is taken from the plant's own allocation (``allocation.mixer_matrix``,
eq. (3.48)) with its ``k_t`` columns divided out, so that the model's motor
``i`` is the plant's motor ``i``. Converting (4.16) from FLU to FRD flips the
signs of its ``m_y`` and ``m_z`` rows: the ``m_y`` row then equals (3.48)'s,
but the ``m_z`` row comes out with the *opposite* sign of (3.48)'s (as printed,
(4.16)'s yaw row equals (3.48)'s although the frames differ). A model built
from the converted (4.16) commands yaw moments of the wrong sign on the plant,
which makes yaw unstable; ``tests/unit/companion/test_mpc.py`` checks both facts.

State (eq. (4.17)), 18 entries::

    x = [r (0:3), v (3:6), phi, theta, psi (6:9), omega_Q (9:12), c_hat (12:15), Omega (15:18)]

Inputs: the four motor thrusts ``u = [f_0, f_1, f_2, f_3]`` [N].

Equations of motion (NED form of eqs. (4.10)-(4.15)), with ``F = -f R_IQ e3``::

    (m_q + m_p)(rddot - g e3) = F + (m_p/m_q) (c_hat x F) x c_hat + m_p l |Omega|^2 c_hat   (4.10)
    c_hatdot  = Omega x c_hat                                                              (4.12)
    m_q l Omegadot = -c_hat x F                                                            (4.13)
    [phidot, thetadot, psidot] = W(phi, theta) omega_Q                                     (4.14)
    J omegadot + omega x J omega = m_Q                                                     (4.15)
    [f, m_Q] = (mixer_matrix / k_t) u                                                      (4.16), (3.48)

Derivation check (not in the thesis): for a massless rod from the quadrotor
centre of mass to a point mass, eliminating the rod tension
``T = m_p/(m_q+m_p) (-c_hat.F + m_q l |Omega|^2)`` from the two Newton
equations gives exactly (4.10) and (4.13) (both frames); ``Omega . c_hat`` is
conserved at 0.

The linearisation about hover (eq. (4.18)) uses complex-step differentiation of
the nonlinear model, which is exact to rounding (no truncation error); the test
suite compares it with central finite differences and with the hand-derived
hover entries (e.g. ``d vdot_x / d theta = -g (1 + m_p/m_q)``).

Pure math, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from companion.control.allocation import mixer_matrix
from companion.frames import euler_to_rotation
from companion.params import VehicleParams

N_STATES = 18
N_INPUTS = 4
N_OUTPUTS = 12

#: Indices of the outputs y = (r, v, phi, theta, psi, c_hat) in the state, eq. (4.20).
OUTPUT_INDICES = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 13, 14])
#: Output names, in order (for logs and weight files).
OUTPUT_NAMES = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "cx", "cy", "cz")


@dataclass(frozen=True)
class MPCModelParams:
    """Parameters of the MPC's internal model (sec. 4.2.1, 4.2.3).

    Attributes
    ----------
    quad_mass_kg, payload_mass_kg : float
        ``m^q``, ``m^p`` as the controller believes them (already scaled).
    inertia_kg_m2 : tuple of 3 float
        Diagonal of ``J^q`` (already scaled).
    rod_length_m : float
        ``l``, length of the inelastic rod (quadrotor pivot to payload) [m].
    gravity_m_s2 : float
        ``g`` [m/s^2].
    mixer_thrust : ndarray (4, 4)
        ``[f, m_x, m_y, m_z] = mixer_thrust @ [f_0..f_3]`` (eq. (3.48) / k_t), FRD.
    """

    quad_mass_kg: float
    payload_mass_kg: float
    inertia_kg_m2: tuple
    rod_length_m: float
    gravity_m_s2: float
    mixer_thrust: np.ndarray

    @property
    def total_mass_kg(self) -> float:
        return self.quad_mass_kg + self.payload_mass_kg

    @property
    def hover_thrust_per_motor_N(self) -> float:
        """``u^equilib`` entry of eq. (4.18): ``(m^q + m^p) g / 4`` [N]."""
        return self.total_mass_kg * self.gravity_m_s2 / 4.0


def thrust_mixer(vehicle: VehicleParams) -> np.ndarray:
    """Motor-thrust form of eq. (3.48): ``[f, m] = M_f @ [f_0..f_3]`` (NED/FRD).

    Parameters
    ----------
    vehicle : VehicleParams
        Supplies ``k_t``, ``k_q`` and ``a``.

    Returns
    -------
    ndarray (4, 4)
        ``mixer_matrix(vehicle) / k_t``: rows total thrust [N], moments [N m] per
        newton of motor thrust; it equals eq. (4.16) converted to FRD except for
        (4.16)'s yaw-row sign (see the module docstring).
    """
    return mixer_matrix(vehicle) / vehicle.k_t_N_per_rpm2


def model_params_from_vehicle(vehicle: VehicleParams, model_scale: float = 0.9,
                              cable_origin: str = "attachment") -> MPCModelParams:
    """Build the MPC model parameters, scaling inertial properties (sec. 4.2.3).

    Parameters
    ----------
    vehicle : VehicleParams
        True vehicle (Table 3.1).
    model_scale : float
        Factor on ``m^q``, ``m^p`` and ``J^q`` (0.9 in the thesis, sec. 4.2.3).
    cable_origin : {"attachment", "com"}
        Where the model's rod starts. ``"attachment"`` (default): at the cable's
        mounting point ``r_Q^{q1}``, rod length ``l = l_1^0 + |r_P^{p1}|``
        (eq. (3.20), the pendulum that actually swings, and the origin of the
        swing angle of eq. (3.49)). ``"com"``: at the quadrotor's centre of mass
        as the thesis's model literally states, ``l = |r_Q^{q1}| + l_1^0 + |r_P^{p1}|``.

    Returns
    -------
    MPCModelParams
    """
    if not (math.isfinite(model_scale) and model_scale > 0):
        raise ValueError(f"model_scale must be a positive number, got {model_scale!r}")
    cable = vehicle.cables[0]
    if cable_origin == "attachment":
        length = vehicle.pendulum_length_m
    elif cable_origin == "com":
        length = (float(np.linalg.norm(cable.quad_attachment_m)) + cable.unstretched_length_m
                  + float(np.linalg.norm(cable.payload_attachment_m)))
    else:
        raise ValueError(f"cable_origin must be 'attachment' or 'com', got {cable_origin!r}")
    return MPCModelParams(
        quad_mass_kg=model_scale * vehicle.quad_mass_kg,
        payload_mass_kg=model_scale * vehicle.payload_mass_kg,
        inertia_kg_m2=tuple(model_scale * j for j in vehicle.quad_inertia_kg_m2),
        rod_length_m=float(length),
        gravity_m_s2=vehicle.gravity_m_s2,
        mixer_thrust=thrust_mixer(vehicle),
    )


def dynamics(x, u, p: MPCModelParams) -> np.ndarray:
    """Nonlinear state derivative, NED form of eqs. (4.10)-(4.16).

    Parameters
    ----------
    x : array_like (18,)
        State of eq. (4.17) (NED, SI; angles in rad).
    u : array_like (4,)
        Motor thrusts ``f_0..f_3`` [N].
    p : MPCModelParams

    Returns
    -------
    ndarray (18,)
        ``xdot``. Works with complex inputs (used for complex-step Jacobians).
    """
    x = np.asarray(x)
    u = np.asarray(u)
    dtype = np.result_type(x.dtype, u.dtype, float)
    v = x[3:6]
    phi, theta, psi = x[6], x[7], x[8]
    w = x[9:12]
    c = x[12:15]
    om = x[15:18]
    wrench = p.mixer_thrust @ u
    f = wrench[0]
    m = wrench[1:4]
    R = euler_to_rotation(phi, theta, psi)      # eq. (4.9), complex-safe
    F = -f * R[:, 2]                                          # thrust along -z_Q (eq. (3.7))
    mq, mp, l, g = p.quad_mass_kg, p.payload_mass_kg, p.rod_length_m, p.gravity_m_s2
    cxF = np.cross(c, F)
    acc = (F + (mp / mq) * np.cross(cxF, c) + mp * l * (om @ om) * c) / (mq + mp)   # (4.10)
    acc = acc + np.array([0.0, 0.0, g])
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    eta_dot = np.array([                                                             # (4.14)
        w[0] + sf * tt * w[1] + cf * tt * w[2],
        cf * w[1] - sf * w[2],
        (sf * w[1] + cf * w[2]) / ct,
    ])
    J = np.array(p.inertia_kg_m2)
    w_dot = (m - np.cross(w, J * w)) / J                                              # (4.15)
    c_dot = np.cross(om, c)                                                           # (4.12)
    om_dot = -cxF / (mq * l)                                                          # (4.13)
    return state_vector(v, acc, eta_dot, w_dot, c_dot, om_dot, dtype=dtype)


def state_vector(r, v, euler, w, c_hat, omega, dtype=float) -> np.ndarray:
    """The model state (eq. (4.17)) ``[r, v, eta, omega^Q, c_hat, Omega]`` (18,), or its derivative."""
    out = np.empty(N_STATES, dtype=dtype)
    out[0:3] = r
    out[3:6] = v
    out[6:9] = euler
    out[9:12] = w
    out[12:15] = c_hat
    out[15:18] = omega
    return out


def hover_point(p: MPCModelParams) -> tuple[np.ndarray, np.ndarray]:
    """Equilibrium of eq. (4.18) in NED: all states zero but ``c_hat = [0, 0, 1]``.

    Returns
    -------
    x_eq : ndarray (18,)
    u_eq : ndarray (4,)
        ``(m^q + m^p) g / 4`` per motor [N] (model masses).
    """
    x_eq = np.zeros(N_STATES)
    x_eq[14] = 1.0
    u_eq = np.full(N_INPUTS, p.hover_thrust_per_motor_N)
    return x_eq, u_eq


def linearize(p: MPCModelParams, x0=None, u0=None, step: float = 1e-30) -> tuple[np.ndarray, np.ndarray]:
    """Continuous Jacobians ``A = df/dx``, ``B = df/du`` (eq. (4.19)) by complex step.

    Parameters
    ----------
    p : MPCModelParams
    x0, u0 : array_like, optional
        Operating point; default hover, eq. (4.18).
    step : float
        Imaginary step; complex-step derivatives have no subtractive error.

    Returns
    -------
    A : ndarray (18, 18), B : ndarray (18, 4)
    """
    xe, ue = hover_point(p)
    x0 = xe if x0 is None else np.asarray(x0, dtype=float)
    u0 = ue if u0 is None else np.asarray(u0, dtype=float)
    A = np.empty((N_STATES, N_STATES))
    B = np.empty((N_STATES, N_INPUTS))
    for j in range(N_STATES):
        xc = x0.astype(complex)
        xc[j] += 1j * step
        A[:, j] = dynamics(xc, u0, p).imag / step
    for j in range(N_INPUTS):
        uc = u0.astype(complex)
        uc[j] += 1j * step
        B[:, j] = dynamics(x0, uc, p).imag / step
    return A, B


def output_matrix() -> np.ndarray:
    """``C`` of eq. (4.20): picks ``(r, v, phi, theta, psi, c_hat)`` from the state."""
    C = np.zeros((N_OUTPUTS, N_STATES))
    C[np.arange(N_OUTPUTS), OUTPUT_INDICES] = 1.0
    return C


def discretize_zoh(A, B, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (eq. (4.1)) via the augmented matrix exponential.

    ``expm([[A, B], [0, 0]] dt) = [[A*, B*], [0, I]]``.

    Parameters
    ----------
    A : ndarray (n, n), B : ndarray (n, m)
    dt_s : float
        Sampling period [s] (0.01 s in the thesis, sec. 4.2.3).

    Returns
    -------
    Ad : ndarray (n, n), Bd : ndarray (n, m)
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be positive, got {dt_s!r}")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = scipy.linalg.expm(aug * dt_s)
    return E[:n, :n], E[:n, n:]


def flat_euler(acceleration, yaw_rad, g: float) -> np.ndarray:
    """Euler angles of the flat attitude ``R^df_IQ`` (Appendix A), vectorised.

    ``z_Q = -(a - g e3)/|a - g e3|`` (eq. (A.6)), ``x_C = [cos psi, sin psi, 0]``
    (A.11), ``y_Q = z_Q x x_C`` normalised (A.10; the appendix omits the
    normalisation, which matters whenever ``z_Q`` is not perpendicular to
    ``x_C``), ``x_Q = y_Q x z_Q`` (A.12); then the Z-Y-X angles of eq. (4.9).

    Parameters
    ----------
    acceleration : array_like (n, 3)
        Reference accelerations [m/s^2] (NED).
    yaw_rad : float or array_like (n,)
        Reference yaw [rad].
    g : float
        Gravity [m/s^2].

    Returns
    -------
    ndarray (n, 3)
        ``(roll, pitch, yaw)`` [rad] per row.
    """
    a = np.atleast_2d(np.asarray(acceleration, dtype=float))
    t = a - np.array([0.0, 0.0, g])
    z = -t / np.linalg.norm(t, axis=1, keepdims=True)
    psi = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (a.shape[0],))
    cp, sp = np.cos(psi), np.sin(psi)
    zx, zy, zz = z[:, 0], z[:, 1], z[:, 2]
    # y = z x x_C with x_C = [cos psi, sin psi, 0] (A.10), normalised
    yx, yy, yz = -zz * sp, zz * cp, zx * sp - zy * cp
    ny = np.sqrt(yx * yx + yy * yy + yz * yz)
    yx, yy, yz = yx / ny, yy / ny, yz / ny
    # x = y x z (A.12)
    xx = yy * zz - yz * zy
    xy = yz * zx - yx * zz
    xz = yx * zy - yy * zx
    x = np.stack([xx, xy, xz], axis=1)
    y = np.stack([yx, yy, yz], axis=1)
    # R = [x y z] columns: R[2,0] = x_z, R[2,1] = y_z, R[2,2] = z_z, R[1,0] = x_y, R[0,0] = x_x
    pitch = -np.arcsin(np.clip(x[:, 2], -1.0, 1.0))
    roll = np.arctan2(y[:, 2], z[:, 2])
    yaw = np.arctan2(x[:, 1], x[:, 0])
    return np.stack([roll, pitch, yaw], axis=1)


class SwingPropagator:
    """Exact discrete form of the swing prediction, eqs. (3.29)-(3.30), over the horizon.

    Eq. (3.30) per horizontal axis, written for the payload offset
    ``e = x_dp - x_dq`` from the reference quadrotor position:
    ``eddot = -w^2 e - xddot_dq`` with ``w = 2 pi / T_d``. The reference
    acceleration is taken linear between samples (first-order hold), for which
    the discretisation below is exact; it is the same model, in the same form,
    as the online ``companion.control.swing_prediction.SwingPredictor`` that
    Controller C uses, so Controller D's horizon starts from, and continues,
    that prediction. ``z`` follows from the constraint (3.31)
    (:func:`cable_direction_from_offsets`).

    Parameters
    ----------
    swing_period_s : float
        ``T_d`` [s] (eq. (3.20)).
    dt_s : float
        Step [s].
    """

    def __init__(self, swing_period_s: float, dt_s: float):
        if not (swing_period_s > 0 and dt_s > 0):
            raise ValueError("swing_period_s and dt_s must be positive")
        w2 = (2.0 * math.pi / swing_period_s) ** 2
        # augmented state [e, edot, a, adot]: edot' = -w2 e - a, a' = adot, adot' = 0
        aug = np.zeros((4, 4))
        aug[0, 1] = 1.0
        aug[1, 0] = -w2
        aug[1, 2] = -1.0
        aug[2, 3] = 1.0
        E = scipy.linalg.expm(aug * dt_s)
        self.phi = E[:2, :2]
        self.gam_a = E[:2, 2]
        self.gam_da = E[:2, 3] / dt_s
        self.dt_s = dt_s

    def horizon_matrices(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Matrices of the n-step recursion of eq. (3.30): ``e_{1..n} = P @ [e_0; edot_0] + G @ a_{0..n}``.

        Returns
        -------
        P : ndarray (n, 2)
        G : ndarray (n, n + 1)
        """
        cached = getattr(self, "_mats", {}).get(n)
        if cached is not None:
            return cached
        P = np.empty((n, 2))
        G = np.zeros((n, n + 1))
        Phi_k = np.eye(2)
        # s_{k+1} = Phi s_k + (ga - gd) a_k + gd a_{k+1}
        b0 = self.gam_a - self.gam_da
        b1 = self.gam_da
        Gs = np.zeros((2, n + 1))            # state rows of the input map, updated recursively
        for k in range(n):
            Phi_k = self.phi @ Phi_k
            Gs = self.phi @ Gs
            Gs[:, k] += b0
            Gs[:, k + 1] += b1
            P[k] = Phi_k[0]
            G[k] = Gs[0]
        if not hasattr(self, "_mats"):
            self._mats = {}
        self._mats[n] = (P, G)
        return P, G

    def propagate(self, offset, offset_rate, acc_xy):
        """Propagate the offsets of eq. (3.30) over a horizon.

        Parameters
        ----------
        offset, offset_rate : array_like (2,)
            ``e`` [m] and ``edot`` [m/s] (x, y) at the time of ``acc_xy[0]``.
        acc_xy : array_like (n + 1, 2)
            Reference quadrotor horizontal accelerations at ``t_0 .. t_n`` [m/s^2].

        Returns
        -------
        ndarray (n, 2)
            Offsets ``e`` at ``t_1 .. t_n`` [m].
        """
        acc_xy = np.asarray(acc_xy, dtype=float)
        P, G = self.horizon_matrices(acc_xy.shape[0] - 1)
        s0 = np.array([offset, offset_rate], dtype=float)          # (2 states, 2 axes)
        return P @ s0 + G @ acc_xy


def cable_direction_from_offsets(dxy, length_m: float) -> np.ndarray:
    """Unit cable vector of eq. (4.23) from horizontal payload offsets, using eq. (3.31).

    Parameters
    ----------
    dxy : array_like (n, 2)
        ``(x_dp - x_dq, y_dp - y_dq)`` [m].
    length_m : float
        Pendulum length ``l`` [m].

    Returns
    -------
    ndarray (n, 3)
        ``c_hat = (r_dp - r_dq)/|r_dp - r_dq|`` with the payload below (``z > 0`` in NED).
    """
    d = np.atleast_2d(np.asarray(dxy, dtype=float)) / length_m
    h2 = np.minimum(np.sum(d * d, axis=1), 1.0)
    dz = np.sqrt(1.0 - h2)
    c = np.column_stack([d, dz])
    return c / np.linalg.norm(c, axis=1, keepdims=True)
