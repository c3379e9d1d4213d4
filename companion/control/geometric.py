"""Controllers A, B and C of thesis ch. 3: one geometric controller with two switches.

Pipeline of Fig. 3.2, each stage in its own module:

1. swing prediction, eqs. (3.28)-(3.33)       -> r^dp, v^dp      (``swing_prediction``)
2. oscillation controller, eqs. (3.21)-(3.27)  -> f^oscil         (``oscillation``)
3. position controller, eqs. (3.34)-(3.38)     -> f^des, F^thrust (``position``)
4. desired attitude, eqs. (3.39)-(3.41) and
   flatness feedforward, Appendix A            -> R^d, omega^Qdf  (``attitude``, ``flatness``)
5. attitude PID, eqs. (3.42)-(3.45)            -> m_Q^T           (``attitude``)
6. allocation and saturation, eq. (3.48)       -> motor RPM       (``allocation``)

Variants (sec. 3.4.2), identical gains and equations otherwise:

* ``"A"``: k^oscil = 0 (no swing feedback; the payload measurement is not needed);
* ``"B"``: no swing prediction, the at-rest reference (3.33) always;
* ``"C"``: the proposed controller (prediction while a maneuver is flown).

The controller's model of m^q, m^p and J^q is scaled by ``model_scale``
(0.9 in the thesis, sec. 3.4.3); the true values are never used.
"""
from __future__ import annotations

import math

import numpy as np

from companion.control.allocation import Allocator, normalized_thrust
from companion.control.attitude import AttitudePID, desired_attitude_scalar
from companion.control.flatness import flat_state
from companion.control.gains import ControllerGains
from companion.control.interface import ControlOutput, Measurement, Reference, finite_vector
from companion.control.oscillation import oscillation_force_scalar
from companion.control.position import PositionPID
from companion.control.hold_compensation import HoldCompensation
from companion.control.swing_prediction import SwingPredictor
from companion.frames import quat_to_rows
from companion.params import VehicleParams

VARIANTS = ("A", "B", "C")
_ZERO3 = (0.0, 0.0, 0.0)


class GeometricController:
    """Controller A, B or C of thesis sec. 3.3 / 3.4.2.

    Parameters
    ----------
    vehicle : VehicleParams
        True vehicle; the controller uses its masses and inertia times ``model_scale``,
        its mixer (eq. (3.48)), RPM limits, gravity and the pendulum model (3.20).
    gains : ControllerGains, optional
        Table 3.2 if None.
    variant : {"A", "B", "C"}
    model_scale : float, optional
        Factor on m^q, m^p, J^q inside the control law; None takes ``gains.model_scale``.
    rate_hz : float
        Nominal update rate (dt of the first step and the upper clamp of dt).
    swing_period_s, pendulum_length_m : float, optional
        T_d and l of the swing prediction; default: eq. (3.20) of ``vehicle``
        (match the shaper's design period).
    attitude_rate_hz : float, optional
        Run the attitude stage (5, 6) faster than the outer stages (1-4), as an
        autopilot's inner loop does: call :meth:`update` at this rate; the outer
        stages then run only every ``1 / rate_hz`` s (their result is held; the
        thrust of eq. (3.38) is re-projected on the current attitude) and
        ``reference`` may be None on the other calls. None: single rate.
    """

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains | None = None, variant: str = "C",
                 model_scale: float | None = 0.9, rate_hz: float = 100.0,
                 swing_period_s: float | None = None, pendulum_length_m: float | None = None,
                 attitude_rate_hz: float | None = None):
        variant = str(variant).upper()
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.vehicle = vehicle
        self.gains = gains if gains is not None else ControllerGains()
        self.variant = variant
        self.model_scale = float(self.gains.model_scale if model_scale is None else model_scale)
        if not self.model_scale > 0:
            raise ValueError(f"model_scale must be > 0, got {model_scale}")
        self.rate_hz = float(rate_hz)
        self.dt_nominal = 1.0 / self.rate_hz
        if attitude_rate_hz is not None and not attitude_rate_hz >= rate_hz:
            raise ValueError(f"attitude_rate_hz must be >= rate_hz ({rate_hz}), got {attitude_rate_hz}")
        self.attitude_rate_hz = float(attitude_rate_hz) if attitude_rate_hz is not None else self.rate_hz
        self.multirate = self.attitude_rate_hz > self.rate_hz * (1 + 1e-9)
        self.g = float(vehicle.gravity_m_s2)
        self.model_mass_kg = self.model_scale * (vehicle.quad_mass_kg + vehicle.payload_mass_kg)
        self.model_inertia_kg_m2 = tuple(self.model_scale * j for j in vehicle.quad_inertia_kg_m2)
        self.use_oscillation = variant != "A"        # switch 1: k^oscil = 0 for A
        self.use_prediction = variant == "C"         # switch 2: B always uses (3.33)
        self.position = PositionPID(self.gains, self.model_mass_kg, self.g,
                                    k_oscil=self.gains.k_oscil if self.use_oscillation else 0.0)
        self.attitude = AttitudePID(self.gains, self.model_inertia_kg_m2)
        self.allocator = Allocator(vehicle)
        self.predictor = SwingPredictor(
            pendulum_length_m if pendulum_length_m is not None else vehicle.pendulum_length_m,
            swing_period_s if swing_period_s is not None else vehicle.swing_period_s)
        # beyond the thesis: the measurement predicted to where the held command acts (gains [sampling])
        self.hold_compensation = (HoldCompensation(self.attitude_rate_hz, self.gains.hold_lead_s)
                                  if self.gains.hold_lead_s is not None else None)
        self._okp = tuple(self.gains.osc_kp_N)
        self._okd = tuple(self.gains.osc_kd_N_s)
        self._t_prev = None
        self._last = None
        self._t_outer = None
        self._outer = None

    # ------------------------------------------------------------------
    def reset(self, t_s: float = 0.0, measurement=None, reference=None) -> None:
        """Zero the integrators and the swing prediction; the next update starts fresh."""
        self.position.reset()
        self.attitude.reset()
        self.predictor.reset()
        if self.hold_compensation is not None:
            self.hold_compensation.reset()
        self._t_prev = None
        self._last = None
        self._t_outer = None
        self._outer = None

    def start_from_hover(self, thrust_N: float) -> bool:
        """Bumpless start at hover (after :meth:`reset`): the position integral of eq. (3.35) set so that,
        at zero position and velocity error, the thrust of eq. (3.38) on a level vehicle is ``thrust_N``:
        ``f^des_z = k^path K_i,z e_int,z - (m^p + m^q) g = -thrust_N`` (eqs. (3.34)-(3.36), NED, model masses).

        Used when the controller takes over a vehicle another controller hovers (PX4 at OFFBOARD,
        ``companion.mavlink.flight_handover``): its first command is that hover, not the model weight.
        Returns False (nothing set) without a vertical integral (``K_i,z`` or ``k^path`` zero)."""
        pos = self.position
        ki = pos.k_path * pos.ki[2]
        if not (ki > 0 and math.isfinite(thrust_N)):
            return False
        pos.e_int[2] = (pos.m * pos.g - float(thrust_N)) / ki
        return True

    def set_swing_model(self, swing_period_s: float, pendulum_length_m: float) -> None:
        """Give the swing prediction (3.28)-(3.33) a new T_d and l, e.g. an in-flight estimate that the
        next maneuver is shaped with (sec. 3.3.1.1: prediction and shaper share T_d). A prediction in
        progress restarts at the next maneuvering update."""
        self.predictor = SwingPredictor(float(pendulum_length_m), float(swing_period_s))

    def hover_output(self) -> ControlOutput:
        """Safe command used before any valid update: model weight, zero moment."""
        w = self.model_mass_kg * self.g
        rpm, f, m, sat = self.allocator.allocate(w, 0.0, 0.0, 0.0)
        return self._pack(rpm, f, m, sat, w, (0.0, 0.0, -w), _ZERO3, _ZERO3,
                          (1.0, 0.0, 0.0, 0.0), _ZERO3, _ZERO3, _ZERO3, 0.0, held=True)

    def _pack(self, rpm, f, m, sat, thrust_des, fdes, fosc, fpath, q, wff, rdp, vdp, ref_angle, held) -> ControlOutput:
        kt = self.allocator.kt
        return ControlOutput(
            rpm=np.array(rpm),
            thrust_N=float(f),
            moment_Nm=np.array(m),
            motor_thrust_N=np.array((kt * rpm[0] ** 2, kt * rpm[1] ** 2, kt * rpm[2] ** 2, kt * rpm[3] ** 2)),
            q_des=np.array(q),
            body_rate_des_rad_s=np.array(wff),
            thrust_normalized=normalized_thrust(float(thrust_des), self.vehicle),
            payload_ref_position=np.array(rdp),
            payload_ref_velocity=np.array(vdp),
            held=bool(held),
            saturated=bool(sat),
            diagnostics={"f_des_N": np.array(fdes), "f_oscil_N": np.array(fosc), "f_path_N": np.array(fpath),
                         "ref_swing_angle_deg": float(ref_angle)},
        )

    def _hold(self) -> ControlOutput:
        if self._last is None:
            return self.hover_output()
        return self._last.as_held()

    # ------------------------------------------------------------------
    def _outer_stages(self, t_s, measurement, reference, r, v):
        """Stages 1-4 of Fig. 3.2 (prediction, oscillation, position, feedforward), or None if invalid."""
        if self.use_oscillation:
            rp = finite_vector(measurement.payload_position, 3)
            vp = finite_vector(measurement.payload_velocity, 3)
            if rp is None or vp is None:
                return None
        if not isinstance(reference, Reference):
            raise TypeError(f"reference must be a companion.control.interface.Reference, got {type(reference).__name__}")
        vecs = reference.vectors()
        if vecs is None or not reference.yaws_finite():
            return None
        rd, vd, ad, jd, sd = vecs
        yaw, yaw_rate, yaw_acc = reference.yaw_rad, reference.yaw_rate_rad_s, reference.yaw_acc_rad_s2
        maneuvering = reference.maneuvering
        if self._t_outer is None:
            dt = self.dt_nominal
        else:
            dt = min(max(t_s - self._t_outer, 0.0), 5.0 * self.dt_nominal)

        # 1. swing prediction (3.28)-(3.33)
        pred = self.predictor
        if self.use_prediction:
            rdp, vdp = pred.update(t_s, rd, vd, ad, maneuvering)
            ref_angle = pred.swing_angle_deg
        else:
            rdp, vdp = pred.at_rest(rd, vd)
            ref_angle = 0.0

        # 2. oscillation controller (3.21)-(3.27)
        if self.use_oscillation:
            c = (rp[0] - r[0], rp[1] - r[1], rp[2] - r[2])
            cdot = (vp[0] - v[0], vp[1] - v[1], vp[2] - v[2])
            cd = (rdp[0] - rd[0], rdp[1] - rd[1], rdp[2] - rd[2])
            cddot = (vdp[0] - vd[0], vdp[1] - vd[1], vdp[2] - vd[2])
            try:
                fosc = oscillation_force_scalar(c, cdot, cd, cddot, self._okp, self._okd)
            except ValueError:
                return None
        else:
            fosc = _ZERO3

        # 3. position controller (3.34)-(3.37)
        fdes, fpath = self.position.update_scalar(dt, r, v, rd, vd, ad, fosc)
        if not all(math.isfinite(x) for x in fdes):
            return None

        # 4. flatness feedforward (Appendix A)
        try:
            _, _, _, wff, wdff = flat_state(ad[0], ad[1], ad[2], jd[0], jd[1], jd[2], sd[0], sd[1], sd[2],
                                            yaw, yaw_rate, yaw_acc, self.g)
        except ValueError:
            wff, wdff = _ZERO3, _ZERO3
        return fdes, fosc, fpath, rdp, vdp, ref_angle, yaw, wff, wdff

    def update(self, t_s: float, measurement, reference: Reference | None) -> ControlOutput:
        """One control step (all stages of Fig. 3.2).

        Parameters
        ----------
        t_s : float
            Time [s]; the integrals use the time since the previous update.
        measurement : Measurement (or a mapping with its field names)
            ``quad_position``, ``quad_velocity`` (NED, m, m/s), ``quad_quaternion``
            (w, x, y, z body-to-NED), ``quad_body_rate`` (rad/s, FRD),
            ``payload_position``, ``payload_velocity`` (m, m/s).
        reference : Reference
            May be None on the calls between outer ticks of a multirate controller.

        Returns
        -------
        ControlOutput
            ``rpm``, ``thrust_N``, ``moment_Nm`` (achieved after saturation),
            ``q_des``, ``body_rate_des_rad_s`` (omega^Qdf), ``thrust_normalized``
            (of F^thrust, eq. (3.38)), ``payload_ref_position``/``velocity``,
            ``held`` (True: invalid input, the last safe command is repeated),
            ``saturated``; ``diagnostics``: ``f_des_N``, ``f_oscil_N`` (= k^oscil f^oscil),
            ``f_path_N`` (= k^path f^path) [N], ``ref_swing_angle_deg``.
        """
        t_s = float(t_s)
        measurement = Measurement.of(measurement)
        if self.hold_compensation is not None and math.isfinite(t_s):
            measurement = self.hold_compensation(t_s, measurement)
        r = finite_vector(measurement.quad_position, 3)
        v = finite_vector(measurement.quad_velocity, 3)
        q = finite_vector(measurement.quad_quaternion, 4)
        w = finite_vector(measurement.quad_body_rate, 3)
        if r is None or v is None or q is None or w is None or not math.isfinite(t_s):
            return self._hold()
        qn = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if not qn > 0.5:
            return self._hold()
        qw, qx, qy, qz = q[0] / qn, q[1] / qn, q[2] / qn, q[3] / qn
        R = quat_to_rows(qw, qx, qy, qz)
        outer_due = (self._outer is None or not self.multirate
                     or t_s >= self._t_outer + self.dt_nominal - 1e-9)
        if outer_due:
            res = self._outer_stages(t_s, measurement, reference, r, v)
            if res is None:
                return self._hold()
            self._outer = res
            self._t_outer = t_s
        fdes, fosc, fpath, rdp, vdp, ref_angle, yaw, wff, wdff = self._outer
        thrust = -(fdes[0] * R[0][2] + fdes[1] * R[1][2] + fdes[2] * R[2][2])   # (3.38)

        # 4. desired attitude (3.39)-(3.41)
        qdes, Rd = desired_attitude_scalar(fdes[0], fdes[1], fdes[2], yaw)

        # 5. attitude PID (3.42)-(3.45)
        if self._t_prev is None:
            dt = 1.0 / self.attitude_rate_hz
        else:
            dt = min(max(t_s - self._t_prev, 0.0), 5.0 * self.dt_nominal)
        m, _ = self.attitude.update_rows(dt, R, w, Rd, wff, wdff)

        # 6. allocation and saturation (3.48), sec. 3.3.4
        rpm, f_ach, m_ach, sat = self.allocator.allocate(thrust, m[0], m[1], m[2])
        if not (math.isfinite(f_ach) and all(math.isfinite(x) for x in m_ach)):
            return self._hold()

        self._t_prev = t_s
        kp, ko = self.position.k_path, self.position.k_oscil
        out = self._pack(rpm, f_ach, m_ach, sat, thrust, fdes, (ko * fosc[0], ko * fosc[1], ko * fosc[2]),
                         (kp * fpath[0], kp * fpath[1], kp * fpath[2]), qdes, wff, rdp, vdp, ref_angle,
                         held=False)
        self._last = out
        return out
