"""Thrust allocation: the motor mixing of eq. (3.48) (thesis Fig. 3.4).

Motor numbering and spin directions (Fig. 3.4, NED/FRD body frame): motors 0
and 1 spin counter-clockwise, 2 and 3 clockwise; each sits ``a`` from the body
x and y axes.
"""
from __future__ import annotations

import numpy as np

from companion.params import VehicleParams


def mixer_matrix(vehicle: VehicleParams) -> np.ndarray:
    """4x4 map of eq. (3.48): ``[F_thrust, m_x, m_y, m_z] = M @ Omega^2``.

    Parameters
    ----------
    vehicle : VehicleParams
        Supplies ``k_t`` [N/RPM^2], ``k_q`` [N m/RPM^2] and arm length ``a`` [m].

    Returns
    -------
    ndarray, shape (4, 4)
        Rows: total thrust [N] (along -z_Q), body moments about x, y, z [N m];
        columns: squared speeds of motors 0..3 [RPM^2].
    """
    kt, kq, a = vehicle.k_t_N_per_rpm2, vehicle.k_q_Nm_per_rpm2, vehicle.arm_length_m
    return np.array([
        [kt, kt, kt, kt],
        [-kt * a, kt * a, kt * a, -kt * a],
        [kt * a, -kt * a, kt * a, -kt * a],
        [kq, kq, -kq, -kq],
    ])
