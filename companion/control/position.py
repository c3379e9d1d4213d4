"""Position controller, eqs. (3.34)-(3.38).

    f^des  = k^path f^path + k^oscil f^oscil + f^weight + f^acc          (3.34)
    f^path = K_p (r^dq - r^q) + K_d (v^dq - v^q) + K_i int (r^dq - r^q)   (3.35)
    f^weight = -(m^p + m^q) g,  f^acc = (m^p + m^q) a^dq                  (3.36)-(3.37)
    F^thrust = f^des . h_hat,   h_hat = -R_IQ e3                          (3.38)

The masses are the controller's *model* masses (the true ones times the model
scale, 0.9 in the thesis). NED: ``g = [0, 0, g]``, so f^weight points up.
"""
from __future__ import annotations

import numpy as np


class PositionPID:
    """Position stage of eqs. (3.34)-(3.38) with its integral state.

    Parameters
    ----------
    gains : ControllerGains
        Uses ``k_path``, ``pos_kp_N_per_m``, ``pos_kd_N_s_per_m``, ``pos_ki_N_per_m_s``.
    model_total_mass_kg : float
        Controller's model of m^q + m^p [kg] (already scaled).
    g : float
        Gravity [m/s^2].
    k_oscil : float
        Weight of f^oscil in eq. (3.34) (0 for Controller A).
    """

    __slots__ = ("kp", "kd", "ki", "k_path", "k_oscil", "m", "g", "e_int")

    def __init__(self, gains, model_total_mass_kg: float, g: float, k_oscil: float | None = None):
        self.kp = tuple(gains.pos_kp_N_per_m)
        self.kd = tuple(gains.pos_kd_N_s_per_m)
        self.ki = tuple(gains.pos_ki_N_per_m_s)
        self.k_path = float(gains.k_path)
        self.k_oscil = float(gains.k_oscil if k_oscil is None else k_oscil)
        self.m = float(model_total_mass_kg)
        self.g = float(g)
        self.e_int = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Zero the position integral of eq. (3.35)."""
        self.e_int = [0.0, 0.0, 0.0]

    def update_scalar(self, dt, r, v, rd, vd, ad, f_oscil, integrate=True):
        """Scalar core: 3-sequences in, (f_des, f_path) tuples out. Integrates (3.35) over dt."""
        ei = self.e_int
        fp = [0.0, 0.0, 0.0]
        for k in range(3):
            ep = rd[k] - r[k]
            if integrate:
                ei[k] += dt * ep
            fp[k] = self.kp[k] * ep + self.kd[k] * (vd[k] - v[k]) + self.ki[k] * ei[k]
        m, kpa, kos = self.m, self.k_path, self.k_oscil
        fd = (kpa * fp[0] + kos * f_oscil[0] + m * ad[0],
              kpa * fp[1] + kos * f_oscil[1] + m * ad[1],
              kpa * fp[2] + kos * f_oscil[2] - m * self.g + m * ad[2])
        return fd, (fp[0], fp[1], fp[2])

    def update(self, dt, position, velocity, ref_position, ref_velocity, ref_acceleration,
               f_oscil=(0.0, 0.0, 0.0)):
        """One step of eqs. (3.34)-(3.35).

        Parameters
        ----------
        dt : float
            Time step of the integral [s].
        position, velocity : array_like (3,)
            Measured r^q [m], v^q [m/s].
        ref_position, ref_velocity, ref_acceleration : array_like (3,)
            r^dq, v^dq, a^dq.
        f_oscil : array_like (3,)
            Oscillation force of eq. (3.21) [N].

        Returns
        -------
        f_des : ndarray (3,), f_path : ndarray (3,)   [N], F_I
        """
        fd, fp = self.update_scalar(float(dt), *(np.ravel(a).tolist() for a in
                                                 (position, velocity, ref_position, ref_velocity,
                                                  ref_acceleration, f_oscil)))
        return np.array(fd), np.array(fp)


def thrust_magnitude(f_des, R) -> float:
    """F^thrust = f^des . h_hat with h_hat = -R_IQ e3, eq. (3.38) [N]."""
    R = np.asarray(R, dtype=float)
    return float(-np.dot(np.ravel(f_des), R[:, 2]))
