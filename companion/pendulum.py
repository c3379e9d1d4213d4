"""Natural frequency of the slung load: thesis sec. 2.4, eqs. (2.55)-(2.76), and eq. (3.20).

Two models:

* the point-mass pendulum, ``omega = sqrt(g / l)`` and ``T_d = 2 pi sqrt(l / g)``
  (eqs. (2.55), (2.56)), with the pendulum length of eq. (3.20): the cable's
  unstretched length plus the distance from the cable's payload attachment to
  the payload's centre of mass;
* the planar rigid-body pendulum of Fig. 2.12 (a massless rigid link ``l_1``
  to a body whose centre of mass is ``l_2`` beyond the mount), linearised as
  ``M alpha'' + K alpha = 0`` (eq. (2.71)), whose two modes follow from
  ``det(K - w^2 M) = 0`` (eqs. (2.72)-(2.76)).

Thesis typos (the correct forms are implemented; tests check them):

* eq. (2.67) writes the potential term as ``l_2 (1 - alpha_1^2/2)``; the small
  angle expansion of ``l_2 cos(alpha_2)`` is ``l_2 (1 - alpha_2^2/2)``, which is
  what the equations of motion (2.69)-(2.70) actually use;
* eq. (2.73)'s discriminant subtracts ``4 m^3 l_1^3 l_2^3 g^2 I_p``; expanding
  ``det(K - w^2 M)`` of eq. (2.71) gives ``4 (m l_1^2 I_p)(m^2 g^2 l_1 l_2) =
  4 m^3 g^2 l_1^3 l_2 I_p``, which is also what eq. (2.74) contains after
  substituting ``I_p = 2/3 m l_2^2`` (``8/3 m^4 l_1^3 l_2^3 g^2``).

Pure math, no I/O.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import GRAVITY_M_S2

__all__ = [
    "point_mass_frequency", "point_mass_period", "pendulum_length", "rigid_body_modes",
    "rigid_body_matrices", "square_section_inertia",
]


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def point_mass_frequency(length_m: float, g: float = GRAVITY_M_S2) -> float:
    """Undamped natural frequency of a point-mass pendulum, ``omega = sqrt(g / l)``, eq. (2.55).

    Parameters
    ----------
    length_m : float
        Pendulum length ``l`` [m] (eq. (3.20) for the vehicle).
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    float
        ``omega`` [rad/s].
    """
    return math.sqrt(_positive("g", g) / _positive("length_m", length_m))


def point_mass_period(length_m: float, g: float = GRAVITY_M_S2) -> float:
    """Period of a point-mass pendulum, ``T_d = 2 pi sqrt(l / g)``, eqs. (2.56), (3.20).

    Parameters
    ----------
    length_m : float
        Pendulum length ``l`` [m].
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    float
        ``T_d`` [s] (undamped, so the damped period of eq. (2.4) with zeta = 0).
    """
    return 2.0 * math.pi * math.sqrt(_positive("length_m", length_m) / _positive("g", g))


def point_mass_length(period_s: float, g: float = GRAVITY_M_S2) -> float:
    """Length of the point-mass pendulum with period ``T_d``: eq. (2.56) inverted, ``l = g (T_d / 2 pi)^2`` [m]."""
    return _positive("g", g) * (_positive("period_s", period_s) / (2.0 * math.pi)) ** 2


def pendulum_length(cable_unstretched_m: float, payload_attachment_m) -> float:
    """Pendulum length ``l = l_1^0 + ||x^{p1}||_2``, eq. (3.20).

    Parameters
    ----------
    cable_unstretched_m : float
        Unstretched cable length ``l_1^0`` [m].
    payload_attachment_m : float or array_like of 3
        Position of the cable's attachment point relative to the payload's
        centre of mass [m] (a 3-vector in the payload frame, or its norm).

    Returns
    -------
    float
        ``l`` [m].
    """
    l0 = _positive("cable_unstretched_m", cable_unstretched_m)
    a = np.asarray(payload_attachment_m, dtype=float)
    if a.shape not in ((), (3,)):
        raise ValueError(f"payload_attachment_m must be a scalar or a 3-vector, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("payload_attachment_m must be finite")
    return l0 + float(np.linalg.norm(a)) if a.shape == (3,) else l0 + abs(float(a))


def square_section_inertia(mass_kg: float, l2_m: float) -> float:
    """``I_p = 2/3 m_p l_2^2``: uniform body of square cross-section with side ``2 l_2`` (sec. 2.4)."""
    return 2.0 / 3.0 * mass_kg * l2_m * l2_m


def rigid_body_matrices(l1_m: float, l2_m: float, mass_kg: float, inertia_kg_m2: float | None = None,
                        g: float = GRAVITY_M_S2) -> tuple[np.ndarray, np.ndarray]:
    """Mass and stiffness matrices ``M``, ``K`` of the linearised rigid-body pendulum, eq. (2.71).

    ``M = [[m l1^2, m l1 l2], [m l1 l2, I_p + m l2^2]]``, ``K = diag(m g l1, m g l2)``.
    """
    l1 = _positive("l1_m", l1_m)
    l2 = _positive("l2_m", l2_m)
    m = _positive("mass_kg", mass_kg)
    gg = _positive("g", g)
    ip = square_section_inertia(m, l2) if inertia_kg_m2 is None else _positive("inertia_kg_m2", inertia_kg_m2)
    mm = np.array([[m * l1 * l1, m * l1 * l2], [m * l1 * l2, ip + m * l2 * l2]])
    kk = np.diag([m * gg * l1, m * gg * l2])
    return mm, kk


def rigid_body_modes(l1_m: float, l2_m: float, mass_kg: float, inertia_kg_m2: float | None = None,
                     g: float = GRAVITY_M_S2) -> tuple[float, float]:
    """Both natural frequencies of the rigid-body pendulum of Fig. 2.12, eqs. (2.71)-(2.76).

    Solves ``A w^4 - B w^2 + C = 0`` (eq. (2.72)) with ``A = m l1^2 I_p``,
    ``B = m^2 g l1 l2 (l1 + l2) + I_p m g l1``, ``C = m^2 g^2 l1 l2``;
    eq. (2.73) with its discriminant typo corrected to ``B^2 - 4 m^3 g^2 l1^3 l2 I_p``.
    The smaller root is computed as ``2C / (B + sqrt(B^2 - 4AC))`` (no
    cancellation as ``l_2 -> 0``).

    Parameters
    ----------
    l1_m : float
        Link (cable) length from the pivot to the payload mount ``l_1`` [m].
    l2_m : float
        Distance from the mount to the payload's centre of mass ``l_2`` [m], > 0.
    mass_kg : float
        Payload mass ``m_p`` [kg].
    inertia_kg_m2 : float, optional
        Payload moment of inertia about its centre of mass ``I_p`` [kg m^2];
        ``None`` uses the square section ``I_p = 2/3 m l_2^2`` (eqs. (2.74)-(2.76),
        where the mass cancels).
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    (float, float)
        ``(omega_1, omega_2)`` [rad/s]: ``omega_1`` the fast mode of the payload
        about its mount, ``omega_2`` the pendulous mode (the one to shape for).
    """
    mm, _ = rigid_body_matrices(l1_m, l2_m, mass_kg, inertia_kg_m2, g)
    l1, l2, m, gg = float(l1_m), float(l2_m), float(mass_kg), float(g)
    ip = mm[1, 1] - m * l2 * l2 if inertia_kg_m2 is None else float(inertia_kg_m2)
    a = m * l1 * l1 * ip                                     # (2.72)
    b = m * m * gg * l1 * l2 * (l1 + l2) + ip * m * gg * l1
    c = m * m * gg * gg * l1 * l2
    disc = b * b - 4.0 * m ** 3 * gg * gg * l1 ** 3 * l2 * ip  # (2.73), typo corrected (l2, not l2^3)
    root = math.sqrt(max(disc, 0.0))                          # >= 0 for a physical M, K
    w1_sq = (b + root) / (2.0 * a)
    w2_sq = 2.0 * c / (b + root)                              # = (b - root) / (2a)
    return math.sqrt(w1_sq), math.sqrt(w2_sq)
