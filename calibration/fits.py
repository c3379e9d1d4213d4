"""Propeller and ESC fits of thesis sec. 5.4 (pure math, no I/O).

* Propeller (sec. 5.4.1): Savitzky-Golay smoothing of order 1 (frames 21 for
  RPM and thrust, 101 for torque, RPM smoothed twice), then zero-intercept
  least squares of thrust and torque against RPM^2: ``F_z = k_t RPM^2``
  (eq. (5.11)) and ``M_z = +-k_q RPM^2`` (eq. (5.12)).
* ESC (sec. 5.4.2): quadratic ``PWM = a RPM^2 + b RPM + c`` (eq. (5.13)),
  ``Omega_min`` from the lowest-throttle reading, ``Omega_max`` from the maximum
  PWM by inverting eq. (5.13), and PX4's ``THR_MDL_FAC``.

Sign note on eq. (5.13): the thesis prints ``a = +1.661e-6``, but only
``a = -1.661e-6`` reproduces its own statement that PWM 2000 gives 7800 RPM
(``+1.661e-6`` gives 6643 RPM); the vehicle file carries the corrected sign.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from companion.control.allocation import pwm_from_rpm, rpm_from_pwm  # eq. (5.13), one implementation

#: RPM -> rad/s
RAD_S_PER_RPM = 2.0 * math.pi / 60.0


# ---------------------------------------------------------------------------
# smoothing and regression
# ---------------------------------------------------------------------------
def savgol(x: np.ndarray, frame: int, passes: int = 1, order: int = 1) -> np.ndarray:
    """Savitzky-Golay filter, ``passes`` times (thesis sec. 5.4.1: order 1).

    SciPy's default ``mode="interp"`` fits a polynomial to the first and last
    frame, which is what MATLAB's ``sgolayfilt`` does at the edges.

    Parameters
    ----------
    x : array
        Samples (any unit).
    frame : int
        Odd frame length in samples, ``> order``; 1 disables smoothing.
    passes : int
        Number of times the filter is applied (the thesis smooths RPM twice).

    Raises
    ------
    ValueError
        Even or too short frame, or fewer samples than the frame.
    """
    from scipy.signal import savgol_filter

    x = np.asarray(x, dtype=float)
    if frame == 1 or passes == 0:
        return x.copy()
    if frame % 2 == 0 or frame <= order:
        raise ValueError(f"Savitzky-Golay frame must be odd and > order {order}, got {frame}")
    if x.size < frame:
        raise ValueError(f"{x.size} samples, fewer than the Savitzky-Golay frame of {frame}")
    for _ in range(passes):
        x = savgol_filter(x, frame, order)
    return x


@dataclass(frozen=True)
class LineFit:
    """Zero-intercept least-squares fit ``y = slope x``.

    ``r2`` is the usual centred coefficient of determination
    ``1 - SS_res / sum (y - mean y)^2`` (not the inflated uncentred one).
    ``slope_se`` assumes independent residuals; smoothed samples are correlated,
    so it is a lower bound on the real uncertainty.
    """

    slope: float
    slope_se: float
    r2: float
    rms_residual: float
    n: int


_CHUNK = 1 << 16


def fit_through_origin(x: np.ndarray, y: np.ndarray) -> LineFit:
    """Least squares ``y = k x`` with no intercept: ``k = sum(x y) / sum(x^2)``.

    Raises
    ------
    ValueError
        ``x`` all zero or fewer than two samples.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    sxx = float(np.dot(x, x))
    if x.size < 2 or sxx == 0.0:
        raise ValueError("zero-intercept fit needs at least two samples with x != 0")
    k = float(np.dot(x, y)) / sxx
    ym = float(y.mean())
    ss_res = ss_tot = 0.0
    for a in range(0, x.size, _CHUNK):   # in chunks: no temporaries the size of a large stand file
        res = y[a:a + _CHUNK] - k * x[a:a + _CHUNK]
        dev = y[a:a + _CHUNK] - ym
        ss_res += float(np.dot(res, res))
        ss_tot += float(np.dot(dev, dev))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    se = math.sqrt(ss_res / (x.size - 1) / sxx)
    return LineFit(k, se, r2, math.sqrt(ss_res / x.size), int(x.size))


#: Default lowest R^2 a fit must reach before its constants are written (``--min-r2``).
#: Stand data that follow eqs. (5.11)-(5.13) give R^2 > 0.99 (thesis sec. 5.4); below 0.95
#: the columns, units or the test itself are wrong.
DEFAULT_MIN_R2 = 0.95
#: Default fewest distinct operating points (``--min-operating-points``): a line through the
#: origin needs several RPM levels to be told from noise; a quadratic (eq. 5.13) needs more
#: than its three coefficients.
DEFAULT_MIN_POINTS_PROPELLER = 3
DEFAULT_MIN_POINTS_ESC = 4
#: Width of an operating-point bin as a fraction of the largest RPM.
OPERATING_POINT_BIN_FRACTION = 0.10


def operating_points(rpm: np.ndarray, bin_fraction: float = OPERATING_POINT_BIN_FRACTION,
                     min_share: float = 0.01) -> int:
    """Number of distinct RPM operating points in a series.

    RPM readings are binned in bins of ``bin_fraction`` times the largest reading;
    a bin counts when it holds at least ``min_share`` of the samples (and at least
    one). A constant speed with realistic noise (60 RPM at 5000 RPM) occupies at
    most two bins; a step test over the range occupies about ten.
    """
    r = np.abs(np.asarray(rpm, dtype=float))
    r = r[np.isfinite(r)]
    if r.size == 0 or float(r.max()) <= 0.0:
        return 0
    key = np.floor(r / (bin_fraction * float(r.max()))).astype(np.int64)
    _, counts = np.unique(key, return_counts=True)
    return int(np.count_nonzero(counts >= max(1.0, min_share * r.size)))


# ---------------------------------------------------------------------------
# propeller, sec. 5.4.1
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SmoothingFrames:
    """Savitzky-Golay frames of sec. 5.4.1 (order 1): 21 RPM/thrust, 101 torque, RPM twice."""

    rpm: int = 21
    thrust: int = 21
    torque: int = 101
    rpm_passes: int = 2
    order: int = 1

    @property
    def longest(self) -> int:
        return max(self.rpm, self.thrust, self.torque)


@dataclass(frozen=True)
class PropellerFit:
    """Result of the propeller fit, eqs. (5.11)-(5.12).

    Attributes
    ----------
    k_t_N_per_rpm2, k_q_Nm_per_rpm2 : float
        Thrust and torque constants [N/RPM^2], [N m/RPM^2]; ``k_q`` is the magnitude.
    torque_sign : int
        Sign of the torque in the file (+1 or -1; eq. (5.12)'s +- follows spin direction).
    thrust, torque : LineFit
        Fits of smoothed thrust / signed torque against smoothed RPM^2.
    thrust_unfiltered, torque_unfiltered : LineFit
        The same fits on the raw samples: a check on the filter. Smoothing a signal
        that changes a lot within one frame biases the fit (the mean of RPM^2 over a
        frame exceeds the square of the mean RPM), so a large difference means the
        frames are too long for the test's steps.
    """

    k_t_N_per_rpm2: float
    k_q_Nm_per_rpm2: float
    torque_sign: int
    thrust: LineFit
    torque: LineFit
    thrust_unfiltered: LineFit
    torque_unfiltered: LineFit
    frames: SmoothingFrames
    rpm_s: np.ndarray = field(repr=False)
    thrust_s_N: np.ndarray = field(repr=False)
    torque_s_Nm: np.ndarray = field(repr=False)

    @property
    def k_t_N_per_rad_s2(self) -> float:
        """``k_t`` in N/(rad/s)^2 (Gazebo ``motorConstant``)."""
        return self.k_t_N_per_rpm2 / RAD_S_PER_RPM ** 2

    @property
    def k_q_Nm_per_rad_s2(self) -> float:
        """``k_q`` in N m/(rad/s)^2."""
        return self.k_q_Nm_per_rpm2 / RAD_S_PER_RPM ** 2

    @property
    def filter_bias(self) -> tuple[float, float]:
        """Relative difference ``filtered / unfiltered - 1`` of the (k_t, k_q) slopes."""
        return (self.thrust.slope / self.thrust_unfiltered.slope - 1.0,
                self.torque.slope / self.torque_unfiltered.slope - 1.0)

    @property
    def moment_constant_m(self) -> float:
        """``k_q / k_t`` [m] (Gazebo ``momentConstant``), unit-independent ratio."""
        return self.k_q_Nm_per_rpm2 / self.k_t_N_per_rpm2


def fit_propeller(rpm: np.ndarray, thrust_N: np.ndarray, torque_Nm: np.ndarray,
                  frames: SmoothingFrames = SmoothingFrames()) -> PropellerFit:
    """Sec. 5.4.1: smooth, then fit ``F = k_t RPM^2`` (5.11) and ``M = +-k_q RPM^2`` (5.12).

    The filtered thrust and torque are regressed on the square of the filtered RPM,
    as the thesis does. The torque is fitted with its sign; ``k_q`` is the magnitude
    of the slope and ``torque_sign`` its sign.

    Parameters
    ----------
    rpm : array
        Rotor speed samples [RPM], in time order.
    thrust_N, torque_Nm : array
        Thrust [N] and reaction torque [N m], same length.

    Raises
    ------
    ValueError
        Lengths differ, too few samples for a frame, RPM all zero, or a negative ``k_t``.
    """
    rpm = np.asarray(rpm, dtype=float)
    thrust_N = np.asarray(thrust_N, dtype=float)
    torque_Nm = np.asarray(torque_Nm, dtype=float)
    if not (rpm.shape == thrust_N.shape == torque_Nm.shape) or rpm.ndim != 1:
        raise ValueError("rpm, thrust_N and torque_Nm must be 1-D arrays of one length")
    x_raw = rpm ** 2
    ft_raw, fq_raw = fit_through_origin(x_raw, thrust_N), fit_through_origin(x_raw, torque_Nm)
    del x_raw                      # large files: one data-sized temporary at a time
    r = savgol(rpm, frames.rpm, frames.rpm_passes, frames.order)
    f = savgol(thrust_N, frames.thrust, 1, frames.order)
    q = savgol(torque_Nm, frames.torque, 1, frames.order)
    x = r ** 2
    ft = fit_through_origin(x, f)
    fq = fit_through_origin(x, q)
    del x
    if ft.slope <= 0:
        raise ValueError(f"thrust does not grow with RPM^2 (k_t = {ft.slope:.4g}); check the thrust sign/column")
    sign = 1 if fq.slope >= 0 else -1
    return PropellerFit(ft.slope, abs(fq.slope), sign, ft, fq, ft_raw, fq_raw, frames, r, f, q)



# ---------------------------------------------------------------------------
# ESC, sec. 5.4.2
# ---------------------------------------------------------------------------
def pwm_from_thrust(thrust_N, k_t_N_per_rpm2: float, coefficients: Sequence[float]):
    """Desired motor thrust -> PWM: RPM from eq. (5.11), then PWM from eq. (5.13) (sec. 5.4.2)."""
    thrust = np.asarray(thrust_N, dtype=float)
    if np.any(thrust < 0):
        raise ValueError("thrust_N must be >= 0")
    return pwm_from_rpm(np.sqrt(thrust / k_t_N_per_rpm2), coefficients)


def thr_mdl_fac(pwm_us: np.ndarray, thrust_norm: np.ndarray, pwm_min_us: float,
                pwm_max_us: float) -> tuple[float, float, float]:
    """Least-squares PX4 ``THR_MDL_FAC`` for a normalised static-thrust curve.

    PX4 models normalised thrust as ``T = (1 - f) u + f u^2`` with
    ``u = (PWM - PWM_MIN) / (PWM_MAX - PWM_MIN)`` in [0, 1] (parameter
    ``THR_MDL_FAC``; mixer ``FunctionMotors``). Since ``T - u = f (u^2 - u)``
    the fit is linear: ``f = sum((u^2-u)(T-u)) / sum((u^2-u)^2)``.

    Parameters
    ----------
    pwm_us : array
        Commands [µs]; samples outside [pwm_min_us, pwm_max_us] are ignored.
    thrust_norm : array
        Thrust divided by the thrust at ``pwm_max_us``.

    Returns
    -------
    (fac, fac_unclipped, rms)
        ``fac`` clipped to PX4's range [0, 1], the raw fit, and the rms error of the
        clipped model in normalised thrust.
    """
    pwm = np.asarray(pwm_us, dtype=float)
    y = np.asarray(thrust_norm, dtype=float)
    if pwm_max_us <= pwm_min_us:
        raise ValueError("pwm_max_us must exceed pwm_min_us")
    u = (pwm - pwm_min_us) / (pwm_max_us - pwm_min_us)
    keep = (u >= 0) & (u <= 1) & np.isfinite(y)
    u, y = u[keep], y[keep]
    g = u * u - u
    den = float(np.dot(g, g))
    if den == 0.0:
        raise ValueError("THR_MDL_FAC needs samples strictly inside (PWM_MIN, PWM_MAX)")
    f_raw = float(np.dot(g, y - u)) / den
    f = min(max(f_raw, 0.0), 1.0)
    rms = float(np.sqrt(np.mean(((1 - f) * u + f * u * u - y) ** 2)))
    return f, f_raw, rms


@dataclass(frozen=True)
class EscFit:
    """Result of the ESC fit, eq. (5.13).

    Attributes
    ----------
    pwm_coefficients : (a, b, c)
        ``PWM = a RPM^2 + b RPM + c`` [µs/RPM^2, µs/RPM, µs].
    r2 : float
        Coefficient of determination of the PWM fit.
    rpm_min : float
        ``Omega_min``: lowest RPM read at the lowest throttle that spun the motor [RPM].
    rpm_min_pwm_us : float
        That throttle [µs].
    rpm_max : float
        ``Omega_max``: eq. (5.13) inverted at ``pwm_max_us`` [RPM].
    thr_mdl_fac : float
        PX4 ``THR_MDL_FAC`` best fitting ``(RPM / Omega_max)^2`` against the normalised command.
    """

    pwm_coefficients: tuple[float, float, float]
    r2: float
    rms_residual_us: float
    rpm_min: float
    rpm_min_pwm_us: float
    rpm_max: float
    pwm_min_us: float
    pwm_max_us: float
    thr_mdl_fac: float
    thr_mdl_fac_unclipped: float
    thr_mdl_fac_rms: float
    fit_rpm: np.ndarray = field(repr=False)
    fit_pwm_us: np.ndarray = field(repr=False)
    warnings: tuple[str, ...] = ()


def fit_esc(pwm_us: np.ndarray, rpm: np.ndarray, *, rpm_min_readings: np.ndarray | None = None,
            pwm_min_us: float = 1000.0, pwm_max_us: float = 2000.0) -> EscFit:
    """Sec. 5.4.2: quadratic ``PWM(RPM)`` (eq. (5.13)), ``Omega_min``, ``Omega_max``, ``THR_MDL_FAC``.

    Parameters
    ----------
    pwm_us : array
        Command of each operating point [µs].
    rpm : array
        Mean steady rotor speed at each point [RPM]; points with RPM 0 (motor not
        turning) are left out of the quadratic but kept, as zero thrust, in the
        ``THR_MDL_FAC`` fit.
    rpm_min_readings : array or None
        Per-point lowest single reading (e.g. slowest motor of a strobe row); the
        thesis's ``Omega_min`` is the lowest reading at the lowest throttle that
        spun the motors. Defaults to ``rpm``.
    pwm_min_us, pwm_max_us : float
        Command range; ``Omega_max = RPM(pwm_max_us)``.

    Raises
    ------
    ValueError
        Fewer than three spinning points, or a fit that does not rise with RPM.
    """
    pwm = np.asarray(pwm_us, dtype=float)
    rpm = np.asarray(rpm, dtype=float)
    low = rpm if rpm_min_readings is None else np.asarray(rpm_min_readings, dtype=float)
    spin = rpm > 0
    if np.count_nonzero(spin) < 3 or np.unique(pwm[spin]).size < 3:
        raise ValueError("the ESC fit needs at least three distinct PWM values at which the motor turns")
    x, y = rpm[spin], pwm[spin]
    a, b, c = (float(v) for v in np.polyfit(x, y, 2))
    res = y - pwm_from_rpm(x, (a, b, c))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.dot(res, res)) / ss_tot if ss_tot > 0 else float("nan")
    warnings = []
    slope_lo, slope_hi = 2 * a * x.min() + b, 2 * a * x.max() + b
    if slope_lo <= 0 or slope_hi <= 0:
        raise ValueError(f"fitted PWM(RPM) is not increasing over the measured range "
                         f"(slope {slope_lo:.3g} to {slope_hi:.3g} us/RPM)")
    coeffs = (a, b, c)
    p_lo = pwm[spin].min()
    at_lo = spin & (pwm == p_lo)
    rpm_min = float(np.nanmin(np.where(at_lo, low, np.nan)))
    rpm_max = rpm_from_pwm(pwm_max_us, coeffs)
    if not np.isfinite(rpm_max):
        raise ValueError(f"PWM {pwm_max_us:g} us lies beyond the vertex of the fitted quadratic; "
                         "Omega_max cannot be found by inverting eq. (5.13)")
    if pwm_max_us > y.max() + 0.02 * (y.max() - y.min()):
        warnings.append(f"Omega_max = {rpm_max:.0f} RPM is extrapolated: the highest PWM measured is "
                        f"{y.max():.0f} us, below --pwm-max {pwm_max_us:.0f} us")
    thrust_norm = (np.where(spin, rpm, 0.0) / rpm_max) ** 2
    fac, fac_raw, fac_rms = thr_mdl_fac(pwm, thrust_norm, pwm_min_us, pwm_max_us)
    if fac_raw < 0 or fac_raw > 1:
        warnings.append(f"unclipped THR_MDL_FAC fit {fac_raw:.3f} lies outside PX4's [0, 1]; clipped to {fac:g}")
    return EscFit(coeffs, r2, math.sqrt(float(np.mean(res ** 2))), rpm_min, float(p_lo), float(rpm_max),
                  float(pwm_min_us), float(pwm_max_us), fac, fac_raw, fac_rms, x, y, tuple(warnings))


def steady_levels(pwm_us: np.ndarray, rpm: np.ndarray, *, settle_fraction: float = 0.5,
                  min_samples: int = 3) -> dict[str, np.ndarray]:
    """Reduce a stepped PWM time series to one steady operating point per step.

    Consecutive samples with the same PWM form a step; the first
    ``settle_fraction`` of each step (rotor spin-up) is dropped and the rest
    averaged. A level visited several times (sweep up and down) gives one point
    per visit.

    Returns
    -------
    dict
        ``pwm_us``, ``rpm_mean``, ``rpm_std``, ``n`` (samples averaged), ``start`` (index of step start).
    """
    pwm = np.asarray(pwm_us, dtype=float)
    rpm = np.asarray(rpm, dtype=float)
    edges = np.flatnonzero(np.diff(pwm) != 0) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [pwm.size]])
    out = {"pwm_us": [], "rpm_mean": [], "rpm_std": [], "n": [], "start": []}
    for s, e in zip(starts, ends):
        k0 = s + int(math.floor((e - s) * settle_fraction))
        seg = rpm[k0:e]
        if seg.size < min_samples:
            continue
        out["pwm_us"].append(pwm[s])
        out["rpm_mean"].append(float(seg.mean()))
        out["rpm_std"].append(float(seg.std(ddof=1)) if seg.size > 1 else 0.0)
        out["n"].append(int(seg.size))
        out["start"].append(int(s))
    return {k: np.asarray(v) for k, v in out.items()}


def bin_by_pwm(pwm_us: np.ndarray, rpm: np.ndarray, width_us: float = 10.0,
               min_samples: int = 1, transient_factor: float = 2.0) -> dict[str, np.ndarray]:
    """Reduce a continuous PWM sweep to operating points: mean RPM per PWM bin.

    Averaging the up and down legs of a sweep cancels the rotor's lag to first
    order. Bins holding any zero-RPM sample (the motor stopping or starting) are
    dropped from the points that have RPM > 0 and reported with RPM 0. Bins whose
    RPM scatter exceeds ``transient_factor`` times the median scatter of the turning
    bins hold a spin-up or spin-down transient and are dropped (count in ``n_dropped``).

    Returns
    -------
    dict
        ``pwm_us`` (bin mean), ``rpm_mean``, ``rpm_std``, ``n``, ``n_dropped``.
    """
    pwm = np.asarray(pwm_us, dtype=float)
    rpm = np.asarray(rpm, dtype=float)
    if width_us <= 0:
        raise ValueError("width_us must be > 0")
    key = np.floor(pwm / width_us).astype(np.int64)
    out = {"pwm_us": [], "rpm_mean": [], "rpm_std": [], "n": []}
    for k in np.unique(key):
        sel = key == k
        if np.count_nonzero(sel) < min_samples:
            continue
        r = rpm[sel]
        out["pwm_us"].append(float(pwm[sel].mean()))
        out["rpm_mean"].append(float(r.mean()) if np.all(r > 0) else 0.0)
        out["rpm_std"].append(float(r.std(ddof=1)) if r.size > 1 else float("nan"))
        out["n"].append(int(r.size))
    res = {k: np.asarray(v) for k, v in out.items()}
    turning = (res["rpm_mean"] > 0) & np.isfinite(res["rpm_std"])
    if np.count_nonzero(turning) >= 3:
        limit = transient_factor * float(np.median(res["rpm_std"][turning]))
        keep = ~turning | (res["rpm_std"] <= limit)   # single-sample bins (std NaN) are kept
        res = {k: v[keep] for k, v in res.items()}
        res["n_dropped"] = int(np.count_nonzero(~keep))
    else:
        res["n_dropped"] = 0
    return res


def is_stepped(pwm_us: np.ndarray, min_run: int = 5) -> bool:
    """True when the PWM series holds each value for ``min_run`` or more samples on average."""
    pwm = np.asarray(pwm_us, dtype=float)
    changes = np.count_nonzero(np.diff(pwm) != 0)
    return pwm.size / (changes + 1) >= min_run
