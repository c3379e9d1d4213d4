"""The simulated vehicle's flight battery (BATTERY_STATUS, SYS_STATUS voltage/current).

Pure model, no I/O: :class:`Battery` is told the motor speeds each tick.
"""
from __future__ import annotations

import math

import numpy as np

from companion.params import VehicleParams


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
