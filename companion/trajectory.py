"""Non-rest-to-rest input-shaped trajectories: thesis sec. 2.3, Algorithms 1 and 2.

The flown (shaped) trajectory on each NED axis is the convolution of an
*extended* unshaped quintic ``x_ex`` with an input shaper (eqs. (2.24)-(2.27)
generalised to ``n`` impulses)::

    x_IS(t) = sum_i A_i x_ex(t - t_i),    T_F = T_U + T_S              (2.31), (2.38)

where ``x_ex`` is the quintic of eqs. (2.45)-(2.52) on ``[0, T_U]`` continued
with constant acceleration on both sides, eq. (2.30). The unshaped boundary
conditions ``x_0 .. a_U`` are obtained by inverting the boundary-condition
mapping of eqs. (2.31)-(2.44), written here once for any number of impulses
(:func:`shaped_boundary_conditions`, :func:`unshaped_boundary_conditions`), so
the shaped trajectory starts and ends exactly at the requested states and lasts
exactly ``duration_s``.

Algorithm 1 (:func:`plan`) additionally precomputes the shaped trajectory as a
piecewise quintic between the breakpoints ``t_i`` and ``T_U + t_i`` (a sum of
polynomials is a polynomial), so Algorithm 2 (:meth:`ShapedTrajectory.sample`)
is one table look-up and one small matrix product for all three axes and all
five derivatives. :meth:`ShapedTrajectory.sample_convolution` evaluates the
thesis's weighted sum literally and is used to verify the table.

Before ``t = 0`` and after ``T_F`` the trajectory continues with the constant
acceleration of its end states (a consequence of eq. (2.30)), so a scheduler may
sample it at any time.

Thesis typo corrected: eq. (2.30) prints the extension velocity for
``t > T_U`` as ``xdot_U (t - T_U) + xddot_U (t - T_U)``; the derivative of the
position extension is ``xdot_U + xddot_U (t - T_U)``, which is used here.

Pure math, no I/O. NED, SI units.
"""
from __future__ import annotations

import bisect
import math
import warnings as _warnings
from typing import Any, Mapping, NamedTuple

import numpy as np

from companion.shaping import Shaper

__all__ = [
    "TrajectorySample", "ShapedTrajectory", "AggressivePlanWarning", "plan",
    "quintic_coefficients", "shaped_boundary_conditions", "unshaped_boundary_conditions",
]


class TrajectorySample(NamedTuple):
    """Reference at one time or an array of times (NED, SI).

    Each field has shape ``(3,)`` for a scalar time and ``t.shape + (3,)`` for
    an array of times.
    """

    position: np.ndarray       # [m]
    velocity: np.ndarray       # [m/s]
    acceleration: np.ndarray   # [m/s^2]
    jerk: np.ndarray           # [m/s^3]
    snap: np.ndarray           # [m/s^4]


class AggressivePlanWarning(UserWarning):
    """The unshaped duration ``T_U`` does not exceed the shaper duration ``T_S`` (sec. 2.3)."""


_STATE_KEYS = ("position", "velocity", "acceleration")

# Derivative tables for power-basis quintics: d-th derivative of sum_j c_j u^j is
# sum_j FALL[d, j] c_j u^POW[d, j].
_NCOEF = 6
_NDER = 5
_J = np.arange(_NCOEF)
_FALL = np.array([[math.perm(j, d) if j >= d else 0 for j in range(_NCOEF)]
                  for d in range(_NDER)], dtype=float)
# Algorithm-2 table: entry [m, d] multiplies u^m in derivative d: (m+d)!/m! c_{m+d} (0 if m+d > 5)
_TABLE_INDEX = np.array([[min(m + d, _NCOEF - 1) for d in range(_NDER)] for m in range(_NCOEF)])
_TABLE_FACTOR = np.array([[math.perm(m + d, d) if m + d < _NCOEF else 0.0 for d in range(_NDER)]
                          for m in range(_NCOEF)])[None, :, :, None]
# Taylor-shift (re-centring) table: c'_j = sum_{m >= j} C(m, j) h^(m-j) c_m
_BINOM = np.array([[math.comb(m, j) if m >= j else 0 for m in range(_NCOEF)]
                   for j in range(_NCOEF)], dtype=float)
_SHIFT_POW = np.array([[max(m - j, 0) for m in range(_NCOEF)] for j in range(_NCOEF)])


# --------------------------------------------------------------------------- #
# Input parsing
# --------------------------------------------------------------------------- #
def _vec3(name: str, value: Any) -> np.ndarray:
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}") from None
    if v.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector (shape (3,)), got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite (no NaN/inf), got {v.tolist()}")
    return v


def _state(name: str, value: Any) -> dict[str, np.ndarray]:
    """Parse a state: a mapping / object with position, velocity, acceleration, or (p, v, a)."""
    if isinstance(value, Mapping):
        if "position" not in value:
            raise ValueError(f"{name} must give 'position' (and optionally 'velocity', 'acceleration')")
        unknown = set(value) - set(_STATE_KEYS)
        if unknown:
            raise ValueError(f"{name}: unknown key(s) {sorted(unknown)}; expected {_STATE_KEYS}")
        raw = [value.get(k, (0.0, 0.0, 0.0)) for k in _STATE_KEYS]
    elif all(hasattr(value, k) for k in _STATE_KEYS):      # e.g. a TrajectorySample
        raw = [getattr(value, k) for k in _STATE_KEYS]
    else:
        try:
            raw = list(value)
        except TypeError:
            raise ValueError(f"{name} must be a mapping with position/velocity/acceleration "
                             f"or a sequence (p, v, a), got {value!r}") from None
        if len(raw) != 3:
            raise ValueError(f"{name} must be a sequence of 3 vectors (p, v, a), got {len(raw)} items")
    out = {k: _vec3(f"{name}[{k!r}]", r) for k, r in zip(_STATE_KEYS, raw)}
    for v in out.values():
        v.setflags(write=False)
    return out


def _duration(value: Any) -> float:
    try:
        d = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"duration_s must be a real number of seconds, got {value!r}") from None
    if not math.isfinite(d) or d <= 0.0:
        raise ValueError(f"duration_s must be finite and > 0 s, got {value!r}")
    return d


# --------------------------------------------------------------------------- #
# Boundary-condition mapping, eqs. (2.31)-(2.44), for n impulses
# --------------------------------------------------------------------------- #
def _moments(amplitudes: np.ndarray, times: np.ndarray) -> tuple[float, float, float, float]:
    """``S1 = sum A_i t_i``, ``S2 = sum A_i t_i^2``, ``D1 = sum A_i (T_S - t_i)``, ``D2`` likewise squared."""
    a = np.asarray(amplitudes, dtype=float)
    t = np.asarray(times, dtype=float)
    d = t[-1] - t
    return float(a @ t), float(a @ (t * t)), float(a @ d), float(a @ (d * d))


def shaped_boundary_conditions(amplitudes, times, x0, v0, a0, xu, vu, au):
    """Shaped boundary states from the unshaped ones, eqs. (2.32)-(2.37), (2.39)-(2.44).

    For ``n`` impulses with ``sum A_i = 1`` and ``d_i = T_S - t_i``::

        x0_IS = x0 - v0 S1 + a0 S2 / 2,   v0_IS = v0 - a0 S1,   a0_IS = a0
        xF_IS = xU + vU D1 + aU D2 / 2,   vF_IS = vU + aU D1,   aF_IS = aU

    with ``S1 = sum A_i t_i``, ``S2 = sum A_i t_i^2``, ``D1 = sum A_i d_i``,
    ``D2 = sum A_i d_i^2``; eqs. (2.32)-(2.37) are the case n = 2 and
    (2.39)-(2.44) n = 4.

    Parameters
    ----------
    amplitudes, times : array_like
        Shaper impulses ``A_i`` [-] and times ``t_i`` [s].
    x0, v0, a0, xu, vu, au : array_like
        Unshaped start (``t = 0``) and end (``t = T_U``) position [m],
        velocity [m/s] and acceleration [m/s^2] (any broadcastable shape).

    Returns
    -------
    tuple
        ``(x0_IS, v0_IS, a0_IS, xF_IS, vF_IS, aF_IS)``.
    """
    s1, s2, d1, d2 = _moments(amplitudes, times)
    x0, v0, a0, xu, vu, au = (np.asarray(q, dtype=float) for q in (x0, v0, a0, xu, vu, au))
    return (x0 - v0 * s1 + 0.5 * a0 * s2, v0 - a0 * s1, a0.copy(),
            xu + vu * d1 + 0.5 * au * d2, vu + au * d1, au.copy())


def unshaped_boundary_conditions(amplitudes, times, x0_is, v0_is, a0_is, xf_is, vf_is, af_is):
    """Inverse of :func:`shaped_boundary_conditions` (Algorithm 1, step 2).

    ``a0 = a0_IS``, ``v0 = v0_IS + a0 S1``, ``x0 = x0_IS + v0 S1 - a0 S2 / 2``;
    ``aU = aF_IS``, ``vU = vF_IS - aU D1``, ``xU = xF_IS - vU D1 - aU D2 / 2``.

    Returns
    -------
    tuple
        ``(x0, v0, a0, xU, vU, aU)`` of the unshaped quintic.
    """
    s1, s2, d1, d2 = _moments(amplitudes, times)
    x0_is, v0_is, a0_is, xf_is, vf_is, af_is = (
        np.asarray(q, dtype=float) for q in (x0_is, v0_is, a0_is, xf_is, vf_is, af_is))
    a0 = a0_is.copy()
    v0 = v0_is + a0 * s1
    x0 = x0_is + v0 * s1 - 0.5 * a0 * s2
    au = af_is.copy()
    vu = vf_is - au * d1
    xu = xf_is - vu * d1 - 0.5 * au * d2
    return x0, v0, a0, xu, vu, au


def quintic_coefficients(x0, v0, a0, xu, vu, au, duration_s: float):
    """``alpha, beta, gamma`` of the quintic (2.45) from eqs. (2.48)-(2.50) and (2.52).

    Parameters
    ----------
    x0, v0, a0, xu, vu, au : array_like
        Boundary position [m], velocity [m/s], acceleration [m/s^2] at
        ``t = 0`` and ``t = T_U``.
    duration_s : float
        ``T_U`` [s], > 0.

    Returns
    -------
    tuple of numpy.ndarray
        ``(alpha [m/s^5], beta [m/s^4], gamma [m/s^3])``.
    """
    t = float(duration_s)
    x0, v0, a0, xu, vu, au = (np.asarray(q, dtype=float) for q in (x0, v0, a0, xu, vu, au))
    dp = xu - x0 - v0 * t - 0.5 * a0 * t * t      # (2.48)
    dv = vu - v0 - a0 * t                         # (2.49)
    da = au - a0                                  # (2.50)
    t2, t3, t4, t5 = t * t, t ** 3, t ** 4, t ** 5
    alpha = (720.0 * dp - 360.0 * t * dv + 60.0 * t2 * da) / t5        # (2.52)
    beta = (-360.0 * t * dp + 168.0 * t2 * dv - 24.0 * t3 * da) / t5
    gamma = (60.0 * t2 * dp - 24.0 * t3 * dv + 3.0 * t4 * da) / t5
    return alpha, beta, gamma


# --------------------------------------------------------------------------- #
# The trajectory
# --------------------------------------------------------------------------- #
class ShapedTrajectory:
    """An input-shaped (or unshaped) trajectory on the three NED axes (output of Algorithm 1).

    Build it with :func:`plan`. Attributes (read-only by convention):

    duration : float
        Total duration ``T_F`` [s], exactly the requested ``duration_s``.
    shaper : Shaper or None
        The input shaper; ``None`` for the unshaped baseline (one quintic over
        ``T_F``, sec. 2.3.3).
    unshaped_duration_s : float
        ``T_U = T_F - T_S`` [s].
    shaper_duration_s : float
        ``T_S`` [s] (0 without a shaper).
    start, end : dict
        Requested shaped states at ``t = 0`` and ``t = T_F``: ``position``,
        ``velocity``, ``acceleration`` (each (3,)).
    unshaped_start, unshaped_end : dict
        States of the unshaped quintic at ``0`` and ``T_U`` (``x_0 .. a_U``).
    alpha, beta, gamma : numpy.ndarray
        Quintic coefficients of eq. (2.45) per axis, shape (3,).
    amplitudes, times : numpy.ndarray
        Impulses ``A_i``, ``t_i`` (``[1.0]``, ``[0.0]`` without a shaper).
    breakpoints_s : numpy.ndarray
        ``0 = b_0 < ... < b_M = T_F``: the times ``t_i`` and ``T_U + t_i``
        where jerk may jump (position, velocity, acceleration are continuous).
    piece_origins_s, piece_coefficients : numpy.ndarray
        Piecewise representation: piece 0 is ``t < 0``, piece ``k`` (1..M) is
        ``[b_{k-1}, b_k)``, piece M+1 is ``t >= T_F``; on piece ``k`` each
        axis is ``sum_j piece_coefficients[k, j, axis] (t - piece_origins_s[k])^j``.
    warnings : list of str
        Plan warnings (e.g. ``T_U <= T_S``).
    """

    def __init__(self, start, end, duration_s, shaper, amplitudes, times, t_u,
                 unshaped, abg, warnings):
        self.start = start
        self.end = end
        self.duration = duration_s
        self.shaper = shaper
        self.amplitudes = amplitudes
        self.times = times
        self.unshaped_duration_s = t_u
        self.shaper_duration_s = float(times[-1])
        x0, v0, a0, xu, vu, au = unshaped
        self.unshaped_start = {"position": x0, "velocity": v0, "acceleration": a0}
        self.unshaped_end = {"position": xu, "velocity": vu, "acceleration": au}
        self.alpha, self.beta, self.gamma = abg
        self.warnings = warnings
        # per-segment power-basis coefficients of x_ex in (tau - origin), shape (3 seg, 6, 3 axes):
        # 0: tau < 0 (origin 0); 1: quintic (origin 0); 2: tau > T_U (origin T_U). eq. (2.30), (2.45)
        zero = np.zeros(3)
        alpha, beta, gamma = abg
        self._segments = np.array([
            [x0, v0, 0.5 * a0, zero, zero, zero],
            [x0, v0, 0.5 * a0, gamma / 6.0, beta / 24.0, alpha / 120.0],
            # xu + vu s + au s^2 / 2: its derivative vu + au s is the (typo-corrected) velocity of (2.30)
            [xu, vu, 0.5 * au, zero, zero, zero],
        ])
        self._build_pieces()

    # -- Algorithm 1, precomputation of the shaped piecewise polynomial ----------
    def _build_pieces(self) -> None:
        t_i = self.times
        a_i = self.amplitudes
        t_u = self.unshaped_duration_s
        t_f = self.duration
        edges = np.concatenate([t_i, t_u + t_i])
        edges.sort()
        tol = 1e-12 * max(1.0, t_f)
        keep = np.concatenate([[True], np.diff(edges) > tol])
        edges = edges[keep]
        edges[0] = 0.0
        edges[-1] = t_f
        if edges.size < 2:  # cannot happen for T_U > 0; kept as a guard
            raise ValueError("duration_s: degenerate trajectory")
        left = edges[:-1]
        mid = 0.5 * (edges[:-1] + edges[1:])
        tau_mid = mid[:, None] - t_i[None, :]                       # (K, n)
        seg = np.where(tau_mid < 0.0, 0, np.where(tau_mid > t_u, 2, 1))
        seg_origin = np.where(seg == 2, t_u, 0.0)
        h = left[:, None] - t_i[None, :] - seg_origin               # (K, n)
        shift = _BINOM * h[:, :, None, None] ** _SHIFT_POW          # (K, n, 6, 6)
        shifted = shift @ self._segments[seg]                       # (K, n, 6, 3)
        coef = np.tensordot(a_i, shifted, axes=(0, 1))              # sum_i A_i (...), (K, 6, 3)
        s, e = self.start, self.end
        zero = np.zeros(3)
        pre = np.array([s["position"], s["velocity"], 0.5 * s["acceleration"], zero, zero, zero])
        post = np.array([e["position"], e["velocity"], 0.5 * e["acceleration"], zero, zero, zero])
        self.breakpoints_s = edges
        self.piece_origins_s = np.concatenate([[0.0], edges])
        self.piece_coefficients = np.concatenate([pre[None], coef, post[None]])
        # Algorithm 2 table: derivative d of piece k is sum_m u^m table[k, m, d, :], with
        # table[k, m, d] = (m+d)!/m! * c_{m+d}; flattened to (pieces, 6, 15) for one product per call
        table = self.piece_coefficients[:, _TABLE_INDEX, :] * _TABLE_FACTOR   # (pieces, 6, 5, 3)
        self._table = table.reshape(table.shape[0], _NCOEF, _NDER * 3)
        self._table_list = list(self._table)
        self._edges_list = edges.tolist()
        self._origins_list = self.piece_origins_s.tolist()
        for arr in (self.breakpoints_s, self.piece_origins_s, self.piece_coefficients):
            arr.setflags(write=False)

    # -- Algorithm 2 --------------------------------------------------------------
    def sample(self, t) -> TrajectorySample:
        """Shaped reference at time(s) ``t`` [s] after the start (Algorithm 2).

        Parameters
        ----------
        t : float or array_like
            Time(s) since the start of the trajectory [s]; any finite value
            (before 0 and after ``T_F`` the constant-acceleration continuation
            of the end states is returned).

        Returns
        -------
        TrajectorySample
            Position [m], velocity [m/s], acceleration [m/s^2], jerk [m/s^3],
            snap [m/s^4]; each (3,) for scalar ``t`` or ``t.shape + (3,)``.
            At a breakpoint the right-hand limit of jerk and snap is returned.
        """
        if np.ndim(t) == 0:
            tf = float(t)
            if not math.isfinite(tf):
                raise ValueError(f"t must be finite, got {t!r}")
            k = bisect.bisect_right(self._edges_list, tf)
            u = tf - self._origins_list[k]
            u2 = u * u
            out = np.array((1.0, u, u2, u2 * u, u2 * u2, u2 * u2 * u)) @ self._table_list[k]
            return TrajectorySample(out[0:3], out[3:6], out[6:9], out[9:12], out[12:15])
        ta = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(ta)):
            raise ValueError("t must be finite (no NaN/inf)")
        flat = ta.ravel()
        k = np.searchsorted(self.breakpoints_s, flat, side="right")
        u = flat - self.piece_origins_s[k]
        up = u[:, None] ** _J                                       # (N, 6)
        out = np.einsum("nm,nmq->nq", up, self._table[k])           # (N, 15)
        shape = ta.shape + (3,)
        return TrajectorySample(*(out[:, 3 * d:3 * d + 3].reshape(shape) for d in range(_NDER)))

    __call__ = sample

    def sample_rows(self, t) -> np.ndarray:
        """:meth:`sample` at many scalar times, as one ``(N, 15)`` array (position, velocity,
        acceleration, jerk, snap; 3 columns each), with the scalar path's arithmetic (the same
        powers of ``u`` and one 6-by-15 product per time), so each row equals ``sample(t[i])``
        bit for bit (tests/unit/sim_bridge/test_fast_loop.py). For loops that take a block of references at once.
        """
        ta = np.ascontiguousarray(t, dtype=float).ravel()
        if not np.all(np.isfinite(ta)):
            raise ValueError("t must be finite (no NaN/inf)")
        k = np.searchsorted(self.breakpoints_s, ta, side="right")     # bisect_right of sample()
        u = ta - self.piece_origins_s[k]
        u2 = u * u
        powers = np.empty((ta.size, 1, _NCOEF))
        powers[:, 0, 0] = 1.0
        powers[:, 0, 1] = u
        powers[:, 0, 2] = u2
        powers[:, 0, 3] = u2 * u
        powers[:, 0, 4] = u2 * u2
        powers[:, 0, 5] = u2 * u2 * u
        return np.matmul(powers, self._table[k])[:, 0, :]


    def sample_unshaped(self, t) -> TrajectorySample:
        """The extended unshaped trajectory ``x_ex(t)`` and its derivatives, eqs. (2.30), (2.45)-(2.47).

        Parameters
        ----------
        t : float or array_like
            Time [s] on the unshaped time axis (quintic on ``[0, T_U]``).

        Returns
        -------
        TrajectorySample
            Same shapes as :meth:`sample`. For ``t > T_U`` the velocity is
            ``xdot_U + xddot_U (t - T_U)`` (typo of eq. (2.30) corrected).
            Jerk and snap are right-continuous (at ``t = 0`` the quintic's, at
            ``t = T_U`` the extension's zeros).
        """
        ta = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(ta)):
            raise ValueError("t must be finite (no NaN/inf)")
        flat = ta.reshape(-1)
        t_u = self.unshaped_duration_s
        x0, v0, a0 = (self.unshaped_start[k] for k in _STATE_KEYS)
        xu, vu, au = (self.unshaped_end[k] for k in _STATE_KEYS)
        al, be, ga = self.alpha, self.beta, self.gamma
        tt = flat[:, None]
        pre = tt < 0.0
        post = tt >= t_u        # right-continuous, like sample(): jerk/snap at T_U are the extension's
        q = np.clip(tt, 0.0, t_u)                       # quintic branch (2.45)-(2.47)
        p = al / 120 * q ** 5 + be / 24 * q ** 4 + ga / 6 * q ** 3 + a0 / 2 * q ** 2 + v0 * q + x0
        v = al / 24 * q ** 4 + be / 6 * q ** 3 + ga / 2 * q ** 2 + a0 * q + v0
        a = al / 6 * q ** 3 + be / 2 * q ** 2 + ga * q + a0
        j = al / 2 * q ** 2 + be * q + ga
        s = al * q + be
        zero = np.zeros_like(p)
        # pre-extension (2.30), t < 0
        p = np.where(pre, x0 + v0 * tt + 0.5 * a0 * tt * tt, p)
        v = np.where(pre, v0 + a0 * tt, v)
        a = np.where(pre, a0, a)
        # post-extension (2.30), t > T_U; velocity with the typo corrected
        d = tt - t_u
        p = np.where(post, xu + vu * d + 0.5 * au * d * d, p)
        v = np.where(post, vu + au * d, v)
        a = np.where(post, au, a)
        ext = pre | post
        j = np.where(ext, zero, j)
        s = np.where(ext, zero, s)
        shape = ta.shape + (3,)
        return TrajectorySample(*(x.reshape(shape) for x in (p, v, a, j, s)))

    def sample_convolution(self, t) -> TrajectorySample:
        """Shaped reference by the literal weighted sum ``sum_i A_i x_ex(t - t_i)``, eqs. (2.24)-(2.27).

        Slower than :meth:`sample` (which evaluates the same function from its
        precomputed pieces); used to verify it.
        """
        ta = np.asarray(t, dtype=float)
        acc = None
        for a_i, t_i in zip(self.amplitudes, self.times):
            part = self.sample_unshaped(ta - t_i)
            acc = [a_i * x for x in part] if acc is None else [y + a_i * x for y, x in zip(acc, part)]
        return TrajectorySample(*acc)

    def __repr__(self) -> str:
        kind = self.shaper.kind if self.shaper is not None else "unshaped"
        return (f"ShapedTrajectory({kind}, duration={self.duration:.6g} s, "
                f"T_U={self.unshaped_duration_s:.6g} s, T_S={self.shaper_duration_s:.6g} s)")


def plan(start, end, duration_s, shaper: Shaper | None = None) -> ShapedTrajectory:
    """Algorithm 1: an input-shaped trajectory from ``start`` to ``end`` in ``duration_s``.

    Parameters
    ----------
    start, end : mapping or sequence
        Shaped boundary states at ``t = 0`` and ``t = T_F``: a mapping with
        ``position`` [m] and optionally ``velocity`` [m/s] and
        ``acceleration`` [m/s^2] (missing ones are zero), an object with those
        attributes (e.g. a :class:`TrajectorySample` of shape (3,)), or a
        sequence ``(p, v, a)``; each a 3-vector, NED.
    duration_s : float
        Total duration ``T_F`` [s] of the shaped trajectory; must exceed the
        shaper duration ``T_S``.
    shaper : Shaper or None
        Input shaper (:func:`companion.shaping.make_shaper`); ``None`` gives the
        unshaped baseline, one quintic over the whole ``T_F`` (sec. 2.3.3).

    Returns
    -------
    ShapedTrajectory

    Raises
    ------
    ValueError
        Non-finite or wrongly shaped state (the message names ``start[...]`` /
        ``end[...]``), non-positive/NaN ``duration_s``, ``duration_s <= T_S``,
        or a ``shaper`` that is not a :class:`Shaper`.

    Warns
    -----
    AggressivePlanWarning
        When ``T_U = T_F - T_S <= T_S``: the plan is valid but aggressive
        (sec. 2.3). The message is also stored in ``.warnings``.
    """
    s = _state("start", start)
    e = _state("end", end)
    t_f = _duration(duration_s)
    if shaper is None:
        amps = np.ones(1)
        times = np.zeros(1)
    elif isinstance(shaper, Shaper):
        amps = shaper.amplitudes
        times = shaper.times
    else:
        raise ValueError(f"shaper must be a companion.shaping.Shaper or None, got {shaper!r}")
    t_s = float(times[-1])
    t_u = t_f - t_s                                                  # (2.31), (2.38)
    if not t_u > 0.0:
        raise ValueError(f"duration_s = {t_f!r} s must exceed the {shaper.kind.upper()} shaper "
                         f"duration T_S = {t_s:.6g} s")
    notes: list[str] = []
    if shaper is not None and t_u <= t_s:
        msg = (f"unshaped duration T_U = {t_u:.4g} s <= shaper duration T_S = {t_s:.4g} s: "
               f"the plan meets its boundary conditions but is aggressive (thesis sec. 2.3); "
               f"durations above {2.0 * t_s:.4g} s avoid this")
        notes.append(msg)
        _warnings.warn(msg, AggressivePlanWarning, stacklevel=2)
    unshaped = unshaped_boundary_conditions(
        amps, times, s["position"], s["velocity"], s["acceleration"],
        e["position"], e["velocity"], e["acceleration"])
    abg = quintic_coefficients(*unshaped, t_u)
    return ShapedTrajectory(s, e, t_f, shaper, amps, times, t_u, unshaped, abg, notes)
