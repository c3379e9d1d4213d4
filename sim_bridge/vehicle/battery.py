"""The simulated vehicle's flight battery (BATTERY_STATUS, SYS_STATUS voltage/current).

Pure models, no I/O, told each tick what they need:

* :class:`SitlBattery` (SIM_BAT_ENABLE 1, PX4's default): PX4 SITL's ``battery_simulator``, so that
  a client sees on ``serve`` the pack it sees on PX4 SITL: while armed the charge falls linearly,
  1 per SIM_BAT_DRAIN seconds, never below SIM_BAT_MIN_PCT; full again when disarmed; the cell
  voltage interpolated between BAT1_V_EMPTY and BAT1_V_CHARGED, BAT1_N_CELLS cells, no current
  sensor (-1). With PX4's defaults (60 s, 50 %) the pack is at half after 30 s armed and stays there.
* :class:`Battery` (SIM_BAT_ENABLE 0): a physical 3S 2250 mAh pack drained by the rotors' power,
  eq. (5.12) (thesis sec. 5.2).
"""
from __future__ import annotations

import math

import numpy as np

from companion.params import VehicleParams


class SitlBattery:
    """PX4 SITL's simulated pack (module docstring); the same reading interface as :class:`Battery`."""

    def __init__(self):
        self.fraction = 1.0
        self.current_a = -1.0              # PX4 SITL: no current sensor
        self.used_mah = -1.0
        self.cells = 4
        self._v_empty, self._v_charged = 3.6, 4.05

    @property
    def CELLS(self) -> int:                # the reading interface of Battery
        return self.cells

    @property
    def remaining(self) -> float:
        return self.fraction

    @property
    def voltage_v(self) -> float:
        return self.cells * (self._v_empty + (self._v_charged - self._v_empty) * self.fraction)

    def update(self, dt: float, armed: bool, params) -> None:
        self.cells = max(int(params["BAT1_N_CELLS"]), 1)
        self._v_empty, self._v_charged = float(params["BAT1_V_EMPTY"]), float(params["BAT1_V_CHARGED"])
        if not armed:
            self.fraction = 1.0
            return
        drain_s = float(params["SIM_BAT_DRAIN"])
        if drain_s > 0:
            self.fraction -= dt / drain_s
        self.fraction = max(self.fraction, float(params["SIM_BAT_MIN_PCT"]) / 100.0)


class Battery:
    """3S LiPo of 2250 mAh (thesis sec. 5.2) drained by the rotors' shaft power.

    Shaft power per rotor is ``k_q Omega^2 * Omega * 2 pi / 60`` (eq. (5.12));
    the electrical power assumes a combined motor+ESC efficiency of 0.6 (an
    assumption, not a thesis value). Cell voltage falls linearly from 4.2 V
    to 3.5 V with the charge used.
    """

    CELLS = 3
    CAPACITY_MAH = 2250.0
    EFFICIENCY = 0.6

    def __init__(self):
        self.used_mah = 0.0
        self.current_a = 0.0

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, 1.0 - self.used_mah / self.CAPACITY_MAH)

    @property
    def voltage_v(self) -> float:
        """Pack voltage [V]."""
        return self.CELLS * (3.5 + 0.7 * self.remaining)

    def update(self, dt: float, rpm: np.ndarray, vehicle: VehicleParams) -> None:
        """Drain the charge of ``dt`` seconds at motor speeds ``rpm`` [RPM], eq. (5.12)."""
        omega = np.asarray(rpm, dtype=float) * (2.0 * math.pi / 60.0)
        p_shaft = float(np.sum(vehicle.k_q_Nm_per_rpm2 * np.asarray(rpm) ** 2 * omega))
        self.current_a = p_shaft / self.EFFICIENCY / self.voltage_v
        self.used_mah += self.current_a * dt / 3.6
