"""Gantry-crane validation model of thesis sec. 2.3.3, eqs. (2.53)-(2.54).

The upper gantry tracks a prescribed trajectory perfectly (position, velocity,
acceleration from ``companion.trajectory``) and a point-mass payload hangs from
it on an inelastic cable of constant length ``l``. This is the thesis's stand-in
for "a quadrotor that tracks its reference perfectly" and is used to check how
much residual swing an (input-shaped) trajectory leaves behind.

Equations (2.53)-(2.54), from the thesis's ref. [19], are written in terms of
the payload's horizontal position ``(x, y)`` and the gantry's ``(xi, zeta,
eta)``, with ``omega = sqrt(g / l)`` (eq. (2.55)) and ``eta`` measured **up**.
They are the third-order expansion, in the horizontal offset
``d = (x - xi, y - zeta)``, of the exact constrained pendulum (see
:func:`payload_acceleration`). Both contain the payload accelerations on the
right-hand side (through ``(x - xi)(xddot - xiddot) + ...``), so they are
implicit; collecting the ``xddot``, ``yddot`` terms gives the 2x2 linear system

    (I + d d^T / l^2) [xddot, yddot]^T = b(d, ddot, gantry acceleration),

whose matrix has determinant ``1 + |d|^2 / l^2 > 0`` and is always solvable.

Frames: the driving trajectory is NED (``companion/frames.py``), so the
thesis's upward ``eta`` acceleration is ``-zddot_NED`` of the gantry. The
payload's vertical position follows from the cable constraint:
``z_payload = z_gantry + sqrt(l^2 - |d|^2)`` (NED, payload below the gantry).
The swing angle is ``asin(|d| / l)`` (degrees in the results).

An ``"exact"`` model (the unexpanded constrained pendulum) is provided for
comparison and for the tests; the thesis's figures use ``"thesis"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

#: Gravitational acceleration the thesis's chapter-2 numbers imply [m/s^2]:
#: l = 0.5 m gives omega = 4.427 rad/s and T_d = 1.4192 s only with g = 9.80.
THESIS_GRAVITY_M_S2 = 9.80
#: Cable length of the thesis's gantry examples [m] (sec. 2.3.3).
THESIS_CABLE_LENGTH_M = 0.5

MODELS = ("thesis", "exact")


@dataclass(frozen=True)
class GantryResult:
    """Time history of a gantry simulation (NED, SI).

    Attributes
    ----------
    t_s : (n,) sample times [s].
    gantry_position_m, gantry_velocity_m_s, gantry_acceleration_m_s2 : (n, 3)
        the prescribed gantry motion at ``t_s``.
    payload_position_m, payload_velocity_m_s : (n, 3)
        payload state; ``z`` from the cable constraint.
    offset_m, offset_rate_m_s : (n, 2) horizontal payload-minus-gantry
        offset ``d`` [m] and its rate [m/s] (the integrated state).
    swing_angle_deg : (n,) ``asin(|d| / l)``, angle of the cable from vertical [deg].
    cable_length_m, g_m_s2 : model parameters used.
    model : ``"thesis"`` (eqs. (2.53)-(2.54)) or ``"exact"``.
    n_rhs_evaluations : right-hand-side evaluations the integrator used.
    """

    t_s: np.ndarray
    gantry_position_m: np.ndarray
    gantry_velocity_m_s: np.ndarray
    gantry_acceleration_m_s2: np.ndarray
    payload_position_m: np.ndarray
    payload_velocity_m_s: np.ndarray
    swing_angle_deg: np.ndarray
    offset_m: np.ndarray
    offset_rate_m_s: np.ndarray
    cable_length_m: float
    g_m_s2: float
    model: str
    n_rhs_evaluations: int

    def max_swing_deg(self, t_from_s: float = -math.inf, t_to_s: float = math.inf) -> float:
        """Largest swing angle [deg] over samples with ``t_from_s <= t <= t_to_s``."""
        m = (self.t_s >= t_from_s) & (self.t_s <= t_to_s)
        if not np.any(m):
            raise ValueError(f"t_from_s/t_to_s: no samples in [{t_from_s}, {t_to_s}]")
        return float(np.max(self.swing_angle_deg[m]))


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def payload_acceleration(offset_m, offset_rate_m_s, gantry_acceleration_m_s2,
                         cable_length_m: float, g_m_s2: float,
                         model: str = "thesis") -> np.ndarray:
    """Horizontal payload acceleration ``[xddot, yddot]`` [m/s^2], eqs. (2.53)-(2.54).

    Parameters
    ----------
    offset_m : (2,) ``d = (x - xi, y - zeta)``, payload minus gantry, horizontal [m].
    offset_rate_m_s : (2,) ``ddot = (xdot - xidot, ydot - zetadot)`` [m/s].
    gantry_acceleration_m_s2 : (3,) gantry acceleration, NED [m/s^2]; its
        ``z`` component enters as ``etaddot = -zddot_NED`` (thesis: eta up).
    cable_length_m : l [m].
    g_m_s2 : gravity [m/s^2]; ``omega^2 = g / l`` (eq. (2.55)).
    model : ``"thesis"`` -- eqs. (2.53)-(2.54) exactly as printed, i.e.::

            xddot + w^2 x = w^2 xi - (x-xi)/l etaddot - w^2 (x-xi)/(2 l^2) |d|^2
                            - (x-xi)/l^2 (|ddot|^2 + (x-xi)(xddot-xiddot) + (y-zeta)(yddot-zetaddot))

        (and the same with x <-> y, xi <-> zeta); ``"exact"`` -- the
        unexpanded inextensible pendulum, ``xddot = -(x-xi)/h (g + etaddot - hddot)``
        with ``h = sqrt(l^2 - |d|^2)`` the payload's depth below the gantry and
        ``hddot = -(|ddot|^2 + d . (dddot) + hdot^2)/h``. Expanding the exact
        form to third order in ``d`` (and ``ddot``) gives the thesis's form,
        except that eq. (2.53) keeps the ``etaddot`` term only to first order
        (``/l`` for ``/h``), a relative error ``|d|^2 etaddot / (2 l^2 g)``.

    Returns
    -------
    (2,) payload horizontal acceleration [m/s^2], inertial (NED x, y).
    """
    d = np.asarray(offset_m, dtype=float)
    dd = np.asarray(offset_rate_m_s, dtype=float)
    ag = np.asarray(gantry_acceleration_m_s2, dtype=float)
    l = cable_length_m
    eta_dd = -ag[2]                      # thesis eta is up; NED z is down
    s = d @ d
    # Terms of Q = |ddot|^2 + d . (payload acc - gantry acc) that do not hold
    # the unknown payload acceleration:
    q_known = dd @ dd - d[0] * ag[0] - d[1] * ag[1]
    if model == "thesis":
        w2 = g_m_s2 / l
        c = 1.0 / (l * l)                # coefficient of d * Q in eqs. (2.53)-(2.54)
        b = -d * (w2 + eta_dd / l + w2 * s / (2.0 * l * l) + c * q_known)
    elif model == "exact":
        h2 = l * l - s
        if h2 <= 0.0:
            raise ValueError("payload offset reached the cable length: the cable is horizontal")
        h = math.sqrt(h2)
        h_dot = -(d @ dd) / h
        c = 1.0 / h2
        b = -d * ((g_m_s2 + eta_dd) / h + c * (q_known + h_dot * h_dot))
    else:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    # (I + c d d^T) a = b  ->  Sherman-Morrison: a = b - c d (d.b) / (1 + c |d|^2)
    return b - d * (c * (d @ b) / (1.0 + c * s))


def _sampler(trajectory) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    fn = trajectory.sample if hasattr(trajectory, "sample") else trajectory
    if not callable(fn):
        raise ValueError("trajectory must be a ShapedTrajectory or a callable t -> TrajectorySample")

    def f(t: float):
        s = fn(t)
        return (np.asarray(s.position, dtype=float), np.asarray(s.velocity, dtype=float),
                np.asarray(s.acceleration, dtype=float))
    return f


@dataclass(frozen=True)
class _GantryRun:
    """The validated inputs of one :func:`simulate_gantry` run (SI)."""

    t_start_s: float
    t_end_s: float
    cable_length_m: float
    g_m_s2: float
    model: str
    sample_dt_s: float
    initial_state: np.ndarray          # (4,) offset d [m] and its rate [m/s]


def _validated_run(t_start_s, t_end_s, cable_length_m, g_m_s2, initial_offset_m, initial_offset_rate_m_s,
                   model, sample_dt_s) -> _GantryRun:
    """The arguments of :func:`simulate_gantry` checked (ValueError naming the argument)."""
    t0 = _finite("t_start_s", t_start_s)
    t1 = _finite("t_end_s", t_end_s)
    if t1 <= t0:
        raise ValueError(f"t_end_s ({t1}) must be greater than t_start_s ({t0})")
    l = _finite("cable_length_m", cable_length_m)
    g = _finite("g_m_s2", g_m_s2)
    if l <= 0.0:
        raise ValueError(f"cable_length_m must be positive, got {l}")
    if g <= 0.0:
        raise ValueError(f"g_m_s2 must be positive, got {g}")
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    if not (sample_dt_s > 0.0 and math.isfinite(sample_dt_s)):
        raise ValueError(f"sample_dt_s must be positive, got {sample_dt_s}")
    d0 = np.asarray(initial_offset_m, dtype=float).reshape(-1)
    dd0 = np.asarray(initial_offset_rate_m_s, dtype=float).reshape(-1)
    for name, v in (("initial_offset_m", d0), ("initial_offset_rate_m_s", dd0)):
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be 2 finite numbers, got {v.tolist()}")
    if d0 @ d0 >= l * l:
        raise ValueError("initial_offset_m must be shorter than the cable")
    return _GantryRun(t0, t1, l, g, model, sample_dt_s, np.concatenate([d0, dd0]))


def _sample_times(run: _GantryRun) -> np.ndarray:
    """Output times: every ``sample_dt_s`` from the start, and the end time itself."""
    t0, t1, dt = run.t_start_s, run.t_end_s, run.sample_dt_s
    t_out = np.arange(t0, t1 + 0.5 * dt, dt)
    t_out = t_out[t_out <= t1]
    if t_out[-1] < t1:
        t_out = np.append(t_out, t1)
    return t_out


def _integrate_offset(rhs, run: _GantryRun, breakpoints_s, t_out, rtol, atol, method) -> np.ndarray:
    """(n, 4) offset state at ``t_out``, integrated piece by piece between the kinks ``breakpoints_s``
    (the integrator restarts there, so a high-order step never crosses a kink)."""
    from scipy.integrate import solve_ivp

    t0, t1 = run.t_start_s, run.t_end_s
    knots = sorted({float(b) for b in breakpoints_s if t0 < float(b) < t1})
    edges = [t0, *knots, t1]
    y0 = run.initial_state
    y_out = np.empty((len(t_out), 4))
    for a_, b_ in zip(edges[:-1], edges[1:]):
        sol = solve_ivp(rhs, (a_, b_), y0, method=method, rtol=rtol, atol=atol,
                        dense_output=True)
        if not sol.success:
            raise RuntimeError(f"gantry integration failed on [{a_}, {b_}] s: {sol.message}")
        m = (t_out >= a_) & (t_out <= b_)
        if np.any(m):
            y_out[m] = sol.sol(t_out[m]).T
        y0 = sol.y[:, -1]
    return y_out


def _gantry_result(gantry, run: _GantryRun, t_out, y_out, n_rhs_evaluations: int) -> GantryResult:
    """The payload's position, velocity and swing from the offset state (cable constraint, module docstring)."""
    l = run.cable_length_m
    gp = np.empty((len(t_out), 3))
    gv = np.empty_like(gp)
    ga = np.empty_like(gp)
    for i, t in enumerate(t_out):
        gp[i], gv[i], ga[i] = gantry(float(t))
    d = y_out[:, 0:2]
    dd = y_out[:, 2:4]
    s = np.einsum("ij,ij->i", d, d)
    h = np.sqrt(np.clip(l * l - s, 0.0, None))
    h_safe = np.where(h > 0.0, h, np.inf)
    h_dot = -np.einsum("ij,ij->i", d, dd) / h_safe
    payload_p = np.column_stack([gp[:, 0:2] + d, gp[:, 2] + h])
    payload_v = np.column_stack([gv[:, 0:2] + dd, gv[:, 2] + h_dot])
    swing = np.degrees(np.arcsin(np.clip(np.sqrt(s) / l, 0.0, 1.0)))
    return GantryResult(t_s=t_out, gantry_position_m=gp, gantry_velocity_m_s=gv,
                        gantry_acceleration_m_s2=ga, payload_position_m=payload_p,
                        payload_velocity_m_s=payload_v, swing_angle_deg=swing,
                        offset_m=d, offset_rate_m_s=dd,
                        cable_length_m=l, g_m_s2=run.g_m_s2, model=run.model,
                        n_rhs_evaluations=n_rhs_evaluations)


def simulate_gantry(trajectory, t_end_s: float, *, t_start_s: float = 0.0,
                    cable_length_m: float = THESIS_CABLE_LENGTH_M,
                    g_m_s2: float = THESIS_GRAVITY_M_S2,
                    initial_offset_m: Sequence[float] = (0.0, 0.0),
                    initial_offset_rate_m_s: Sequence[float] = (0.0, 0.0),
                    model: str = "thesis",
                    breakpoints_s: Sequence[float] | None = None,
                    sample_dt_s: float = 0.01,
                    rtol: float = 1e-9, atol: float = 1e-11,
                    method: str = "DOP853") -> GantryResult:
    """Integrate the payload under a prescribed gantry motion, eqs. (2.53)-(2.54).

    Parameters
    ----------
    trajectory : ``ShapedTrajectory`` (anything with ``.sample(t)``) or a callable
        ``t -> TrajectorySample``; only position, velocity and acceleration are used.
    t_end_s : end time [s]; ``t_start_s`` start time [s] (default 0).
    cable_length_m : l [m] (thesis: 0.5). ``g_m_s2`` : gravity (thesis: 9.80).
    initial_offset_m, initial_offset_rate_m_s : (2,) payload minus gantry
        horizontal position [m] and velocity [m/s] at ``t_start_s``. The default
        (zeros) is the thesis's "no initial relative velocity": the payload hangs
        straight below and moves with the gantry.
    model : ``"thesis"`` (eqs. (2.53)-(2.54)) or ``"exact"`` (see
        :func:`payload_acceleration`).
    breakpoints_s : times where the gantry's acceleration has kinks (impulse
        times of the shaper, ``t_i + T_U``); the integration restarts there so
        the high-order integrator never steps across a kink. Default: the
        trajectory's own ``breakpoints_s`` if it has them, else none.
    sample_dt_s : spacing of the returned samples [s] (dense output).
    rtol, atol : integrator tolerances (tight by default).
    method : ``scipy.integrate.solve_ivp`` method.

    Returns
    -------
    GantryResult
    """
    run = _validated_run(t_start_s, t_end_s, cable_length_m, g_m_s2, initial_offset_m, initial_offset_rate_m_s,
                         model, sample_dt_s)
    gantry = _sampler(trajectory)
    if breakpoints_s is None:
        breakpoints_s = getattr(trajectory, "breakpoints_s", ())
    l, g = run.cable_length_m, run.g_m_s2
    n_eval = [0]

    # State: the horizontal offset d = payload - gantry and its rate. Integrating
    # the offset rather than the payload's absolute position keeps the error
    # relative to the swing, not to the distance flown.
    def rhs(t, y):
        n_eval[0] += 1
        _, _, a = gantry(t)
        acc = payload_acceleration(y[0:2], y[2:4], a, l, g, model)
        return np.array([y[2], y[3], acc[0] - a[0], acc[1] - a[1]])

    t_out = _sample_times(run)
    y_out = _integrate_offset(rhs, run, breakpoints_s, t_out, rtol, atol, method)
    return _gantry_result(gantry, run, t_out, y_out, n_eval[0])


def thesis_energy_per_mass(offset_m, offset_rate_m_s, cable_length_m: float,
                           g_m_s2: float) -> np.ndarray:
    """Conserved energy per unit mass [J/kg] of eqs. (2.53)-(2.54) with a stationary gantry.

    With the gantry at rest, eqs. (2.53)-(2.54) are the Euler-Lagrange equations
    of the pendulum Lagrangian expanded to fourth order in the offset ``d``::

        E = 1/2 (|ddot|^2 + (d . ddot)^2 / l^2) + g |d|^2 / (2 l) + g |d|^4 / (8 l^3)

    (kinetic energy with ``hdot ~ -(d . ddot)/l``, potential ``-g h`` with
    ``h ~ l - |d|^2/(2l) - |d|^4/(8 l^3)``, constant dropped), so this ``E`` is
    conserved exactly by the model and serves as its energy check.

    Parameters
    ----------
    offset_m, offset_rate_m_s : (n, 2) or (2,) payload minus gantry [m], [m/s].
    cable_length_m : l [m]; g_m_s2 : gravity [m/s^2].
    """
    d = np.asarray(offset_m, dtype=float)
    dd = np.asarray(offset_rate_m_s, dtype=float)
    l, g = cable_length_m, g_m_s2
    s = np.sum(d * d, axis=-1)
    ddot = np.sum(d * dd, axis=-1)
    return 0.5 * (np.sum(dd * dd, axis=-1) + ddot * ddot / (l * l)) + g * s / (2 * l) + g * s * s / (8 * l ** 3)


def exact_energy_per_mass(offset_m, offset_rate_m_s, cable_length_m: float,
                          g_m_s2: float) -> np.ndarray:
    """Energy per unit mass [J/kg] of the exact pendulum, stationary gantry, zero at rest.

    ``E = 1/2 (|ddot|^2 + hdot^2) + g (l - h)``, ``h = sqrt(l^2 - |d|^2)``.
    """
    d = np.asarray(offset_m, dtype=float)
    dd = np.asarray(offset_rate_m_s, dtype=float)
    l, g = cable_length_m, g_m_s2
    h = np.sqrt(l * l - np.sum(d * d, axis=-1))
    h_dot = -np.sum(d * dd, axis=-1) / h
    return 0.5 * (np.sum(dd * dd, axis=-1) + h_dot * h_dot) + g * (l - h)
