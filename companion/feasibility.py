"""Input-feasibility verification of a shaped trajectory (the step the thesis names as missing, sec. 2.3.2).

The test follows Mueller, Hehn and D'Andrea, "A computationally efficient
motion primitive for quadrocopter trajectory generation" (IEEE T-RO 2015, ref.
[35] of the thesis), sec. on input feasibility. With the mass-normalised
thrust ``f = ||a - g||`` (NED, ``g = [0, 0, g]``), a trajectory is input
feasible when, for all ``t`` in ``[0, T_F]``,

* ``f_min <= f(t) <= f_max`` and
* the roll/pitch body rate ``||omega_xy|| = ||j - (j.n) n|| / f <= ||j|| / f
  <= omega_max`` (``n = (a - g)/f`` the thrust direction, ``j`` the jerk).

Each section ``[t1, t2]`` is tested conservatively: a box around the
acceleration (per-axis minimum and maximum from the roots of the jerk, the
derivative of the cubic acceleration) bounds ``f`` from above and below, and
the largest ``||j||^2`` (from the roots of the snap) bounds the body rate. A
section passes if all bounds hold; it is proven infeasible if the thrust or
the body rate at an end point violates a bound, or one axis alone drives
``|a_i - g_i|`` above ``f_max``; otherwise it is halved and both halves tested,
down to ``min_interval_s`` (then "indeterminable").

Differences from the paper, both deliberate:

* The shaped trajectory is a piecewise quintic with pieces between the
  breakpoints ``t_i`` and ``T_U + t_i`` (:class:`~companion.trajectory.ShapedTrajectory`),
  so every piece is tested separately (jerk jumps between them). The thesis's
  argument that feasibility of ``x_ex`` carries over to the convex combination
  ``sum A_i x_ex(t - t_i)`` (sec. 2.3.2) holds for the convex maximum-thrust
  bound only; the minimum-thrust and body-rate bounds are not convex, so the
  shaped pieces themselves are checked.
* A section is tested before its length is compared with ``min_interval_s``
  (a short piece between two nearby breakpoints is still decided), and the
  actual body rate at the section end points is checked, which can prove a
  body-rate violation (the paper's test only ever proves thrust violations).

Pure math, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.frames import GRAVITY_M_S2

__all__ = ["FeasibilityResult", "check_feasibility", "thrust_and_body_rate"]

_STATUSES = ("feasible", "infeasible", "indeterminable")


@dataclass(frozen=True)
class FeasibilityResult:
    """Outcome of :func:`check_feasibility`.

    Attributes
    ----------
    status : str
        ``"feasible"`` (proven), ``"infeasible"`` (proven) or
        ``"indeterminable"`` (neither could be proven down to ``min_interval_s``).
    reason : str
        Human-readable explanation naming the bound and the value.
    t_s : float or None
        Time [s] of the violation (infeasible) or start of the undecided
        section (indeterminable); ``None`` when feasible.
    sections_checked : int
        Number of sections tested (a measure of the splitting effort).
    bound : str or None
        The bound violated (infeasible) or undecided (indeterminable): ``"thrust_max_m_s2"``,
        ``"thrust_min_m_s2"`` or ``"body_rate_max_rad_s"`` (several, comma-separated, when
        undecided); None when feasible.
    value : float or None
        The violating thrust [m/s^2] or body rate [rad/s] at ``t_s`` (infeasible only).
    """

    status: str
    reason: str
    t_s: float | None
    sections_checked: int = 0
    bound: str | None = None
    value: float | None = None

    @property
    def feasible(self) -> bool:
        return self.status == "feasible"


def thrust_and_body_rate(acceleration, jerk, g: float = GRAVITY_M_S2):
    """Mass-normalised thrust and roll/pitch body-rate magnitude of a reference.

    Parameters
    ----------
    acceleration, jerk : array_like, shape (..., 3)
        NED acceleration [m/s^2] and jerk [m/s^3].
    g : float
        Gravitational acceleration [m/s^2] (``+z`` in NED).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``f = ||a - g||`` [m/s^2] and ``||omega_xy|| = ||j - (j.n) n|| / f``
        [rad/s] (``inf`` where ``f == 0``).
    """
    a = np.asarray(acceleration, dtype=float)
    j = np.asarray(jerk, dtype=float)
    spec = a - np.array([0.0, 0.0, g])
    f = np.linalg.norm(spec, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = spec / f[..., None]
        perp = j - np.sum(j * n, axis=-1)[..., None] * n
        rate = np.where(f > 0.0, np.linalg.norm(perp, axis=-1) / f, np.inf)
    return f, rate


def _poly(c, u):
    """Horner evaluation of ascending coefficients ``c`` (shape (k, 3)) at scalar ``u``."""
    out = c[-1]
    for ck in c[-2::-1]:
        out = out * u + ck
    return out


def _interior_roots(c0: float, c1: float, c2: float, lo: float, hi: float) -> list[float]:
    """Real roots in ``(lo, hi)`` of ``c0 + c1 u + c2 u^2``."""
    scale = max(abs(c0), abs(c1) * max(abs(lo), abs(hi), 1.0), abs(c2) * max(lo * lo, hi * hi, 1.0))
    if scale == 0.0:
        return []
    if abs(c2) <= 1e-14 * scale:
        if abs(c1) <= 1e-14 * scale:
            return []
        roots = [-c0 / c1]
    else:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc < 0.0:
            return []
        sq = math.sqrt(disc)
        q = -0.5 * (c1 + math.copysign(sq, c1))
        roots = [q / c2] + ([c0 / q] if q != 0.0 else [])
    return [r for r in roots if lo < r < hi]


class _Piece:
    """Derivative coefficients (ascending, in local time u) of one quintic piece, 3 axes."""

    def __init__(self, coef: np.ndarray):
        c = np.asarray(coef, dtype=float)          # (6, 3): position coefficients
        self.acc = np.array([2 * c[2], 6 * c[3], 12 * c[4], 20 * c[5]])   # (4, 3)
        self.jerk = np.array([6 * c[3], 24 * c[4], 60 * c[5]])             # (3, 3)
        self.snap = np.array([24 * c[4], 120 * c[5]])                      # (2, 3)

    def acc_range(self, lo: float, hi: float):
        """Per-axis min and max of the acceleration on ``[lo, hi]`` and where they occur."""
        amin = np.empty(3)
        amax = np.empty(3)
        tmin = np.empty(3)
        tmax = np.empty(3)
        for i in range(3):
            cand = [lo, hi] + _interior_roots(*self.jerk[:, i], lo, hi)
            vals = [_poly(self.acc[:, i], u) for u in cand]
            k_min = int(np.argmin(vals))
            k_max = int(np.argmax(vals))
            amin[i], tmin[i] = vals[k_min], cand[k_min]
            amax[i], tmax[i] = vals[k_max], cand[k_max]
        return amin, amax, tmin, tmax

    def max_jerk_sq(self, lo: float, hi: float) -> float:
        """``sum_i max_u j_i(u)^2`` on ``[lo, hi]`` (an upper bound of ``max ||j||^2``)."""
        total = 0.0
        for i in range(3):
            s0, s1 = self.snap[:, i]
            cand = [lo, hi]
            if s1 != 0.0 and lo < -s0 / s1 < hi:
                cand.append(-s0 / s1)
            total += max(_poly(self.jerk[:, i], u) ** 2 for u in cand)
        return total


def _check_number(name: str, value, positive: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (positive and v == 0.0):
        raise ValueError(f"{name} must be finite and {'> 0' if positive else '>= 0'}, got {value!r}")
    return v


def check_feasibility(traj, thrust_min_m_s2: float, thrust_max_m_s2: float,
                      body_rate_max_rad_s: float, g: float = GRAVITY_M_S2,
                      min_interval_s: float = 0.02) -> FeasibilityResult:
    """Verify a shaped trajectory against thrust and body-rate bounds on ``[0, T_F]`` (Mueller et al.).

    Parameters
    ----------
    traj : companion.trajectory.ShapedTrajectory
        Output of :func:`companion.trajectory.plan` (shaped or unshaped).
    thrust_min_m_s2, thrust_max_m_s2 : float
        Mass-normalised thrust bounds ``f_min < f_max`` [m/s^2] (total thrust
        over total mass, e.g. ``4 k_t Omega_max^2 / m``).
    body_rate_max_rad_s : float
        Bound on the roll/pitch body-rate magnitude [rad/s].
    g : float
        Gravitational acceleration [m/s^2] (``+z`` in NED).
    min_interval_s : float
        Smallest section [s] the recursive splitting produces before
        answering "indeterminable" (the paper's ``minTimeSection``).

    Returns
    -------
    FeasibilityResult
        ``feasible`` / ``infeasible`` (the first violation found, with the
        bound, the value and ``t_s``; sections are examined in time order, but
        a box test on a long section may prove a later violation before an
        earlier one is seen) / ``indeterminable`` (first undecided section;
        reported only when no violation is found anywhere).
    """
    b = _Bounds.validated(thrust_min_m_s2, thrust_max_m_s2, body_rate_max_rad_s, g, min_interval_s)
    try:
        edges = np.asarray(traj.breakpoints_s, dtype=float)
        coefs = np.asarray(traj.piece_coefficients, dtype=float)
        origins = np.asarray(traj.piece_origins_s, dtype=float)
    except AttributeError:
        raise ValueError(f"traj must be a ShapedTrajectory (from companion.trajectory.plan), got {traj!r}") from None
    sections = 0
    undecided: tuple[float, str] | None = None

    for k in range(1, len(edges)):
        piece = _Piece(coefs[k])
        origin = origins[k]
        piece_end = edges[k] - origin
        stack = [(edges[k - 1] - origin, piece_end)]
        while stack:
            lo, hi = stack.pop()
            sections += 1
            # 1. exact thrust and body rate at the section end points: proves infeasibility
            violation = _endpoint_violation(piece, origin, lo, hi, piece_end, b)
            # 2. box bounds over the section
            amin, amax, tmin, tmax = piece.acc_range(lo, hi)
            violation = violation or _single_axis_violation(piece, origin, amin, amax, tmin, tmax, b)
            if violation is not None:
                return violation.result(sections)
            unproven = _unproven_bounds(piece, lo, hi, amin - b.gravity, amax - b.gravity, b)
            if not unproven:
                continue
            # 3. split, or give up on this section
            if hi - lo < 2.0 * b.min_interval_s:
                if undecided is None:
                    undecided = (float(origin + lo), ", ".join(unproven))
                continue
            mid = 0.5 * (lo + hi)
            stack.append((mid, hi))
            stack.append((lo, mid))     # examined first: time order
    if undecided is not None:
        t, which = undecided
        return FeasibilityResult("indeterminable", f"could not decide the {which} bound on a section of "
                                 f"less than {2 * b.min_interval_s:.3g} s starting at t = {t:.4g} s", t, sections,
                                 which)
    return FeasibilityResult("feasible", f"thrust within [{b.fmin:.4g}, {b.fmax:.4g}] m/s^2 and roll/pitch body "
                             f"rate <= {b.wmax:.4g} rad/s on [0, {float(edges[-1]):.4g}] s", None, sections)


@dataclass(frozen=True)
class _Bounds:
    """The validated bounds of one check: thrust ``[fmin, fmax]`` [m/s^2], body rate ``wmax`` [rad/s]."""

    fmin: float
    fmax: float
    wmax: float
    g: float
    min_interval_s: float

    @classmethod
    def validated(cls, thrust_min_m_s2, thrust_max_m_s2, body_rate_max_rad_s, g, min_interval_s) -> "_Bounds":
        fmin = _check_number("thrust_min_m_s2", thrust_min_m_s2)
        fmax = _check_number("thrust_max_m_s2", thrust_max_m_s2, positive=True)
        if not fmax > fmin:
            raise ValueError(f"thrust_max_m_s2 = {fmax!r} must exceed thrust_min_m_s2 = {fmin!r}")
        wmax = _check_number("body_rate_max_rad_s", body_rate_max_rad_s, positive=True)
        gg = _check_number("g", g, positive=True)
        return cls(fmin, fmax, wmax, gg, _check_number("min_interval_s", min_interval_s, positive=True))

    @property
    def gravity(self) -> np.ndarray:
        """``[0, 0, g]`` (NED) [m/s^2]."""
        return np.array([0.0, 0.0, self.g])


@dataclass(frozen=True)
class _Violation:
    """A proven violation: the reason, when, which bound and the violating value."""

    reason: str
    t_s: float
    bound: str
    value: float

    def result(self, sections: int) -> FeasibilityResult:
        return FeasibilityResult("infeasible", self.reason, self.t_s, sections, self.bound, self.value)


def _endpoint_violation(piece: _Piece, origin: float, lo: float, hi: float, piece_end: float,
                        b: _Bounds) -> _Violation | None:
    """The exact thrust and body rate at the section's end points against the bounds."""
    for u in (lo, hi):
        a = _poly(piece.acc, u)
        jv = _poly(piece.jerk, u)
        f, rate = thrust_and_body_rate(a, jv, b.g)
        t = float(origin + u)
        if f > b.fmax:
            return _Violation(f"thrust {f:.4g} m/s^2 exceeds thrust_max_m_s2 = {b.fmax:.4g} at t = {t:.4g} s",
                              t, "thrust_max_m_s2", float(f))
        if f < b.fmin:
            return _Violation(f"thrust {f:.4g} m/s^2 is below thrust_min_m_s2 = {b.fmin:.4g} at t = {t:.4g} s",
                              t, "thrust_min_m_s2", float(f))
        if rate > b.wmax:
            side = " (limit from the left: jerk jumps there)" if u == piece_end else ""
            return _Violation(f"roll/pitch body rate {rate:.4g} rad/s exceeds "
                              f"body_rate_max_rad_s = {b.wmax:.4g} at t = {t:.4g} s{side}",
                              t, "body_rate_max_rad_s", float(rate))
    return None


def _single_axis_violation(piece: _Piece, origin: float, amin, amax, tmin, tmax, b: _Bounds) -> _Violation | None:
    """One axis alone drives ``|a_i - g_i|`` above ``f_max`` somewhere in the section (box extremes)."""
    grav = b.gravity
    v1 = amin - grav
    v2 = amax - grav
    for i in range(3):
        if max(abs(v1[i]), abs(v2[i])) > b.fmax:
            u = tmin[i] if abs(v1[i]) >= abs(v2[i]) else tmax[i]
            t = float(origin + u)
            a = _poly(piece.acc, u)
            f = float(np.linalg.norm(a - grav))
            return _Violation(f"thrust {f:.4g} m/s^2 exceeds thrust_max_m_s2 = {b.fmax:.4g} at t = {t:.4g} s "
                              f"(axis {'xyz'[i]} alone)", t, "thrust_max_m_s2", f)
    return None


def _unproven_bounds(piece: _Piece, lo: float, hi: float, v1, v2, b: _Bounds) -> list[str]:
    """The bounds the section's box (``v1 = a_min - g``, ``v2 = a_max - g``) does not prove; empty: it passes."""
    f_lo_sq = float(np.sum(np.where(v1 * v2 < 0.0, 0.0, np.minimum(np.abs(v1), np.abs(v2)) ** 2)))
    f_hi_sq = float(np.sum(np.maximum(np.abs(v1), np.abs(v2)) ** 2))
    j_sq = piece.max_jerk_sq(lo, hi)
    w_bound = math.sqrt(j_sq / f_lo_sq) if f_lo_sq > 1e-12 else math.inf
    return [name for name, ok in (("thrust_max_m_s2", f_hi_sq <= b.fmax * b.fmax),
                                  ("thrust_min_m_s2", f_lo_sq >= b.fmin * b.fmin),
                                  ("body_rate_max_rad_s", w_bound <= b.wmax)) if not ok]
