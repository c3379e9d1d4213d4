"""PX4's multicopter attitude controller (mc_att_control ``AttitudeControl``), no I/O.

Written from PX4-Autopilot's ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``
(facts and equations; our own code), the quaternion P law of Brescianini,
Hehn and D'Andrea (2013) as PX4 v1.13 implements it (the reference model that
later versions put in front, MC_REF_*, is not emulated):

* the *reduced* desired attitude tilts the current thrust axis onto the
  desired one by the shortest rotation; the remaining yaw rotation is scaled
  by MC_YAW_WEIGHT (yaw is deprioritised: a multicopter has little yaw
  authority);
* ``rate_sp = P .* 2 Im(q^-1 q_d)`` (the sine-of-half-angle attitude error)
  with ``P = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT)``;
* the yaw-rate feed-forward is the world z axis in body frame times the
  yawspeed setpoint; each axis is limited to MC_*RATE_MAX.

Quaternions are (w, x, y, z) body-to-NED (``companion.frames``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.frames import quat_conjugate, quat_multiply, quat_to_rotation


@dataclass(frozen=True)
class AttitudeGains:
    p: tuple[float, float, float] = (4.0, 4.0, 2.8)            # MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    yaw_weight: float = 0.4                                     # MC_YAW_WEIGHT
    rate_max_rad_s: tuple[float, float, float] = (math.radians(220.0), math.radians(220.0), math.radians(200.0))

    @classmethod
    def from_params(cls, p) -> "AttitudeGains":
        return cls((p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]), p["MC_YAW_WEIGHT"],
                   tuple(math.radians(p[n]) for n in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")))


def quat_between(v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
    """Shortest rotation (w, x, y, z) taking direction ``v1`` to ``v2`` (matrix::Quaternion(v1, v2))."""
    cr = np.cross(v1, v2)
    dt = float(v1 @ v2)
    if np.linalg.norm(cr) < 1e-6 and dt < 0.0:
        # opposite: 180 deg about any axis orthogonal to v1
        axis = np.cross(v1, [1.0, 0.0, 0.0]) if abs(v1[0]) < 0.9 else np.cross(v1, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([dt + math.sqrt(float(v1 @ v1) * float(v2 @ v2)), *cr])
    return q / np.linalg.norm(q)


def _canonical(q: np.ndarray) -> np.ndarray:
    return -q if q[0] < 0.0 else q


def attitude_rate_setpoint(q, q_d, gains: AttitudeGains, yawspeed_rad_s: float = 0.0) -> np.ndarray:
    """Body rate setpoint [rad/s] (3,) of the attitude law for attitude ``q`` and setpoint ``q_d``."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    qd = np.asarray(q_d, dtype=float)
    qd = qd / np.linalg.norm(qd)
    e_z = quat_to_rotation(q)[:, 2]
    e_z_d = quat_to_rotation(qd)[:, 2]
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = quat_multiply(qd_red, q)
    qd_dyaw = _canonical(quat_multiply(quat_conjugate(qd_red), qd))
    w0 = min(max(qd_dyaw[0], -1.0), 1.0)
    w3 = min(max(qd_dyaw[3], -1.0), 1.0)
    yw = min(max(gains.yaw_weight, 0.0), 1.0)
    qd_mix = quat_multiply(qd_red, np.array([math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3))]))
    qe = _canonical(quat_multiply(quat_conjugate(q), qd_mix))
    eq = 2.0 * qe[1:4]
    p = np.array(gains.p, dtype=float)
    if yw > 1e-4:
        p[2] /= yw
    rate_sp = eq * p
    if math.isfinite(yawspeed_rad_s):
        rate_sp = rate_sp + quat_to_rotation(q).T[:, 2] * yawspeed_rad_s   # world z in the body frame
    lim = np.asarray(gains.rate_max_rad_s)
    return np.clip(rate_sp, -lim, lim)
