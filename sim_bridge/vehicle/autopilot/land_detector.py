"""PX4's multicopter land detector (``src/modules/land_detector/MulticopterLandDetector.cpp``), no I/O.

Three states, each a hysteresis of LNDMC_TRIG_TIME / 3 on its condition (our
code from PX4's facts):

1. *ground contact*: collective thrust below 30 % of the range between
   MPC_THR_MIN and MPC_THR_HOVER, no vertical movement (|v_z| <=
   LNDMC_Z_VEL_MAX, x2.5 once maybe-landed), no horizontal movement (|v_xy|
   <= LNDMC_XY_VEL_MAX) and, in climb-rate-controlled modes, a descent
   commanded;
2. *maybe landed*: ground contact, thrust below 10 % of that range and no
   rotation (|omega_xy| <= LNDMC_ROT_MAX, x2.5 once maybe-landed);
3. *landed*: maybe landed for the hysteresis time.

Not armed counts as landed (as PX4). Freefall (specific force < 2 m/s^2)
blocks maybe-landed.
"""
from __future__ import annotations

import math

import numpy as np

#: vertical velocity setpoint [m/s] above which PX4 counts the vehicle as descending (DESCENT_TRAJECTORY_VZ_THRESHOLD)
DESCENT_VZ_THRESHOLD_M_S = 0.3


class _Hysteresis:
    """True only after the condition held for ``delay`` seconds; false at once."""

    def __init__(self):
        self.state = False
        self._since: float | None = None

    def update(self, cond: bool, t_s: float, delay: float) -> bool:
        if not cond:
            self.state, self._since = False, None
        else:
            if self._since is None:
                self._since = t_s
            if t_s - self._since >= delay - 1e-9:
                self.state = True
        return self.state

    def force(self, value: bool) -> None:
        self.state, self._since = value, None


class LandDetector:
    """Ground contact, maybe landed, landed (see module docstring)."""

    def __init__(self):
        self.ground_contact = _Hysteresis()
        self.maybe_landed = _Hysteresis()
        self.landed = _Hysteresis()

    def reset(self, landed: bool) -> None:
        for h in (self.ground_contact, self.maybe_landed, self.landed):
            h.force(landed)

    def update(self, t_s: float, params, armed: bool, thrust: float, velocity, body_rate, specific_force,
               descending: bool, climb_rate_control: bool = True) -> bool:
        """One step; returns the landed state.

        ``thrust`` is the normalised collective thrust command; ``descending``
        whether the vertical velocity setpoint asks for a descent.
        """
        if not armed:
            self.reset(True)
            return True
        trig = params["LNDMC_TRIG_TIME"] / 3.0
        thr_min, hover = params["MPC_THR_MIN"], params["MPC_THR_HOVER"]
        v = np.asarray(velocity, dtype=float)
        vz_max = params["LNDMC_Z_VEL_MAX"] * (2.5 if self.maybe_landed.state else 1.0)
        vertical = abs(float(v[2])) > vz_max
        horizontal = math.hypot(float(v[0]), float(v[1])) > params["LNDMC_XY_VEL_MAX"]
        low_thrust = thrust <= thr_min + (hover - thr_min) * 0.3
        contact = low_thrust and not vertical and not horizontal
        if climb_rate_control and not self.maybe_landed.state and not self.landed.state:
            contact = contact and descending
        self.ground_contact.update(contact, t_s, trig)
        rot_max = math.radians(params["LNDMC_ROT_MAX"]) * (2.5 if self.maybe_landed.state else 1.0)
        w = np.asarray(body_rate, dtype=float)
        freefall = float(np.linalg.norm(specific_force)) < 2.0
        maybe = (thrust <= thr_min + (hover - thr_min) * 0.1 and not freefall
                 and math.hypot(float(w[0]), float(w[1])) <= rot_max and self.ground_contact.state)
        self.maybe_landed.update(maybe, t_s, trig)
        return self.landed.update(self.maybe_landed.state, t_s, trig)
