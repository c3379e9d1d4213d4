"""Hold compensation: the measurement predicted to where the held command acts (beyond the thesis).

The thesis evaluated Controllers A-C continuously inside ode15s (sec. 3.4.4);
on a flight computer the law is sampled at ``f_c`` and its command held for
``dt = 1 / f_c`` (zero-order hold). The hold acts like a delay of ``dt / 2``,
and Table 3.2's lightly damped attitude loop, with the oscillation
controller's ``K_d^oscil`` velocity feedback (eqs. (3.21)-(3.25)) taking
more damping out of it as the cable shortens, loses enough damping at
100 Hz that C diverges at l0 = 0.4 m and m_p = 0.3 kg (docs/controllers.md).

This stage feeds the controller the state it would see ``tau`` later::

    p(t + tau) = p + v tau + a tau^2 / 2,    v(t + tau) = v + a tau           (quadrotor and payload)
    q(t + tau) = q (x) exp(1/2 (omega + alpha tau / 2) tau),    omega(t + tau) = omega + alpha tau

(eqs. (3.1)-(3.4) integrated over ``tau`` with the accelerations ``a``,
``alpha`` taken from the last two measurements), with
``tau = dt / 2 + lead_s``: half the hold cancels the hold's delay, and a small
lead (5 ms by default) restores the phase margin that Table 3.2's gains leave
at short cables. At 100 Hz and 250 Hz every row of Tables 3.3 and 3.4 is then
stable with Controller C (the thesis's 0.2 m row included) and every damping
time is within 1.2 % of the thesis's (docs/controllers.md, "Sampled loop").

Pure math, no I/O. The measurement is a ``companion.control.interface.Measurement`` (or a mapping with its fields).
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from companion.control.interface import Measurement
from companion.frames import quat_from_axis_angle, quat_multiply, quat_normalize

_PAIRS = (("quad_position", "quad_velocity"), ("payload_position", "payload_velocity"))


class HoldCompensation:
    """Predict each measurement ``tau = dt / 2 + lead_s`` ahead before the control law sees it.

    Parameters
    ----------
    rate_hz : float
        Rate at which the controller is sampled (its command is held for ``1 / rate_hz``).
    lead_s : float
        Extra prediction beyond half the hold [s], >= 0 (default 0.005).
    """

    def __init__(self, rate_hz: float, lead_s: float = 0.005):
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        if not (math.isfinite(lead_s) and lead_s >= 0.0):
            raise ValueError(f"lead_s must be >= 0, got {lead_s!r}")
        self.rate_hz = float(rate_hz)
        self.lead_s = float(lead_s)
        self.tau_s = 0.5 / self.rate_hz + self.lead_s
        self._prev_t: float | None = None
        self._prev: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        self._prev_t = None
        self._prev = {}

    def __call__(self, t_s: float, measurement: Any) -> Measurement:
        """The measurement with every finite state predicted ``tau_s`` ahead (a new one; the input is untouched).

        The first sample, a repeated time, and any state whose previous sample was
        missing or non-finite pass unchanged (no acceleration is known for them).
        """
        measurement = Measurement.of(measurement)
        out: dict[str, Any] = {}
        cur: dict[str, np.ndarray] = {}
        for key in Measurement.FIELDS:
            if getattr(measurement, key) is not None:
                v = np.asarray(getattr(measurement, key), dtype=float)
                if np.all(np.isfinite(v)):
                    cur[key] = v
        h = None if self._prev_t is None else float(t_s) - self._prev_t
        if h is not None and h > 0.0:
            tau = self.tau_s
            prev = self._prev
            for pos, vel in _PAIRS:
                if pos in cur and vel in cur and vel in prev:
                    acc = (cur[vel] - prev[vel]) / h
                    out[pos] = cur[pos] + cur[vel] * tau + 0.5 * acc * tau * tau
                    out[vel] = cur[vel] + acc * tau
            if "quad_body_rate" in cur and "quad_body_rate" in prev and "quad_quaternion" in cur:
                alpha = (cur["quad_body_rate"] - prev["quad_body_rate"]) / h
                mean_rate = cur["quad_body_rate"] + 0.5 * alpha * tau
                angle = float(np.linalg.norm(mean_rate)) * tau
                if angle > 1e-15:
                    dq = quat_from_axis_angle(mean_rate / np.linalg.norm(mean_rate), angle)
                    out["quad_quaternion"] = quat_normalize(quat_multiply(cur["quad_quaternion"], dq))
                out["quad_body_rate"] = cur["quad_body_rate"] + alpha * tau
        if h is None or h > 0.0:
            self._prev_t = float(t_s)
            self._prev = cur
        return replace(measurement, **out)
