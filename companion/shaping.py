"""Input shapers and their residual vibration (thesis sec. 2.2, eqs. (2.1)-(2.12)).

An input shaper is a sequence of impulses ``(A_i, t_i)``, ``sum A_i = 1``,
``t_1 = 0``, that a reference is convolved with (eq. (2.13)) so that a lightly
damped second-order mode of damped period ``T_d`` (eq. (2.4)) is not left
oscillating. Shapers provided:

=========  =========================================================  ============
kind       impulses (``K`` of eq. (2.8), ``V`` = ``vtol``)             duration
=========  =========================================================  ============
``zv``     eq. (2.7): ``1/(1+K), K/(1+K)`` at ``0, T_d/2``             ``T_d/2``
``zvd``    eq. (2.9): binomial, n = 2                                  ``T_d``
``zvdd``   binomial n = 3: ``C(3,k) K^k/(1+K)^3`` at ``k T_d/2``       ``3T_d/2``
``zvddd``  binomial n = 4                                              ``2T_d``
``ei``     eq. (2.10) (undamped)                                       ``T_d``
``2ei``    eqs. (2.11)-(2.12) (undamped)                               ``3T_d/2``
``3ei``    Singhose's three-hump EI (undamped)                         ``2T_d``
``si``     specified insensitivity over a frequency range (numerical)  shortest
=========  =========================================================  ============

``si`` goes beyond the thesis (sec. 2.2.4 mentions SI shapers, ref. [16]):
the shortest positive shaper whose PRV stays ``<= V_tol`` over a whole
frequency range ``[f_lo, f_hi]`` (Singhose's specified-insensitivity
shapers), for a cable whose length is only known to lie in a range.
See :func:`specified_insensitivity_shaper`.

The EI family is closed-form for ``zeta = 0`` (as the thesis uses it,
Algorithm 1 input ``zeta_IS = 0``). For ``0 < zeta <= 0.25`` the same defining
conditions on eq. (2.3) (zeros, humps of height ``V_tol``) are solved
numerically for the damped mode and verified (:func:`_damped_ei_design`);
larger damping raises ``ValueError``.

Pure math, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
import numpy as np

__all__ = [
    "Shaper", "SHAPER_KINDS", "ALL_SHAPER_KINDS", "make_shaper", "damping_factor", "residual_vibration",
    "prv_vs_frequency_ratio", "prv_vs_damping", "insensitivity_width",
    "design_frequency_rad_s", "specified_insensitivity_shaper", "length_range_to_frequency_range_hz",
]

#: Accepted shaper kinds (lower case; :func:`make_shaper` is case-insensitive).
SHAPER_KINDS = ("zv", "zvd", "zvdd", "zvddd", "ei", "2ei", "3ei")
#: Every kind :func:`make_shaper` builds: the period-designed ones plus ``"si"`` (a frequency range).
ALL_SHAPER_KINDS = SHAPER_KINDS + ("si",)
_BINOMIAL_ORDER = {"zv": 1, "zvd": 2, "zvdd": 3, "zvddd": 4}
_EI_KINDS = ("ei", "2ei", "3ei")
#: Largest design damping ratio for which damped EI-family shapers are solved.
EI_MAX_ZETA = 0.25


@dataclass(frozen=True)
class Shaper:
    """A normalised impulse sequence ``h[t] = sum_i A_i delta(t - t_i)`` (eq. (2.14), (2.19)).

    Attributes
    ----------
    kind : str
        One of :data:`SHAPER_KINDS`.
    period_s : float
        Damped period ``T_d`` of the mode the shaper was designed for [s], eq. (2.4).
    zeta : float
        Design damping ratio ``zeta_IS`` [-].
    vtol : float
        Tolerable percentage residual vibration ``V_tol`` (as a fraction) of
        the EI family; recorded but unused by the ZV family.
    amplitudes : numpy.ndarray
        Impulse amplitudes ``A_i`` [-], positive, summing to one.
    times : numpy.ndarray
        Impulse times ``t_i`` [s], increasing, ``times[0] == 0``.
    """

    kind: str
    period_s: float
    zeta: float
    vtol: float
    amplitudes: np.ndarray = field(repr=False)
    times: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        a = np.array(self.amplitudes, dtype=float)
        t = np.array(self.times, dtype=float)
        a.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "times", t)

    @property
    def duration(self) -> float:
        """Shaper duration ``T_S = t_n`` [s] (sec. 2.2.3)."""
        return float(self.times[-1])

    @property
    def n_impulses(self) -> int:
        """Number of impulses ``n``."""
        return int(self.amplitudes.size)

    @property
    def design_omega_rad_s(self) -> float:
        """Undamped design frequency ``omega_IS = 2 pi / (T_d sqrt(1 - zeta_IS^2))`` [rad/s], eq. (2.4)."""
        return design_frequency_rad_s(self.period_s, self.zeta)

    def __repr__(self) -> str:  # compact and exact enough for logs
        return (f"Shaper(kind={self.kind!r}, period_s={self.period_s!r}, zeta={self.zeta!r}, "
                f"vtol={self.vtol!r}, amplitudes={np.array2string(self.amplitudes, precision=6)}, "
                f"times={np.array2string(self.times, precision=6)})")


def damping_factor(zeta: float) -> float:
    """``K = exp(-zeta pi / sqrt(1 - zeta^2))`` of eq. (2.8).

    Parameters
    ----------
    zeta : float
        Damping ratio ``zeta_IS`` in ``[0, 1)``.
    """
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))


def design_frequency_rad_s(period_s: float, zeta: float = 0.0) -> float:
    """Undamped natural frequency from the damped period, inverse of eq. (2.4) [rad/s]."""
    return 2.0 * math.pi / (period_s * math.sqrt(1.0 - zeta * zeta))


def _check_real(name: str, value, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {v!r}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be {'<' if high_open else '<='} {high}, got {v!r}")
    return v


def make_shaper(kind: str, period_s: float, zeta: float = 0.0, vtol: float = 0.05, *,
                frequency_range_hz: tuple[float, float] | None = None) -> Shaper:
    """Build an input shaper.

    Parameters
    ----------
    kind : str
        ``"zv"``, ``"zvd"``, ``"zvdd"``, ``"zvddd"``, ``"ei"``, ``"2ei"`` or
        ``"3ei"`` or ``"si"`` (case-insensitive).
    period_s : float
        Damped period ``T_d`` of the mode [s], eq. (2.4); e.g. eq. (2.56) or (3.20).
    zeta : float, optional
        Design damping ratio ``zeta_IS`` in ``[0, 1)``. The ZV family uses it
        through ``K`` of eq. (2.8); the EI family is closed-form at 0 and
        solved numerically for ``0 < zeta <= 0.25``.
    vtol : float, optional
        Tolerable residual vibration ``V_tol`` (fraction, default 0.05 as in
        the thesis) of the EI family and of ``si``, in ``(0, 1)``.
    frequency_range_hz : (float, float), keyword only
        Required for ``"si"`` (and only accepted for it): the range of
        undamped natural frequencies [Hz] over which PRV must stay
        ``<= vtol``; ``period_s`` is then ignored (the shaper records the
        period of the range's geometric-mean frequency).

    Returns
    -------
    Shaper

    Raises
    ------
    ValueError
        Unknown ``kind``, non-positive / non-finite ``period_s``, ``zeta``
        outside ``[0, 1)``, ``vtol`` outside ``(0, 1)``, or an EI-family shaper
        with ``zeta > 0.25`` (or a damped design that does not converge).
    """
    if not isinstance(kind, str):
        raise ValueError(f"kind must be a string, one of {ALL_SHAPER_KINDS}, got {kind!r}")
    k = kind.strip().lower()
    if k not in ALL_SHAPER_KINDS:
        raise ValueError(f"kind: unknown input shaper {kind!r}; expected one of {', '.join(ALL_SHAPER_KINDS)}")
    z = _check_real("zeta", zeta, low=0.0, high=1.0, high_open=True)
    v = _check_real("vtol", vtol, low=0.0, high=1.0, low_open=True, high_open=True)
    if k == "si":
        if frequency_range_hz is None:
            raise ValueError("frequency_range_hz: required for an 'si' shaper, e.g. (0.35, 0.65)")
        return specified_insensitivity_shaper(frequency_range_hz, zeta=z, vtol=v)
    if frequency_range_hz is not None:
        raise ValueError(f"frequency_range_hz: only an 'si' shaper takes a frequency range, not {k!r}")
    period = _check_real("period_s", period_s, low=0.0, low_open=True)
    if k in _BINOMIAL_ORDER:
        return _zv_family_shaper(k, period, z, v)
    return _ei_family_shaper(k, period, z, v)


def _zv_family_shaper(k: str, period: float, z: float, v: float) -> Shaper:
    """ZV eq. (2.7), ZVD eq. (2.9); ZVDD/ZVDDD continue the binomial pattern
    ``A_k = C(n, k) K^k / (1 + K)^n`` at ``t_k = k T_d / 2`` (refs [10], [16]; K of eq. (2.8))."""
    n = _BINOMIAL_ORDER[k]
    kk = damping_factor(z)
    amps = np.array([math.comb(n, j) * kk ** j for j in range(n + 1)], dtype=float)
    amps /= amps.sum()          # == (1 + K)^n, exactly normalised in floating point
    times = 0.5 * period * np.arange(n + 1, dtype=float)
    return Shaper(k, period, z, v, amps, times)


def _ei_family_shaper(k: str, period: float, z: float, v: float) -> Shaper:
    """EI eq. (2.10), 2EI eqs. (2.11)-(2.12), 3EI (Singhose et al. 1997) at ``zeta = 0``, impulses
    ``T_d / 2`` apart; for ``0 < zeta <= EI_MAX_ZETA`` the damped design is solved numerically."""
    if z != 0.0:
        if z > EI_MAX_ZETA:
            raise ValueError(f"zeta: damped {k.upper()} shapers are designed for zeta <= {EI_MAX_ZETA}; "
                             f"got zeta = {z!r}. Use a ZV-family shaper for heavier damping.")
        amps, times_norm = _damped_ei_design(k, z, v)
        return Shaper(k, period, z, v, amps, period * times_norm)
    if k == "ei":
        # eq. (2.10)
        amps = np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0, (1.0 + v) / 4.0])
    elif k == "2ei":
        # eqs. (2.11)-(2.12)
        x = (v * v * (math.sqrt(1.0 - v * v) + 1.0)) ** (1.0 / 3.0)
        a1 = (3.0 * x * x + 2.0 * x + 3.0 * v * v) / (16.0 * x)
        amps = np.array([a1, 0.5 - a1, 0.5 - a1, a1])
    else:  # "3ei", Singhose's three-hump EI (Singhose et al. 1997, multi-hump EI shapers)
        a1 = (1.0 + 3.0 * v + 2.0 * math.sqrt(2.0 * (v * v + v))) / 16.0
        a2 = (1.0 - v) / 4.0
        amps = np.array([a1, a2, 1.0 - 2.0 * (a1 + a2), a2, a1])
    times = 0.5 * period * np.arange(amps.size, dtype=float)
    return Shaper(k, period, z, v, amps, times)


def residual_vibration(shaper: Shaper, omega, zeta=0.0) -> np.ndarray:
    """Percentage residual vibration (as a fraction), eq. (2.3).

    ``PRV = e^{-zeta w t_n} sqrt((sum A_i e^{zeta w t_i} cos(w_d t_i))^2
    + (sum A_i e^{zeta w t_i} sin(w_d t_i))^2)``, ``w_d = w sqrt(1 - zeta^2)``.

    Parameters
    ----------
    shaper : Shaper
    omega : array_like
        True undamped natural frequency ``omega`` [rad/s] of the mode.
    zeta : array_like, optional
        True damping ratio ``zeta`` in ``[0, 1)``; broadcast against ``omega``.

    Returns
    -------
    numpy.ndarray
        PRV of shape ``broadcast(omega, zeta)`` (0 = no residual vibration,
        1 = as much as an unshaped impulse).
    """
    w = np.asarray(omega, dtype=float)
    z = np.asarray(zeta, dtype=float)
    if np.any(~np.isfinite(w)):
        raise ValueError("omega must be finite")
    if np.any(~np.isfinite(z)) or np.any(z < 0.0) or np.any(z >= 1.0):
        raise ValueError("zeta must lie in [0, 1)")
    w, z = np.broadcast_arrays(w, z)
    a = shaper.amplitudes
    t = shaper.times
    wd = (w * np.sqrt(1.0 - z * z))[..., None]
    # e^{-zeta w t_n} e^{zeta w t_i} folded into one exponent (no overflow)
    decay = np.exp((z * w)[..., None] * (t - t[-1]))
    c = np.sum(a * decay * np.cos(wd * t), axis=-1)
    s = np.sum(a * decay * np.sin(wd * t), axis=-1)
    return np.sqrt(c * c + s * s)


def prv_vs_frequency_ratio(shaper: Shaper, ratios, zeta: float | None = None) -> np.ndarray:
    """PRV versus ``omega / omega_IS`` (the sensitivity curve of Fig. 2.3).

    Parameters
    ----------
    shaper : Shaper
    ratios : array_like
        Frequency ratios ``omega / omega_IS`` [-].
    zeta : float, optional
        True damping ratio; defaults to the design value ``shaper.zeta``
        (Fig. 2.3 uses ``zeta = zeta_IS = 0``).
    """
    r = np.asarray(ratios, dtype=float)
    z = shaper.zeta if zeta is None else zeta
    return residual_vibration(shaper, r * shaper.design_omega_rad_s, z)


def prv_vs_damping(shaper: Shaper, zetas, ratio: float = 1.0) -> np.ndarray:
    """PRV versus the true damping ratio at ``omega = ratio * omega_IS`` (Fig. 2.4).

    Parameters
    ----------
    shaper : Shaper
    zetas : array_like
        True damping ratios in ``[0, 1)``.
    ratio : float, optional
        ``omega / omega_IS``; Fig. 2.4 uses 1.
    """
    z = np.asarray(zetas, dtype=float)
    return residual_vibration(shaper, ratio * shaper.design_omega_rad_s, z)


def insensitivity_width(shaper: Shaper, vtol: float | None = None, zeta: float | None = None,
                        max_ratio: float = 4.0, step: float = 1e-3) -> float:
    """Width in ``omega / omega_IS`` of the contiguous region around 1 where ``PRV <= vtol``.

    Tangent touches of the tolerance (the humps of the EI family reach exactly
    ``V_tol`` by design) are treated as inside the region: the comparison
    allows a relative slack of 1e-7. Edges are located on a grid of ``step``
    and refined by Brent's method to ~1e-12.

    Parameters
    ----------
    shaper : Shaper
    vtol : float, optional
        Tolerance (fraction); default ``shaper.vtol``.
    zeta : float, optional
        True damping ratio; default ``shaper.zeta``.
    max_ratio : float
        Search limit for the upper edge (the lower edge stops at 0).
    step : float
        Grid step of the coarse search.

    Returns
    -------
    float
        ``r_high - r_low``; 0 when ``PRV(1) > vtol``.
    """
    from scipy.optimize import brentq

    vt = shaper.vtol if vtol is None else _check_real("vtol", vtol, low=0.0, low_open=True)
    z = shaper.zeta if zeta is None else zeta
    slack = vt * (1.0 + 1e-7)

    def f(r: float) -> float:
        return float(prv_vs_frequency_ratio(shaper, r, z)) - vt

    if float(prv_vs_frequency_ratio(shaper, 1.0, z)) > slack:
        return 0.0

    def edge(direction: int) -> float:
        limit = max_ratio if direction > 0 else 0.0
        n = int(round(abs(limit - 1.0) / step))
        grid = 1.0 + direction * step * np.arange(1, n + 1)
        prv = prv_vs_frequency_ratio(shaper, grid, z)
        above = np.nonzero(prv > slack)[0]
        if above.size == 0:
            return float(limit)
        i = int(above[0])
        inside = 1.0 if i == 0 else float(grid[i - 1])
        outside = float(grid[i])
        if f(inside) > 0.0:  # tangent point within the slack: bracket from the grid point itself
            return inside
        return float(brentq(f, inside, outside, xtol=1e-13, rtol=1e-13))

    return edge(+1) - edge(-1)



# --------------------------------------------------------------------------- #
# Damped EI-family shapers, solved numerically
# --------------------------------------------------------------------------- #
# Constraint structure of the undamped closed forms (eqs. (2.10)-(2.12), 3EI), kept for zeta > 0:
# (what happens at the design frequency, number of extra zero-vibration frequencies, number of
# extra humps). EI: PRV = V_tol with zero slope at omega_IS, zeros either side. 2EI: zero at
# omega_IS, zeros beyond two humps of height V_tol. 3EI: a hump of height V_tol at omega_IS, two
# more humps of height V_tol, four zeros.
_EI_STRUCTURE = {"ei": ("hump", 2, 0), "2ei": ("zero", 2, 2), "3ei": ("hump", 4, 2)}


def _vibration_vector(a: np.ndarray, t: np.ndarray, w: float, zeta: float):
    """``S = sum A_i e^{(zeta + i sqrt(1-zeta^2)) w (t_i - t_n)}`` (so ``|S|`` is eq. (2.3)) and dS/dw."""
    s = complex(zeta, math.sqrt(1.0 - zeta * zeta))
    e = np.exp(s * w * (t - t[-1]))
    return np.sum(a * e), np.sum(a * s * (t - t[-1]) * e)


def _undamped_features(kind: str, vtol: float) -> tuple[Shaper, np.ndarray, np.ndarray]:
    """Frequency ratios of the zeros and humps (other than omega_IS) of an undamped EI-family shaper."""
    sh = make_shaper(kind, 1.0, 0.0, vtol)
    r = np.linspace(0.2, 1.8, 16001)
    p = prv_vs_frequency_ratio(sh, r)
    i = np.arange(1, r.size - 1)
    away = np.abs(r[i] - 1.0) > 1e-3
    mins = i[(p[i] < p[i - 1]) & (p[i] <= p[i + 1]) & (p[i] < 0.2 * vtol) & away]
    maxs = i[(p[i] > p[i - 1]) & (p[i] >= p[i + 1]) & (np.abs(p[i] - vtol) < 0.05 * vtol) & away]
    return sh, r[mins], r[maxs]


_DAMPED_EI_CACHE: dict[tuple[str, float, float], tuple[np.ndarray, np.ndarray]] = {}


def _damped_ei_design(kind: str, zeta: float, vtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes and times (in units of T_d) of a damped EI-family shaper.

    The undamped shaper's defining conditions on eq. (2.3) are imposed with the
    damped mode (true damping = ``zeta``, frequency swept): ``sum A_i = 1``;
    at ``omega_IS`` PRV = 0 (2EI) or PRV = V_tol with dPRV/domega = 0 (EI, 3EI);
    PRV = 0 at 2 (EI, 2EI) or 4 (3EI) further frequencies; humps of height
    V_tol with zero slope at 0 (EI) or 2 (2EI, 3EI) further frequencies. The
    square system (amplitudes, times t_2..t_n and the unknown frequencies) is
    solved by Newton iterations (scipy ``fsolve``) with continuation in zeta
    from the closed form at zeta = 0; the result is checked (residual,
    positive amplitudes, increasing times) or a ``ValueError`` is raised.
    """
    key = (kind, zeta, vtol)
    if key in _DAMPED_EI_CACHE:
        return _DAMPED_EI_CACHE[key]
    from scipy.optimize import fsolve

    centre, n_zero, n_hump = _EI_STRUCTURE[kind]
    sh, zero_r, hump_r = _undamped_features(kind, vtol)
    if zero_r.size != n_zero or hump_r.size != n_hump:  # pragma: no cover - structure of the closed forms
        raise ValueError(f"vtol: cannot identify the {kind.upper()} zero/hump structure for vtol = {vtol!r}")
    n = sh.n_impulses
    two_pi = 2.0 * math.pi
    x = np.concatenate([sh.amplitudes[:-1], sh.times[1:], two_pi * zero_r, two_pi * hump_r])

    def unpack(x):
        a = np.append(x[:n - 1], 1.0 - np.sum(x[:n - 1]))
        t = np.concatenate([[0.0], x[n - 1:2 * n - 2]])
        return a, t, x[2 * n - 2:2 * n - 2 + n_zero], x[2 * n - 2 + n_zero:]

    def equations(x, z):
        a, t, wz, wh = unpack(x)
        w_is = two_pi / math.sqrt(1.0 - z * z)     # T_d = 1
        out = []
        s, ds = _vibration_vector(a, t, w_is, z)
        out += [s.real, s.imag] if centre == "zero" else [abs(s) ** 2 - vtol ** 2, (s.conjugate() * ds).real]
        for w in wz:
            s, _ = _vibration_vector(a, t, w, z)
            out += [s.real, s.imag]
        for w in wh:
            s, ds = _vibration_vector(a, t, w, z)
            out += [abs(s) ** 2 - vtol ** 2, (s.conjugate() * ds).real]
        return np.array(out)

    steps = np.linspace(0.0, zeta, max(2, int(math.ceil(zeta / 0.02)) + 1))[1:]
    for z in steps:
        x, _info, ier, msg = fsolve(equations, x, args=(float(z),), full_output=True, xtol=1e-13)
        a, t, _, _ = unpack(x)
        if (ier != 1 or np.max(np.abs(equations(x, float(z)))) > 1e-10
                or np.any(a <= 0.0) or np.any(np.diff(t) <= 0.0)):
            raise ValueError(f"zeta: no damped {kind.upper()} design found at zeta = {z:.4g} "
                             f"(vtol = {vtol!r}): {msg.strip()}")
    a, t, _, _ = unpack(x)
    a = a / a.sum()
    _DAMPED_EI_CACHE[key] = (a, t)
    return a, t


# --------------------------------------------------------------------------- #
# Specified-insensitivity (SI) shapers, found numerically
# --------------------------------------------------------------------------- #
#: Impulse-time grid of an SI design (times k T / (n - 1), k = 0..n-1) and the
#: sampling of the frequency range and of the phase in the linear program.
_SI_TIME_POINTS = 41
_SI_FREQ_POINTS = 48
_SI_PHASES = 16
_SI_CACHE: dict[tuple[float, float, float, float], Shaper] = {}


def length_range_to_frequency_range_hz(length_range_m: tuple[float, float],
                                       g: float = 9.80) -> tuple[float, float]:
    """Frequency range [Hz] of point-mass pendulums over a length range, eq. (2.56).

    ``f = sqrt(g / l) / (2 pi)``: the longest cable gives the lowest frequency.
    """
    lo, hi = (_check_real("length_range_m", x, low=0.0, low_open=True) for x in length_range_m)
    if hi < lo:
        raise ValueError("length_range_m: expected [shortest, longest]")
    g = _check_real("g", g, low=0.0, low_open=True)
    return (math.sqrt(g / hi) / (2.0 * math.pi), math.sqrt(g / lo) / (2.0 * math.pi))


def _si_min_max_prv(duration_s: float, w: np.ndarray, zeta: float) -> tuple[float, np.ndarray]:
    """Smallest achievable max PRV over ``w`` with positive impulses on ``[0, duration_s]``.

    The PRV of eq. (2.3) is ``|S(w)|`` with ``S = sum A_i exp((zeta + j sqrt(1-zeta^2)) w (t_i - t_n))``;
    ``|S| <= s`` is imposed as ``Re(S e^{-j phi_m}) <= s cos(pi / M)`` for M phases
    ``phi_m`` (an inner polygon: the result is a true bound on ``|S|``). A linear
    program (HiGHS) minimises ``s`` over amplitudes ``A_i >= 0``, ``sum A_i = 1``.
    """
    from scipy.optimize import linprog

    n = _SI_TIME_POINTS
    t = np.linspace(0.0, duration_s, n)
    s = complex(zeta, math.sqrt(1.0 - zeta * zeta))
    e = np.exp(s * w[:, None] * (t[None, :] - t[-1]))            # (F, n)
    phases = 2.0 * math.pi * np.arange(_SI_PHASES) / _SI_PHASES
    rot = np.exp(-1j * phases)                                    # (M,)
    rows = (e[None, :, :] * rot[:, None, None]).real.reshape(-1, n)
    shrink = math.cos(math.pi / _SI_PHASES)
    a_ub = np.hstack([rows, -shrink * np.ones((rows.shape[0], 1))])
    b_ub = np.zeros(rows.shape[0])
    a_eq = np.hstack([np.ones((1, n)), np.zeros((1, 1))])
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0],
                  bounds=[(0.0, None)] * n + [(0.0, None)], method="highs")
    if res.status != 0:  # pragma: no cover - the program is always feasible (s = 1 works)
        raise ValueError(f"SI design: linear program failed: {res.message}")
    return float(res.x[-1]), np.asarray(res.x[:n])


def specified_insensitivity_shaper(frequency_range_hz: tuple[float, float], zeta: float = 0.0,
                                   vtol: float = 0.05) -> Shaper:
    """The shortest positive shaper with PRV ``<= vtol`` over a frequency range (beyond the thesis).

    Singhose's specified-insensitivity idea (thesis sec. 2.2.4, ref. [16]) solved as
    a sequence of linear programs: for a duration ``T`` the impulses lie on a fixed
    grid ``t_k = k T / 40`` and the amplitudes minimise the worst PRV (eq. (2.3))
    over the range (:func:`_si_min_max_prv`); ``T`` is bisected to the shortest
    duration whose optimum meets ``vtol``. Impulses below 1e-6 are dropped, the
    amplitudes renormalised, and the result verified on a 2001-point grid of the
    range (a ``ValueError`` if PRV exceeds ``vtol`` anywhere by more than 0.1 %).

    Parameters
    ----------
    frequency_range_hz : (float, float)
        ``(f_lo, f_hi)``, undamped natural frequencies [Hz], ``0 < f_lo < f_hi``.
    zeta : float
        Design damping ratio of the mode, ``[0, 0.25]``.
    vtol : float
        Tolerable residual vibration (fraction), ``(0, 1)``.

    Returns
    -------
    Shaper
        ``kind = "si"``, ``period_s`` = damped period at the geometric-mean frequency.
    """
    try:
        lo_hz, hi_hz = (float(x) for x in frequency_range_hz)
    except (TypeError, ValueError):
        raise ValueError(f"frequency_range_hz: expected [low, high] in Hz, got {frequency_range_hz!r}") from None
    lo_hz = _check_real("frequency_range_hz[0]", lo_hz, low=0.0, low_open=True)
    hi_hz = _check_real("frequency_range_hz[1]", hi_hz, low=0.0, low_open=True)
    if not hi_hz > lo_hz:
        raise ValueError(f"frequency_range_hz: expected low < high, got [{lo_hz!r}, {hi_hz!r}]")
    if hi_hz / lo_hz > 10.0:
        raise ValueError("frequency_range_hz: high / low must be <= 10 (a wider range needs a multi-mode design)")
    z = _check_real("zeta", zeta, low=0.0, high=EI_MAX_ZETA)
    v = _check_real("vtol", vtol, low=0.0, high=1.0, low_open=True, high_open=True)
    key = (lo_hz, hi_hz, z, v)
    if key in _SI_CACHE:
        return _SI_CACHE[key]

    w = 2.0 * math.pi * np.linspace(lo_hz, hi_hz, _SI_FREQ_POINTS)
    t_lo_period = 1.0 / hi_hz
    lo_t, hi_t = 0.25 * t_lo_period, 0.5 / lo_hz
    while _si_min_max_prv(hi_t, w, z)[0] > v:      # grow until feasible
        lo_t, hi_t = hi_t, 1.5 * hi_t
        if hi_t > 40.0 / lo_hz:  # pragma: no cover - PRV <= vtol is reachable for any vtol > 0
            raise ValueError("SI design: no shaper found")
    for _ in range(30):                            # bisect to 1e-4 of the duration
        mid = 0.5 * (lo_t + hi_t)
        if _si_min_max_prv(mid, w, z)[0] <= v:
            hi_t = mid
        else:
            lo_t = mid
        if hi_t - lo_t < 1e-4 * hi_t:
            break
    _, amps = _si_min_max_prv(hi_t, w, z)
    times = np.linspace(0.0, hi_t, _SI_TIME_POINTS)
    keep = amps > 1e-6
    amps, times = amps[keep] / amps[keep].sum(), times[keep]
    times = times - times[0]
    f_mid = math.sqrt(lo_hz * hi_hz)
    period = 1.0 / (f_mid * math.sqrt(1.0 - z * z))
    shaper = Shaper("si", period, z, v, amps, times)
    dense = 2.0 * math.pi * np.linspace(lo_hz, hi_hz, 2001)
    worst = float(np.max(residual_vibration(shaper, dense, z)))
    if worst > v * 1.001:  # pragma: no cover - guarded by the inner polygon of the LP
        raise ValueError(f"SI design: PRV {worst:.4g} exceeds vtol {v:.4g} between the design frequencies")
    _SI_CACHE[key] = shaper
    return shaper
