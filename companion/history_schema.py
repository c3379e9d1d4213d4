"""The one history schema: column names (units in the names) of ``sim``, ``hitl`` and ``fly`` histories.

``slungload sim`` (``sim_bridge.sim.scenario.simulate`` with ``sim_bridge.sim.history.HistoryRecorder``)
and the offboard flight (``slungload fly`` / ``hitl``, ``companion.mavlink.flight``) write
history.csv files whose columns mean the same where they are named the same; every
name is made here. NED, FRD, SI; quaternions w, x, y, z body-to-NED.

Rigid-body groups (``BODIES``: ``quad``, ``payload``), in the order of
:func:`rigid_body_columns`::

    {body}_x_m {body}_y_m {body}_z_m            position
    {body}_vx_m_s ...                           velocity
    {body}_qw {body}_qx {body}_qy {body}_qz     attitude (eqs. (3.1)-(3.4))
    {body}_p_rad_s {body}_q_rad_s {body}_r_rad_s body rates (FRD)

Plant outputs: ``cable_tension_N`` (cable 1), ``cable_{k}_tension_N`` (k >= 2) (eq. (3.9)),
``swing_angle_deg`` (eq. (3.49)), ``motor_rpm_{i}``, ``motor_thrust_{i}_N`` (eq. (3.46)).
Reference: ``ref_x_m`` ..., ``ref_vx_m_s`` ..., ``ref_ax_m_s2`` ... (flight). Controller
command (:data:`CONTROL_COLUMNS`, from a ``ControlOutput``): ``rpm_cmd_{i}``, ``thrust_cmd_N``,
``moment_cmd_{i}_Nm``, ``f_des_{i}_N``, ``f_oscil_{i}_N`` (k^oscil f^oscil), ``f_path_{i}_N``
(k^path f^path), ``payload_ref_{i}_m`` (r^dp), ``saturated``, ``held``.
"""
from __future__ import annotations

import math
from typing import Sequence

BODIES = ("quad", "payload")
AXES = ("x", "y", "z")
N_MOTORS = 4


def position_columns(prefix: str) -> list[str]:
    return [f"{prefix}_{a}_m" for a in AXES]


def velocity_columns(prefix: str) -> list[str]:
    return [f"{prefix}_v{a}_m_s" for a in AXES]


def acceleration_columns(prefix: str) -> list[str]:
    return [f"{prefix}_a{a}_m_s2" for a in AXES]


def quaternion_columns(prefix: str) -> list[str]:
    return [f"{prefix}_q{c}" for c in "wxyz"]


def body_rate_columns(prefix: str) -> list[str]:
    return [f"{prefix}_{c}_rad_s" for c in "pqr"]


def rigid_body_columns(body: str) -> list[str]:
    """Position, velocity, quaternion, body rate of ``body`` (13 columns)."""
    return position_columns(body) + velocity_columns(body) + quaternion_columns(body) + body_rate_columns(body)


def indexed(template: str, n: int) -> list[str]:
    """``template.format(i)`` for i = 0..n-1 (``"rpm_cmd_{}"`` -> rpm_cmd_0 ...)."""
    return [template.format(i) for i in range(n)]


def cable_tension_columns(n_cables: int) -> list[str]:
    return ["cable_tension_N"] + [f"cable_{k}_tension_N" for k in range(2, n_cables + 1)]


def plant_columns(n_cables: int) -> list[str]:
    """The plant part of a ``sim`` history: time, both bodies, cable tensions, swing angle, motors."""
    return (["t_s"] + rigid_body_columns("quad") + rigid_body_columns("payload") + cable_tension_columns(n_cables)
            + ["swing_angle_deg"] + indexed("motor_rpm_{}", N_MOTORS) + indexed("motor_thrust_{}_N", N_MOTORS))


#: vector diagnostics of a ControlOutput and their column templates
CONTROL_DIAGNOSTIC_VECTORS = (("f_des_N", "f_des_{}_N"), ("f_oscil_N", "f_oscil_{}_N"), ("f_path_N", "f_path_{}_N"))

#: the controller-command columns, in the order of :func:`control_values`
CONTROL_COLUMNS = (indexed("rpm_cmd_{}", N_MOTORS) + ["thrust_cmd_N"] + indexed("moment_cmd_{}_Nm", 3)
                   + [c for _, t in CONTROL_DIAGNOSTIC_VECTORS for c in indexed(t, 3)]
                   + indexed("payload_ref_{}_m", 3) + ["saturated", "held"])

#: columns of a ``sim`` history after :func:`plant_columns`, in this order
SIM_EXTRA_COLUMNS = (position_columns("ref") + velocity_columns("ref") + ["xy_error_m", "ref_swing_angle_deg",
                                                                          "maneuvering"] + CONTROL_COLUMNS)


def sim_columns(n_cables: int) -> list[str]:
    """Every column of a ``slungload sim`` history."""
    return plant_columns(n_cables) + SIM_EXTRA_COLUMNS


#: columns of a flight (``fly`` / ``hitl``) history, in this order
FLIGHT_COLUMNS = (["t_s", "vehicle_t_s"] + rigid_body_columns("quad") + position_columns("payload")
                  + velocity_columns("payload") + ["swing_angle_deg", "swing_angle_est_deg"]
                  + position_columns("ref") + velocity_columns("ref") + acceleration_columns("ref") + ["xy_error_m"]
                  + position_columns("payload_est") + velocity_columns("payload_est")
                  + ["camera_ok", "true_payload_age_s", "maneuvering", "maneuver_index"]
                  + CONTROL_COLUMNS + ["ref_swing_angle_deg", "thrust_normalized"])


def control_values(out) -> list[float]:
    """The :data:`CONTROL_COLUMNS` values of a ``companion.control.interface.ControlOutput``
    (NaN for a diagnostic the controller does not report)."""
    diag = out.diagnostics
    vals = [float(v) for v in out.rpm] + [float(out.thrust_N)] + [float(v) for v in out.moment_Nm]
    for key, _ in CONTROL_DIAGNOSTIC_VECTORS:
        v = diag.get(key)
        vals += [float(c) for c in v] if v is not None else [math.nan] * 3
    vals += [float(v) for v in out.payload_ref_position]
    vals += [float(out.saturated), float(out.held)]
    return vals


def span(names: Sequence[str], first: str, n: int = 1) -> slice:
    """``slice`` of the ``n`` columns from ``first`` in ``names`` (for filling rows by position)."""
    i = list(names).index(first)
    return slice(i, i + n)
