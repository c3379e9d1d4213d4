"""Model predictive Controllers D and E (thesis chapter 4), solved with OSQP.

Controller D tracks the reference flight trajectory *and* the payload swing that
the input-shaped trajectory induces (cable-direction reference from the swing
prediction, eq. (4.23)); Controller E is identical except that its cable
reference is always straight down (sec. 4.3), so it treats every swing as error.

Formulation (sec. 4.1-4.2, MATLAB MPC-toolbox conventions)
----------------------------------------------------------
* Prediction model: ``companion.control.mpc_model`` (NED form of eqs.
  (4.10)-(4.17)), linearised about hover (4.18), zero-order hold at the
  controller period ``dt = 1/rate_hz`` (eq. (4.1)); inertial properties scaled
  by ``model_scale`` (0.9, sec. 4.2.3).
* Decision variables: the absolute motor thrusts of the first ``M`` steps
  (``M x 4``; eq. (4.5): inputs blocked after the ``M``-th move).
* Cost, eq. (4.22) as MATLAB evaluates it (outputs at ``k+1 .. k+N``, the
  ``j = 0`` term is a constant)::

      J = sum_{i=1..N} |M (y_i - y_i^des)|^2 + sum_{i=0..M-1} |w_du (u_i - u_{i-1})|^2

  with ``M`` of eq. (4.24), ``y = (r, v, phi, theta, psi, c_hat)`` (4.20),
  ``w_du`` MATLAB's default move-rate weight 0.1 over the thrust scale factor
  (MV weight 0, output scale factors 1).
* Constraints: ``k_t Omega_min^2 <= f_i <= k_t Omega_max^2`` (4.21) and
  ``|u_i - u_{i-1}| <= (f_max - f_min) dt / T_rate`` with ``T_rate = 1 s``
  (sec. 4.2.2; ``u_{-1}`` is the command applied last step). No state constraints.
* Condensed QP with 12 variables: the Hessian and constraint matrix are built
  once at construction; each step only ``q``, ``l``, ``u`` change
  (``OSQP.update``), warm-started. The first move is applied.
* Heading frame: states and references are turned by the reference yaw about
  the vertical before entering the QP; the dynamics are invariant under that
  rotation, so the hover model (linearised at yaw 0) is valid at any heading.
* Yaw governor (not in the thesis): the yaw error the QP sees is clipped to
  ``yaw_error_limit_rad`` (0.05 rad). With the 1 s rate bound and the 0.2 s
  horizon a larger yaw error makes the rate-limited yaw loop run away.
* Move-rate weight as MATLAB applies it: ``Weights.MVRate / ScaleFactor``; the
  weight file's ``thrust_scale_factor = "span"`` (``f_max - f_min``) keeps the
  yaw mode stable, MATLAB's default scale factor 1 does not (|lambda| = 1.0016).
* State feedback: the full state is computed from the measurement (no
  estimator, unlike MATLAB's default Kalman filter with output-disturbance
  integrators); the cable direction is measured from the cable's mounting
  point ``r_Q^{q1}`` (rod length ``l`` of eq. (3.20)). Like the thesis's
  controller it sinks slightly (0.9 weight mismatch, sec. 4.2.4); the optional
  altitude integral (``[altitude_integral]``) removes that.

References over the horizon (computed online each step)
-------------------------------------------------------
At ``t + i dt``, ``i = 1..N``: position and velocity from the trajectory;
Euler angles of the flat attitude of Appendix A (``mpc_model.flat_euler``);
cable direction: D from the swing prediction (eqs. (3.29)-(3.33), integrated
online at each step and propagated over the horizon exactly for a
piecewise-linear reference, ``mpc_model.SwingPropagator``) through eq. (4.23);
E ``c_hat = [0, 0, 1]`` (NED down). The future samples come from a reference
source ``fn(t) -> TrajectorySample`` given with ``reference_fn=`` or
:meth:`MPCController.set_reference_source` (it may accept an array of times);
without one, the controller extrapolates the current reference sample by its
Taylor series (position ... snap), which is exact for the quintic segments
but blind to a maneuver starting or ending inside the horizon. The thesis
precomputed the whole list instead (sec. 4.2.2); online computation gives the
same values without storing them.

Failure handling: if a measurement is missing/non-finite, or OSQP does not
report ``solved`` (including ``time_limit`` when one is set), the controller
holds its last command, counts it (``qp_failures``), warns once and says so in
the output (``held``, ``solver_status``). It never outputs NaN.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import scipy.sparse as sp

from companion.control import mpc_model as mm
from companion.control.allocation import normalized_thrust
from companion.control.flatness import flat_state
from companion.control.interface import ControlOutput, Measurement, Reference
from companion.control.swing_prediction import SwingPredictor
from companion.frames import euler_to_quat, euler_to_rotation, quat_to_rotation, rotation_to_euler
from companion.config import FieldError, Reader, load_file
from companion.params import VehicleParams

__all__ = ["MPCSettings", "MPCController"]


@dataclass(frozen=True)
class MPCSettings:
    """Tuning of Controllers D/E (sec. 4.2.2, 4.2.4), mirroring ``mpc_weights.toml``.

    Attributes
    ----------
    prediction_steps : int
        ``N``.
    control_steps : int
        ``M`` (``1 <= M <= N``).
    output_weights : tuple of 12 float
        Diagonal of ``M`` in eq. (4.24), order ``x y z vx vy vz roll pitch yaw cx cy cz``.
    move_rate_weight : float
        MATLAB's ``Weights.ManipulatedVariablesRate`` (default 0.1), dimensionless:
        it weights the move divided by ``thrust_scale_factor`` (squared in the cost).
    thrust_scale_factor : float or "span"
        MATLAB's ``ManipulatedVariables.ScaleFactor`` [N]: ``"span"`` is
        ``f_max - f_min`` (MathWorks' recommended choice), 1.0 MATLAB's default.
    min_to_max_thrust_time_s : float
        Rate bound: time from ``f_min`` to ``f_max`` [s].
    altitude_integral : bool
        Enable the altitude integral trim (not in the thesis).
    altitude_integral_gain_N_per_m_s : float
        Integral gain per motor [N/(m s)].
    altitude_integral_limit_N : float
        Anti-windup bound per motor [N].
    """

    prediction_steps: int = 20
    control_steps: int = 3
    output_weights: tuple = (6.0, 6.0, 6.0, 2.0, 2.0, 2.0, 2.0, 2.0, 1.0, 9.0, 9.0, 9.0)
    move_rate_weight: float = 0.1
    thrust_scale_factor: Any = "span"
    min_to_max_thrust_time_s: float = 1.0
    altitude_integral: bool = False
    altitude_integral_gain_N_per_m_s: float = 0.5
    altitude_integral_limit_N: float = 1.5

    def __post_init__(self):
        def bad(name, message):
            return FieldError("MPCSettings", name, message)

        if not (isinstance(self.prediction_steps, int) and self.prediction_steps >= 1):
            raise bad("prediction_steps", f"N must be an integer >= 1, got {self.prediction_steps!r}")
        if not (isinstance(self.control_steps, int) and 1 <= self.control_steps <= self.prediction_steps):
            raise bad("control_steps", f"M must be an integer in [1, N={self.prediction_steps}], "
                      f"got {self.control_steps!r}")
        w = tuple(float(v) for v in self.output_weights)
        if len(w) != mm.N_OUTPUTS or not all(math.isfinite(v) and v >= 0 for v in w):
            raise bad("output_weights", f"must be {mm.N_OUTPUTS} finite non-negative numbers, got {w!r}")
        object.__setattr__(self, "output_weights", w)
        if not (math.isfinite(self.move_rate_weight) and self.move_rate_weight >= 0):
            raise bad("move_rate_weight", f"must be >= 0, got {self.move_rate_weight!r}")
        tsf = self.thrust_scale_factor
        if not (tsf == "span" or (isinstance(tsf, (int, float)) and not isinstance(tsf, bool)
                                  and math.isfinite(tsf) and tsf > 0)):
            raise bad("thrust_scale_factor", f"must be 'span' or a positive number [N], got {tsf!r}")
        if not (math.isfinite(self.min_to_max_thrust_time_s) and self.min_to_max_thrust_time_s > 0):
            raise bad("min_to_max_thrust_time_s", f"must be > 0, got {self.min_to_max_thrust_time_s!r}")
        if not self.altitude_integral_gain_N_per_m_s >= 0:
            raise bad("altitude_integral_gain_N_per_m_s", "must be >= 0")
        if not self.altitude_integral_limit_N >= 0:
            raise bad("altitude_integral_limit_N", "must be >= 0")

    #: dataclass field -> (section, key) of the weight file
    _FILE_KEYS = {
        "prediction_steps": ("horizon", "prediction_steps"), "control_steps": ("horizon", "control_steps"),
        "output_weights": ("weights", "position"), "move_rate_weight": ("weights", "move_rate"),
        "thrust_scale_factor": ("weights", "thrust_scale_factor"),
        "min_to_max_thrust_time_s": ("constraints", "min_to_max_thrust_time_s"),
        "altitude_integral": ("altitude_integral", "enabled"),
        "altitude_integral_gain_N_per_m_s": ("altitude_integral", "gain_N_per_m_s"),
        "altitude_integral_limit_N": ("altitude_integral", "limit_N"),
    }

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> "MPCSettings":
        """Load a weight file (format of the shipped ``mpc_weights.toml``); every key is required."""
        r = Reader(*load_file(path, "mpc_weights.toml", "MPC weight file"))
        weights = sum((r.vec3("weights", k) for k in ("position", "velocity", "euler", "cable")), ())
        tsf = r.raw("weights", "thrust_scale_factor")
        if tsf != "span":
            tsf = r.number("weights", "thrust_scale_factor")
        return r.build(None, cls, cls._FILE_KEYS,
                       prediction_steps=r.integer("horizon", "prediction_steps"),
                       control_steps=r.integer("horizon", "control_steps"),
                       output_weights=weights,
                       move_rate_weight=r.number("weights", "move_rate"),
                       thrust_scale_factor=tsf,
                       min_to_max_thrust_time_s=r.number("constraints", "min_to_max_thrust_time_s"),
                       altitude_integral=r.boolean("altitude_integral", "enabled"),
                       altitude_integral_gain_N_per_m_s=r.number("altitude_integral", "gain_N_per_m_s"),
                       altitude_integral_limit_N=r.number("altitude_integral", "limit_N"))


def _finite_vec(v, n=3):
    if v is None:
        return None
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape[0] != n or not np.all(np.isfinite(a)):
        return None
    return a


def _cross3(a, b):
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class _SwingReference:
    """One step's payload reference and the cable directions the horizon tracks.

    ``payload_position``, ``payload_velocity`` (3,), NED [m], [m/s] (eqs. (3.28)-(3.33));
    ``cable_direction`` (N, 3), unit c_hat per horizon step (eq. (4.23));
    ``swing_angle_deg``: the predicted swing of the reference [deg].
    """

    payload_position: np.ndarray
    payload_velocity: np.ndarray
    cable_direction: np.ndarray
    swing_angle_deg: float


class MPCController:
    """Controllers D and E of thesis chapter 4 (same interface as Controllers A-C).

    Parameters
    ----------
    vehicle : VehicleParams
        True vehicle (Table 3.1); the model scales its inertial properties.
    variant : {"D", "E"}
        D: cable reference from the swing prediction (eq. (4.23)); E: straight down.
    model_scale : float
        Mismatch factor on ``m^q, m^p, J^q`` in the model (0.9, sec. 4.2.3).
    rate_hz : float
        Controller rate; the model is discretised at ``1/rate_hz`` (100 Hz).
    weights : MPCSettings, str, Path, sequence of 12 floats, or None
        Tuning. ``None`` loads ``companion/data/mpc_weights.toml``; a path loads
        that file; 12 numbers replace the output weights of eq. (4.24) only.
    horizon, control_horizon : int, optional
        Override ``N`` and ``M``.
    move_rate_weight : float, optional
        Override the move-rate weight (MATLAB default 0.1).
    thrust_rate_limit_N_per_s : float, optional
        Override the input-rate bound [N/s] per motor (default ``(f_max - f_min) / 1 s``).
    altitude_integral : bool, optional
        Override the weight file's ``[altitude_integral] enabled``.
    cable_origin : {"attachment", "com"}
        Pivot of the model's rod (see ``mpc_model.model_params_from_vehicle``).
    reference_fn : callable, optional
        ``fn(t) -> TrajectorySample`` for the future references (see
        :meth:`set_reference_source`).
    solver_time_limit_s : float, optional
        OSQP wall-clock limit per solve (0/None = none; keep None in simulation
        for reproducible histories).
    max_iter : int
        OSQP iteration limit per solve.
    eps : float
        OSQP absolute and relative tolerance.
    swing_period_s, pendulum_length_m : float, optional
        ``T_d`` and ``l`` of Controller D's swing prediction (eqs. (3.29)-(3.31));
        default eq. (3.20) of ``vehicle`` (pass the shaper's design values).
    yaw_error_limit_rad : float or None
        The yaw error the MPC sees is clipped to this (not in the thesis). With the
        1 s rate bound and the 0.2 s horizon, a yaw error above ~0.07 rad makes the
        rate-limited yaw loop run away; clipped at 0.05 rad, yaw errors up to ~1.5 rad
        are recovered (docs/mpc.md). Never active in Sims 4-6. None disables it.
    """

    def __init__(self, vehicle: VehicleParams, variant: str = "D", model_scale: float = 0.9,
                 rate_hz: float = 100.0, weights: Any = None, horizon: int | None = None,
                 control_horizon: int | None = None, move_rate_weight: float | None = None,
                 thrust_rate_limit_N_per_s: float | None = None, altitude_integral: bool | None = None,
                 cable_origin: str = "attachment", reference_fn: Callable | None = None,
                 solver_time_limit_s: float | None = None, max_iter: int = 4000,
                 eps: float = 1e-6, yaw_error_limit_rad: float | None = 0.05,
                 swing_period_s: float | None = None, pendulum_length_m: float | None = None):
        import osqp  # noqa: F401  (imported here: keeps `slungload --help` light)

        if variant not in ("D", "E"):
            raise ValueError(f"variant must be 'D' or 'E', got {variant!r}")
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        settings = self._settings_from(weights)
        changes = {}
        if horizon is not None:
            changes["prediction_steps"] = int(horizon)
        if control_horizon is not None:
            changes["control_steps"] = int(control_horizon)
        if move_rate_weight is not None:
            changes["move_rate_weight"] = float(move_rate_weight)
        if altitude_integral is not None:
            changes["altitude_integral"] = bool(altitude_integral)
        if changes:
            if "prediction_steps" in changes and "control_steps" not in changes:
                changes["control_steps"] = min(settings.control_steps, changes["prediction_steps"])
            settings = replace(settings, **changes)
        self.settings = settings
        self.vehicle = vehicle
        self.variant = variant
        self.model_scale = float(model_scale)
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.model = mm.model_params_from_vehicle(vehicle, model_scale, cable_origin)
        self.cable_origin = cable_origin
        self._attach = (np.asarray(vehicle.cables[0].quad_attachment_m, dtype=float)
                        if cable_origin == "attachment" else np.zeros(3))
        self.f_min_N = vehicle.thrust_min_N
        self.f_max_N = vehicle.thrust_max_N
        if thrust_rate_limit_N_per_s is None:
            rate = (self.f_max_N - self.f_min_N) / settings.min_to_max_thrust_time_s
        else:
            rate = float(thrust_rate_limit_N_per_s)
            if not (rate > 0 and math.isfinite(rate)):
                raise ValueError(f"thrust_rate_limit_N_per_s must be positive, got {rate!r}")
        self.thrust_rate_limit_N_per_s = rate
        self.du_max_N = rate * self.dt_s
        scale = (self.f_max_N - self.f_min_N) if settings.thrust_scale_factor == "span" \
            else float(settings.thrust_scale_factor)
        #: effective weight on a move of 1 N (MATLAB: Weights.MVRate / ScaleFactor)
        self.move_rate_weight_per_N = settings.move_rate_weight / scale
        self.solver_time_limit_s = solver_time_limit_s
        self.max_iter = int(max_iter)
        self.eps = float(eps)
        if yaw_error_limit_rad is not None and not yaw_error_limit_rad > 0:
            raise ValueError(f"yaw_error_limit_rad must be > 0 or None, got {yaw_error_limit_rad!r}")
        self.yaw_error_limit_rad = None if yaw_error_limit_rad is None else float(yaw_error_limit_rad)
        self._ref_fn = reference_fn
        self._ref_fn_vectorized: bool | None = None
        # swing prediction (Controller D): T_d and l of eq. (3.20), as Controller C
        self.swing_length_m = float(pendulum_length_m or vehicle.pendulum_length_m)
        self.swing_period_s = float(swing_period_s or vehicle.swing_period_s)
        if not (self.swing_length_m > 0 and self.swing_period_s > 0):
            raise ValueError("swing_period_s and pendulum_length_m must be > 0")
        self._swing = mm.SwingPropagator(self.swing_period_s, self.dt_s)
        self.predictor = SwingPredictor(self.swing_length_m, self.swing_period_s)
        self._build()
        self._warned: set[str] = set()
        self.reset(0.0, None)

    # ------------------------------------------------------------------ setup
    @staticmethod
    def _settings_from(weights) -> MPCSettings:
        if weights is None:
            return MPCSettings.from_toml()
        if isinstance(weights, MPCSettings):
            return weights
        if isinstance(weights, (str, Path)):
            return MPCSettings.from_toml(weights)
        w = np.asarray(weights, dtype=float).reshape(-1)
        return replace(MPCSettings.from_toml(), output_weights=tuple(w))

    def _build(self):
        """Linearise, discretise and condense; set up OSQP once (eqs. (4.1)-(4.6), (4.18)-(4.22))."""
        import osqp

        s = self.settings
        N, M, nu, ny = s.prediction_steps, s.control_steps, mm.N_INPUTS, mm.N_OUTPUTS
        A, B = mm.linearize(self.model)
        Ad, Bd = mm.discretize_zoh(A, B, self.dt_s)
        C = mm.output_matrix()
        self.A_d, self.B_d, self.C = Ad, Bd, C
        self.x_eq, self.u_eq = mm.hover_point(self.model)
        # Phi: y_i = C Ad^i dx0 ; Gamma: y_i += sum_j C Ad^(i-1-j) Bd du_{min(j, M-1)}
        Phi = np.zeros((N * ny, mm.N_STATES))
        Gam = np.zeros((N * ny, M * nu))
        Apow = np.eye(mm.N_STATES)
        CAB = []                                     # C Ad^k Bd, k = 0..N-1
        for k in range(N):
            CAB.append(C @ Apow @ Bd)
            Apow = Ad @ Apow
            Phi[k * ny:(k + 1) * ny] = C @ Apow
        for i in range(1, N + 1):                    # output step i (row block i-1)
            rows = slice((i - 1) * ny, i * ny)
            for j in range(i):                       # input step j
                blk = min(j, M - 1)
                Gam[rows, blk * nu:(blk + 1) * nu] += CAB[i - 1 - j]
        qdiag = np.tile(np.asarray(s.output_weights) ** 2, N)          # M M of eq. (4.22)
        D = np.eye(M * nu) - np.eye(M * nu, k=-nu)                      # moves u_i - u_{i-1}
        rdu = self.move_rate_weight_per_N ** 2
        GtQ = Gam.T * qdiag
        H = GtQ @ Gam + rdu * (D.T @ D)
        H = 0.5 * (H + H.T)
        self._Phi, self._Gam, self._GtQ = Phi, Gam, GtQ
        self._GtQPhi = GtQ @ Phi
        self._H = H
        self._H_ones = (GtQ @ Gam) @ np.ones(M * nu)                    # for the hover-thrust offset
        self._Dt_first = rdu * D.T[:, :nu]                              # gradient term of u_{-1}
        self._D = D
        self._y_eq = C @ self.x_eq
        Acon = np.vstack([np.eye(M * nu), D])
        self._n_var = M * nu
        self._l = np.empty(2 * M * nu)
        self._u = np.empty(2 * M * nu)
        self._l[:M * nu] = self.f_min_N
        self._u[:M * nu] = self.f_max_N
        self._l[M * nu:] = -self.du_max_N
        self._u[M * nu:] = self.du_max_N
        self._solver = osqp.OSQP()
        opts = dict(verbose=False, warm_starting=True, polishing=False, eps_abs=self.eps,
                    eps_rel=self.eps, max_iter=self.max_iter, check_termination=5)
        if self.solver_time_limit_s:
            opts["time_limit"] = float(self.solver_time_limit_s)
        self._solver.setup(sp.triu(sp.csc_matrix(H), format="csc"), np.zeros(M * nu),
                           sp.csc_matrix(Acon), self._l.copy(), self._u.copy(), **opts)

    def set_reference_source(self, fn: Callable | None) -> None:
        """Give the future references: ``fn(t) -> TrajectorySample`` (NED, SI).

        ``fn`` may accept an array of times (returning (n, 3) fields, as
        ``ShapedTrajectory.sample`` does) or only scalars; both are handled.
        ``None`` returns to Taylor extrapolation of the current sample.
        """
        self._ref_fn = fn
        self._ref_fn_vectorized = None

    # -------------------------------------------------------------- interface
    def reset(self, t_s: float = 0.0, measurement: Mapping | None = None, reference: Any = None) -> None:
        """Forget history; the last command becomes the model's hover thrust (eq. (4.18)).

        Parameters
        ----------
        t_s : float
            Time [s].
        measurement : dict, optional
            Unused except for a consistency check; accepted for the common interface.
        reference : TrajectorySample-like, optional
            Initialises the swing prediction (eq. (3.29)-(3.30) initial conditions).
        """
        self._t_prev = None
        self._u_prev = self.u_eq.copy()
        self._alt_bias = 0.0
        self.predictor.reset()
        self.qp_failures = 0
        self.holds = 0
        self._last_out = None

    def _horizon_references(self, t_s, ref: Reference):
        """Reference samples at ``t_s + i dt``, ``i = 0..N`` -> (pos, vel, acc) arrays (N+1, 3).

        Sources, in order: the reference source of :meth:`set_reference_source`;
        the reference's active trajectory (``ref.trajectory`` sampled
        at ``ref.t_maneuver_s + i dt``; a maneuver that becomes due inside the
        horizon is not foreseen); the Taylor series of the current sample ``ref``.
        """
        N = self.settings.prediction_steps
        steps = self.dt_s * np.arange(N + 1)
        times = t_s + steps
        fn = self._ref_fn
        traj = ref.trajectory if fn is None else None
        t_man = ref.t_maneuver_s
        if traj is not None and t_man is not None and hasattr(traj, "sample"):
            smp = traj.sample(float(t_man) + steps)
            return (np.asarray(smp.position, float), np.asarray(smp.velocity, float),
                    np.asarray(smp.acceleration, float))
        if fn is not None:
            if self._ref_fn_vectorized is not False:
                try:
                    smp = fn(times)
                    pos = np.asarray(smp.position, dtype=float)
                    if pos.shape == (N + 1, 3):
                        self._ref_fn_vectorized = True
                        return pos, np.asarray(smp.velocity, float), np.asarray(smp.acceleration, float)
                except (TypeError, ValueError, IndexError):     # fn takes scalar times only
                    pass
                self._ref_fn_vectorized = False
            rows = [fn(float(tt)) for tt in times]
            return (np.array([r.position for r in rows], dtype=float),
                    np.array([r.velocity for r in rows], dtype=float),
                    np.array([r.acceleration for r in rows], dtype=float))
        # Taylor extrapolation of the current sample
        tau = (times - t_s)[:, None]
        p, v, a = np.asarray(ref.position, float), np.asarray(ref.velocity, float), np.asarray(ref.acceleration, float)
        j, s = np.asarray(ref.jerk, float), np.asarray(ref.snap, float)
        pos = p + v * tau + a * tau ** 2 / 2 + j * tau ** 3 / 6 + s * tau ** 4 / 24
        vel = v + a * tau + j * tau ** 2 / 2 + s * tau ** 3 / 6
        acc = a + j * tau + s * tau ** 2 / 2
        return pos, vel, acc

    def _state_from_measurement(self, meas):
        """Full model state (eq. (4.17)) from a measurement (``Measurement`` or its mapping), or None if incomplete."""
        m = Measurement.of(meas)
        r, v, q = _finite_vec(m.quad_position), _finite_vec(m.quad_velocity), _finite_vec(m.quad_quaternion, 4)
        w, rp, vp = _finite_vec(m.quad_body_rate), _finite_vec(m.payload_position), _finite_vec(m.payload_velocity)
        if any(a is None for a in (r, v, q, w, rp, vp)) or np.linalg.norm(q) < 1e-6:
            return None
        R = quat_to_rotation(q / np.linalg.norm(q))
        eul = rotation_to_euler(R)
        r_piv = r + R @ self._attach
        v_piv = v + R @ _cross3(w, self._attach)
        c = rp - r_piv
        cn = float(np.linalg.norm(c))
        if not cn > 1e-6:
            return None
        ch = c / cn
        cdot = vp - v_piv
        chd = (cdot - ch * (ch @ cdot)) / cn                 # eq. (3.25)
        Om = _cross3(ch, chd)                               # c_hatdot = Omega x c_hat, Omega . c_hat = 0
        return mm.state_vector(r, v, eul, w, ch, Om)

    def _warn_once(self, key, msg):
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(msg, RuntimeWarning, stacklevel=3)

    def update(self, t_s: float, measurement: Mapping, reference: Reference) -> ControlOutput:
        """One control step: build the references, solve the QP, apply the first move.

        Parameters
        ----------
        t_s : float
            Time [s].
        measurement : dict
            ``quad_position``, ``quad_velocity``, ``quad_quaternion`` (w, x, y, z),
            ``quad_body_rate``, ``payload_position``, ``payload_velocity`` (NED, SI).
        reference : Reference
            Its ``trajectory`` (if any) is sampled over the horizon; else the sample is
            extrapolated (``jerk``, ``snap``).

        Returns
        -------
        ControlOutput
            ``q_des`` and ``body_rate_des_rad_s`` are the flat attitude and body rates of
            the reference at ``t_s`` (Appendix A), ``thrust_normalized`` that of the
            commanded thrust; ``saturated``: a motor at a thrust bound. ``diagnostics``:
            ``f_des_N`` (commanded thrust vector in NED, measured attitude), ``f_oscil_N``,
            ``f_path_N`` (zeros: no such split in an MPC), ``ref_swing_angle_deg``,
            ``rate_limited`` (a motor at the rate bound), ``solver_status``,
            ``solve_time_s``, ``qp_iterations``, ``qp_failures``, ``altitude_trim_N``.
        """
        t_s = float(t_s)
        nu = mm.N_INPUTS
        if not isinstance(reference, Reference):
            raise TypeError(f"reference must be a companion.control.interface.Reference, got {type(reference).__name__}")
        vecs = reference.vectors() if reference.yaws_finite() else None
        x = self._state_from_measurement(measurement) if vecs is not None and math.isfinite(t_s) else None
        if x is None:
            reason = "measurement missing or non-finite" if vecs is not None else "reference invalid"
            self._warn_once("meas", f"MPC {self.variant}: {reason}; holding the last command")
            self.holds += 1
            return self._output(self._u_prev, held=True, status=reason, solve_time=0.0, iters=0)

        # horizon references: trajectory, flat attitude (Appendix A), cable direction
        pos, vel, acc = self._horizon_references(t_s, reference)
        eul = mm.flat_euler(acc, reference.yaw_rad, self.model.gravity_m_s2)
        swing = self._swing_reference(t_s, reference, acc)
        dx0, ydev = self._deviations(x, pos, vel, eul, swing.cable_direction, float(reference.yaw_rad))
        u_nom = self._altitude_trimmed_hover(t_s, x, float(reference.position[2]))

        res, solve_time = self._solve_qp(dx0, ydev, u_nom)
        status = str(res.info.status)
        z = res.x
        self._t_prev = t_s
        extra = dict(q_des=euler_to_quat(*eul[0]), w_des=self._flat_body_rate(reference),
                     rdp=swing.payload_position, vdp=swing.payload_velocity, ref_swing=swing.swing_angle_deg, x=x)
        if status != "solved" or z is None or not np.all(np.isfinite(z[:nu])):
            self.qp_failures += 1
            self.holds += 1
            self._warn_once("qp", f"MPC {self.variant}: OSQP status '{status}' at t = {t_s:.3f} s; "
                                  "holding the last command (counted in qp_failures)")
            return self._output(self._u_prev, held=True, status=status, solve_time=solve_time,
                                iters=int(res.info.iter), **extra)
        u0 = np.asarray(z[:nu], dtype=float)
        # project onto the exact bounds (OSQP meets them to its tolerance only)
        lo = np.maximum(self.f_min_N, self._u_prev - self.du_max_N)
        hi = np.minimum(self.f_max_N, self._u_prev + self.du_max_N)
        u0 = np.minimum(np.maximum(u0, lo), hi)
        return self._output(u0, held=False, status=status, solve_time=solve_time,
                            iters=int(res.info.iter), **extra)

    def _swing_reference(self, t_s: float, reference: Reference, acc: np.ndarray) -> "_SwingReference":
        """The payload's reference and the cable directions over the horizon.

        Variant D: the online swing prediction (3.28)-(3.33), the same model as Controller C,
        continued over the horizon (3.30) and turned into c_hat by (4.23) once active.
        Variant E (and D before the predictor is active): the cable straight down (eq. (3.33)).
        """
        N = self.settings.prediction_steps
        rd = np.asarray(reference.position, float)
        vd = np.asarray(reference.velocity, float)
        if self.variant != "D":
            rdp, vdp = self.predictor.at_rest(rd, vd)          # eq. (3.33): straight down
            return _SwingReference(rdp, vdp, np.tile([0.0, 0.0, 1.0], (N, 1)), 0.0)
        pr = self.predictor
        rdp, vdp = pr.update(t_s, rd, vd, np.asarray(reference.acceleration, float), reference.maneuvering)
        if pr.active:
            offs = self._swing.propagate(np.array([pr.ex, pr.ey]), np.array([pr.vx, pr.vy]), acc[:, :2])
            chat = mm.cable_direction_from_offsets(offs, self.swing_length_m)
        else:
            chat = np.tile([0.0, 0.0, 1.0], (N, 1))
        return _SwingReference(rdp, vdp, chat, pr.swing_angle_deg)

    def _deviations(self, x: np.ndarray, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray,
                    chat: np.ndarray, psi_c: float) -> tuple[np.ndarray, np.ndarray]:
        """Initial state deviation ``dx0`` and stacked output references ``ydev`` about hover (4.18).

        Expressed in the heading frame: the inertial frame turned by the reference yaw psi_c
        about the vertical. The dynamics are invariant under that rotation (gravity is
        vertical), so the hover model linearised at yaw 0 holds at any heading; for psi_c = 0
        this is the identity.
        """
        N = self.settings.prediction_steps
        cz, sz = math.cos(psi_c), math.sin(psi_c)
        Rh = np.array([[cz, sz, 0.0], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])     # Rz(psi_c)^T
        yref = np.empty((N, mm.N_OUTPUTS))
        yref[:, 0:3] = (pos[1:] - x[0:3]) @ Rh.T            # positions relative to the measured one
        yref[:, 3:6] = vel[1:] @ Rh.T
        yref[:, 6:9] = eul[1:]
        yref[:, 8] -= psi_c
        yref[:, 9:12] = chat @ Rh.T
        dx0 = x - self.x_eq
        dx0[0:3] = 0.0
        dx0[3:6] = Rh @ x[3:6]
        yaw_err = _wrap(x[8] - eul[1, 2])
        if self.yaw_error_limit_rad is not None:     # reference governor, see __init__
            yaw_err = min(max(yaw_err, -self.yaw_error_limit_rad), self.yaw_error_limit_rad)
        dx0[8] = yaw_err + yref[0, 8]
        dx0[12:15] = Rh @ x[12:15] - self.x_eq[12:15]
        dx0[15:18] = Rh @ x[15:18]
        return dx0, (yref - self._y_eq).reshape(-1)

    def _altitude_trimmed_hover(self, t_s: float, x: np.ndarray, z_ref_m: float) -> float:
        """The model's hover thrust per motor [N], trimmed by the optional altitude integral.

        NED: ``z > z_ref`` is too low, so the bias grows; it is clipped to the configured limit.
        """
        s = self.settings
        if s.altitude_integral and self._t_prev is not None:
            dt_int = min(max(t_s - self._t_prev, 0.0), 5.0 * self.dt_s)
            lim = s.altitude_integral_limit_N
            self._alt_bias = float(np.clip(
                self._alt_bias + s.altitude_integral_gain_N_per_m_s * (x[2] - z_ref_m) * dt_int, -lim, lim))
        return self.u_eq[0] + self._alt_bias

    def _solve_qp(self, dx0: np.ndarray, ydev: np.ndarray, u_nom: float):
        """Update the condensed QP's linear term and move bounds (|du| <= du_max) and solve it.

        Returns OSQP's result and the solve time [s].
        """
        nu = mm.N_INPUTS
        q = (self._GtQPhi @ dx0 - self._GtQ @ ydev - self._H_ones * u_nom
             - self._Dt_first @ self._u_prev)
        nv = self._n_var
        self._l[nv:nv + nu] = self._u_prev - self.du_max_N
        self._u[nv:nv + nu] = self._u_prev + self.du_max_N
        self._solver.update(q=q, l=self._l, u=self._u)
        t0 = time.perf_counter()
        res = self._solver.solve(raise_error=False)
        return res, time.perf_counter() - t0

    def _flat_body_rate(self, ref: Reference) -> np.ndarray:
        """Body rates of the reference's flat state (Appendix A), the attitude-level feed-forward."""
        a, j, s = ref.acceleration, ref.jerk, ref.snap
        try:
            _, _, _, w, _ = flat_state(float(a[0]), float(a[1]), float(a[2]), float(j[0]), float(j[1]),
                                       float(j[2]), float(s[0]), float(s[1]), float(s[2]), ref.yaw_rad,
                                       ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2, self.model.gravity_m_s2)
        except ValueError:
            return np.zeros(3)
        w = np.asarray(w, dtype=float)
        return w if np.all(np.isfinite(w)) else np.zeros(3)

    def _output(self, u, held, status, solve_time, iters, q_des=None, w_des=None, rdp=None, vdp=None,
                ref_swing=None, x=None) -> ControlOutput:
        """Map thrusts to RPM (f = k_t Omega^2, clipped to the motor limits) and pack the output."""
        u = np.asarray(u, dtype=float)
        kt = self.vehicle.k_t_N_per_rpm2
        prev = self._last_out
        if held and prev is not None:
            # repeat the last command bit for bit: the RPM -> thrust -> RPM round trip is not exact
            rpm, u_act = prev.rpm.copy(), prev.motor_thrust_N.copy()
        else:
            rpm = np.clip(np.sqrt(np.maximum(u, 0.0) / kt), self.vehicle.rpm_min, self.vehicle.rpm_max)
            u_act = kt * rpm ** 2
        wrench = self.model.mixer_thrust @ u_act
        saturated = bool(np.any(u_act <= self.f_min_N * (1 + 1e-9))
                         or np.any(u_act >= self.f_max_N * (1 - 1e-9)))
        rate_limited = bool(np.any(np.abs(u_act - self._u_prev) >= self.du_max_N * (1 - 1e-6)))
        self._u_prev = u_act.copy()
        if q_des is None:
            if prev is not None:
                q_des, w_des, rdp, vdp = (prev.q_des, prev.body_rate_des_rad_s, prev.payload_ref_position,
                                          prev.payload_ref_velocity)
                ref_swing = prev.diagnostics["ref_swing_angle_deg"]
            else:
                q_des, w_des, rdp, vdp, ref_swing = (np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                                                     np.zeros(3), 0.0)
        thrust = float(wrench[0])
        if x is not None:
            f_vec = -thrust * euler_to_rotation(*x[6:9])[:, 2]
        elif prev is not None:
            f_vec = prev.diagnostics["f_des_N"] * (thrust / prev.thrust_N if prev.thrust_N > 0 else 1.0)
        else:
            f_vec = np.array([0.0, 0.0, -thrust])
        out = ControlOutput(
            rpm=rpm,
            thrust_N=thrust,
            moment_Nm=wrench[1:4].copy(),
            motor_thrust_N=u_act,
            q_des=np.asarray(q_des, dtype=float),
            body_rate_des_rad_s=np.asarray(w_des, dtype=float),
            thrust_normalized=normalized_thrust(thrust, self.vehicle),
            payload_ref_position=np.asarray(rdp, dtype=float),
            payload_ref_velocity=np.asarray(vdp, dtype=float),
            held=bool(held),
            saturated=saturated,
            diagnostics={
                "f_des_N": np.asarray(f_vec, dtype=float),
                "f_oscil_N": np.zeros(3),
                "f_path_N": np.zeros(3),
                "ref_swing_angle_deg": float(ref_swing),
                "rate_limited": rate_limited,
                "solver_status": status,
                "solve_time_s": float(solve_time),
                "qp_iterations": int(iters),
                "qp_failures": int(self.qp_failures),
                "altitude_trim_N": float(self._alt_bias),
            },
        )
        self._last_out = out
        return out

    # ------------------------------------------------------------- diagnostics
    def predict_outputs(self, x, z) -> np.ndarray:
        """Condensed prediction ``y_1..y_N`` (N, 12) for state ``x`` and moves ``z`` (M, 4).

        Deviation form about hover; positions are absolute (``Phi`` carries them).
        Used by the tests to check the condensation against stepping eq. (4.1).
        """
        dx0 = np.asarray(x, float) - self.x_eq
        z = np.asarray(z, float).reshape(-1)
        dy = self._Phi @ dx0 + self._Gam @ (z - self.u_eq[0])
        return (dy + np.tile(self._y_eq, self.settings.prediction_steps)).reshape(-1, mm.N_OUTPUTS)
