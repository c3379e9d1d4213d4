"""Run histories of the plant: named columns with units, written as CSV.

:class:`HistoryRecorder` appends one row per :meth:`HistoryRecorder.record`
call into growing arrays. Plant columns (in this order)::

    t_s
    quad_x_m quad_y_m quad_z_m  quad_vx_m_s quad_vy_m_s quad_vz_m_s
    quad_qw quad_qx quad_qy quad_qz  quad_p_rad_s quad_q_rad_s quad_r_rad_s
    payload_x_m ... payload_vx_m_s ... payload_qw ... payload_p_rad_s ...
    cable_tension_N [cable_2_tension_N ...]   (eq. (3.9))
    swing_angle_deg                            (eq. (3.49))
    motor_rpm_0 .. motor_rpm_3                 (actual rotor speeds)
    motor_thrust_0_N .. motor_thrust_3_N       (eq. (3.46))

followed by the ``extra`` keys in the order first seen. A scalar extra is one
column named as given; an array extra of length n becomes n columns: the key
formatted with ``{i}`` if it contains it (``"rpm_cmd_{i}"`` -> ``rpm_cmd_0``..),
else ``key_0``..``key_{n-1}``. Keys first seen after some rows are back-filled
with NaN; keys missing from a row get NaN.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from companion.flightlog import write_history_csv

_BODY = ("quad", "payload")


def plant_column_names(n_cables: int) -> list[str]:
    """Names of the plant columns for ``n_cables`` cables (module docstring)."""
    names = ["t_s"]
    for b in _BODY:
        names += [f"{b}_x_m", f"{b}_y_m", f"{b}_z_m", f"{b}_vx_m_s", f"{b}_vy_m_s", f"{b}_vz_m_s",
                  f"{b}_qw", f"{b}_qx", f"{b}_qy", f"{b}_qz", f"{b}_p_rad_s", f"{b}_q_rad_s", f"{b}_r_rad_s"]
    names += ["cable_tension_N"] + [f"cable_{i + 1}_tension_N" for i in range(1, n_cables)]
    names += ["swing_angle_deg"]
    names += [f"motor_rpm_{i}" for i in range(4)] + [f"motor_thrust_{i}_N" for i in range(4)]
    return names


# state-vector indices of the plant columns after t_s (layout of sim_bridge.plant)
_STATE_COLS = np.r_[0:3, 3:6, 18:22, 12:15, 6:9, 9:12, 22:26, 15:18]


class HistoryRecorder:
    """Collect a run's history row by row.

    Parameters
    ----------
    capacity : int
        Initial number of rows allocated (doubles when full).
    """

    def __init__(self, capacity: int = 4096):
        self._cap = max(16, int(capacity))
        self._n = 0
        self._plant_names: list[str] | None = None
        self._plant: np.ndarray | None = None
        self._extra: dict[str, np.ndarray] = {}
        self._n_cables = 0

    def __len__(self) -> int:
        return self._n

    def _grow(self) -> None:
        self._cap *= 2
        grown = np.full((self._cap, self._plant.shape[1]), np.nan)
        grown[:self._n] = self._plant[:self._n]
        self._plant = grown
        for k, a in self._extra.items():
            b = np.full(self._cap, np.nan)
            b[:len(a)] = a
            self._extra[k] = b

    def _extra_column(self, name: str) -> np.ndarray:
        a = self._extra.get(name)
        if a is None:
            if name in (self._plant_names or ()):
                raise ValueError(f"extra key {name!r} collides with a plant column")
            a = self._extra[name] = np.full(self._cap, np.nan)
        return a

    def record(self, t_s: float, plant, extra: Mapping[str, Any] | None = None) -> None:
        """Append a row: the plant's state and outputs at time ``t_s`` [s] plus ``extra`` values."""
        if self._plant is None:
            self._n_cables = plant.n_cables
            self._plant_names = plant_column_names(self._n_cables)
            self._plant = np.full((self._cap, len(self._plant_names)), np.nan)
        elif plant.n_cables != self._n_cables:
            raise ValueError("record: plant cable count changed during the history")
        if self._n == self._cap:
            self._grow()
        row = self._plant[self._n]
        row[0] = t_s
        x = plant._x
        row[1:27] = x[_STATE_COLS]
        d = plant.diagnostics()        # [swing, thrust x4, tensions (N), lengths (N)]
        nc = self._n_cables
        row[27:27 + nc] = d[5:5 + nc]
        row[27 + nc] = d[0]
        row[28 + nc:32 + nc] = x[26:30]
        row[32 + nc:36 + nc] = d[1:5]
        if extra:
            i = self._n
            for key, value in extra.items():
                if np.ndim(value) == 0:
                    self._extra_column(key)[i] = float(value)
                    continue
                vals = np.asarray(value, dtype=float).ravel()
                for j, v in enumerate(vals):
                    name = key.format(i=j) if "{i}" in key else f"{key}_{j}"
                    self._extra_column(name)[i] = v
        self._n += 1

    def columns(self) -> dict[str, np.ndarray]:
        """``name -> 1-D array`` of the recorded rows (copies), plant columns first."""
        if self._plant is None:
            return {}
        n = self._n
        out = {name: self._plant[:n, j].copy() for j, name in enumerate(self._plant_names)}
        for k, a in self._extra.items():
            out[k] = a[:n].copy()
        return out

    def write(self, path: str | Path) -> Path:
        """Write the history as CSV with a header row (``companion.flightlog.write_history_csv``)."""
        if self._plant is None:
            raise ValueError("write: nothing recorded")
        return write_history_csv(path, self.columns())
