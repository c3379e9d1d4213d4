"""PX4's multicopter rate controller (``src/lib/rate_control``) and control allocation, no I/O.

Rate control, as ``RateControl::update``: ``torque = K (P e + I int e - D
dw/dt) + FF w_sp`` per axis (MC_*RATE_K scales P, I, D as mc_rate_control
does), the integrator frozen while the allocation saturates in that direction,
attenuated for large errors (``1 - (e / 400 deg/s)^2``) and limited to
MC_*R_INT_LIM; no integration while landed.

Control allocation, as ``ControlAllocationPseudoInverse`` with the
multirotor effectiveness: the mix matrix is the inverse of the effectiveness
of the four normalised motor thrusts ``u_i`` on (roll, pitch, yaw torque,
collective thrust), normalised as PX4 does (roll and pitch columns to norm
sqrt(n/2) per unit, yaw to a maximum of 1, thrust so that u_i = thrust), so
that a normalised torque of 1 is what PX4's gains expect. Saturation is
resolved in PX4's priority order (roll/pitch and thrust before yaw): thrust is
shifted to fit roll and pitch, roll and pitch are scaled only if they alone do
not fit, then yaw is reduced to fit, and the result is clipped to [0, 1].

The motor model is that of ``companion.mavlink.output_mapping``: motor
thrust ``f_i = f_min + u_i (f_max - f_min)`` (idle to full, eq. (5.11)), so
the collective thrust of ``u_i = t`` is exactly SET_ATTITUDE_TARGET's
normalised thrust ``t``; the speed is ``Omega_i = sqrt(f_i / k_t)`` (eq. (3.46)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control.allocation import mixer_matrix
from companion.params import VehicleParams


@dataclass(frozen=True)
class RateGains:
    p: tuple[float, float, float] = (0.15, 0.15, 0.2)        # MC_*RATE_P
    i: tuple[float, float, float] = (0.2, 0.2, 0.1)          # MC_*RATE_I
    d: tuple[float, float, float] = (0.003, 0.003, 0.0)      # MC_*RATE_D
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)         # MC_*RATE_FF
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)          # MC_*RATE_K
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)    # MC_RR/PR/YR_INT_LIM

    @classmethod
    def from_params(cls, p) -> "RateGains":
        axes = ("ROLL", "PITCH", "YAW")
        return cls(tuple(p[f"MC_{a}RATE_P"] for a in axes), tuple(p[f"MC_{a}RATE_I"] for a in axes),
                   tuple(p[f"MC_{a}RATE_D"] for a in axes), tuple(p[f"MC_{a}RATE_FF"] for a in axes),
                   tuple(p[f"MC_{a}RATE_K"] for a in axes),
                   (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]))


class RateControl:
    """Body-rate PID with PX4's integrator rules; the integrator is the state."""

    def __init__(self):
        self.rate_int = np.zeros(3)
        self.sat_pos = np.zeros(3, dtype=bool)
        self.sat_neg = np.zeros(3, dtype=bool)

    def reset(self) -> None:
        self.rate_int[:] = 0.0

    def update(self, gains: RateGains, rate, rate_sp, angular_accel, dt: float, landed: bool) -> np.ndarray:
        """Normalised torque setpoint (3,) for body rates ``rate`` [rad/s] and setpoint ``rate_sp``."""
        k = np.asarray(gains.k)
        kp, ki, kd = k * np.asarray(gains.p), k * np.asarray(gains.i), k * np.asarray(gains.d)
        err = np.asarray(rate_sp, dtype=float) - np.asarray(rate, dtype=float)
        torque = kp * err + self.rate_int - kd * np.asarray(angular_accel, dtype=float) \
            + np.asarray(gains.ff) * np.asarray(rate_sp, dtype=float)
        if not landed:
            e = err.copy()
            e = np.where(self.sat_pos, np.minimum(e, 0.0), e)
            e = np.where(self.sat_neg, np.maximum(e, 0.0), e)
            i_factor = np.maximum(0.0, 1.0 - (e / math.radians(400.0)) ** 2)
            new = self.rate_int + i_factor * ki * e * dt
            lim = np.asarray(gains.int_lim)
            ok = np.isfinite(new)
            self.rate_int = np.where(ok, np.clip(new, -lim, lim), self.rate_int)
        return torque


class Allocation:
    """PX4-style normalised pseudo-inverse allocation for one vehicle (see module docstring)."""

    def __init__(self, vehicle: VehicleParams):
        self.vehicle = vehicle
        kt = vehicle.k_t_N_per_rpm2
        self.f_min = kt * vehicle.rpm_min ** 2
        self.f_max = kt * vehicle.rpm_max ** 2
        df = self.f_max - self.f_min
        m = mixer_matrix(vehicle) / kt * df          # rows thrust, mx, my, mz per unit u_i (eq. (3.48))
        eff = np.vstack((m[1], m[2], m[3], m[0]))     # axes: roll, pitch, yaw torque, thrust
        mix = np.linalg.inv(eff)                      # columns: roll, pitch, yaw, thrust
        n = mix.shape[0]
        rp = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
        mix[:, 0] /= rp
        mix[:, 1] /= rp
        mix[:, 2] /= float(np.max(mix[:, 2]))
        mix[:, 3] /= float(np.mean(np.abs(mix[:, 3])))
        mix[np.abs(mix) < 1e-3] = 0.0
        self.mix = mix
        #: physical torque of a normalised torque of 1 [N m] per axis (for docs and tests)
        self.torque_scale_Nm = np.array([abs(float(eff[i] @ mix[:, i])) for i in range(3)])

    def allocate(self, torque, thrust: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Normalised motor thrusts u (4,) in [0, 1] and per-axis saturation flags (positive, negative)."""
        tau = np.asarray(torque, dtype=float)
        mix = self.mix
        sat_pos = np.zeros(3, dtype=bool)
        sat_neg = np.zeros(3, dtype=bool)
        u_rp = mix[:, 0] * tau[0] + mix[:, 1] * tau[1]
        span = float(u_rp.max() - u_rp.min())
        if span > 1.0:                      # roll/pitch alone do not fit: scale them
            u_rp *= 1.0 / span
            for i in (0, 1):
                sat_pos[i] |= tau[i] > 0
                sat_neg[i] |= tau[i] < 0
        u = u_rp + thrust
        lo, hi = float(u.min()), float(u.max())
        if hi > 1.0:
            u -= hi - 1.0
        elif lo < 0.0:
            u -= lo
        # yaw last: reduce it until it fits
        du = mix[:, 2] * tau[2]
        k = 1.0
        for j in range(4):
            if du[j] > 0 and u[j] + du[j] > 1.0:
                k = min(k, max(0.0, (1.0 - u[j]) / du[j]))
            elif du[j] < 0 and u[j] + du[j] < 0.0:
                k = min(k, max(0.0, -u[j] / du[j]))
        if k < 1.0:
            sat_pos[2] |= tau[2] > 0
            sat_neg[2] |= tau[2] < 0
        u = np.clip(u + k * du, 0.0, 1.0)
        return u, sat_pos, sat_neg

    def rpm(self, u) -> np.ndarray:
        """Motor speeds [RPM] of normalised motor thrusts (idle..full, eq. (3.46))."""
        f = self.f_min + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (self.f_max - self.f_min)
        return np.sqrt(f / self.vehicle.k_t_N_per_rpm2)
