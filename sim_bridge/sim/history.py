"""Run histories of the plant: the columns of ``companion.history_schema``, written as CSV.

:class:`HistoryRecorder` appends one row per :meth:`HistoryRecorder.record`
call into growing arrays. Plant columns first (``history_schema.plant_columns``:
time, both bodies' states, cable tensions (eq. (3.9)), swing angle (eq. (3.49)),
actual rotor speeds and thrusts (eq. (3.46))), taken from the plant's state vector
through its own layout constants (``sim_bridge.plant.dynamics.RQ`` ...), then the ``extra``
keys in the order first seen. A scalar extra is one column named as given; an
array extra of length n becomes n columns: the key formatted with ``{i}`` if it
contains it (``"rpm_cmd_{i}"`` -> ``rpm_cmd_0``..), else ``key_0``..``key_{n-1}``.
Keys first seen after some rows are back-filled with NaN; keys missing from a row
get NaN.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numba import njit

from companion.flightlog import write_history_csv
from companion.history_schema import BODIES, plant_columns
from sim_bridge.plant.dynamics import OM, QP, QQ, RP, RQ, VP, VQ, WP, WQ, diagnostics_into

#: state-vector layout of each body in sim_bridge.plant.dynamics: (position, velocity, quaternion, body rate) offsets
_LAYOUT = {"quad": (RQ, VQ, QQ, WQ), "payload": (RP, VP, QP, WP)}
#: state-vector indices of the rigid-body columns (history_schema.rigid_body_columns order)
_STATE_COLS = np.concatenate([np.r_[r:r + 3, v:v + 3, q:q + 4, w:w + 3]
                              for r, v, q, w in (_LAYOUT[b] for b in BODIES)])
#: rotor speeds in the state vector
_MOTOR_COLS = np.r_[OM:OM + 4]


@njit(cache=True)
def fill_plant_row(t_s, x, p, u, n_cables, diag, row):
    """The plant columns of one row (``history_schema.plant_columns`` order) from the plant's arrays:
    time, ``x[_STATE_COLS]``, tensions, swing angle (``Plant.diagnostics``), rotor speeds, thrusts."""
    row[0] = t_s
    ns = _STATE_COLS.shape[0]
    for i in range(ns):
        row[1 + i] = x[_STATE_COLS[i]]
    diagnostics_into(x, p, u, diag)    # [swing, thrust x4, tensions (N), lengths (N)]
    j = 1 + ns
    for c in range(n_cables):
        row[j + c] = diag[5 + c]
    row[j + n_cables] = diag[0]
    for i in range(4):
        row[j + n_cables + 1 + i] = x[_MOTOR_COLS[i]]
        row[j + n_cables + 5 + i] = diag[1 + i]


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
        self._diag: np.ndarray | None = None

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
            self._plant_names = plant_columns(self._n_cables)
            self._plant = np.full((self._cap, len(self._plant_names)), np.nan)
            self._diag = np.zeros(5 + 2 * self._n_cables)
        elif plant.n_cables != self._n_cables:
            raise ValueError("record: plant cable count changed during the history")
        if self._n == self._cap:
            self._grow()
        x, p, u = plant.kernel_arrays()
        fill_plant_row(float(t_s), x, p, u, self._n_cables, self._diag, self._plant[self._n])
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

    def last_row(self) -> np.ndarray:
        """The plant columns of the last recorded row (a view; ``plant_columns`` order)."""
        if self._n == 0:
            raise ValueError("last_row: nothing recorded")
        return self._plant[self._n - 1]

    def record_rows(self, plant, rows: np.ndarray) -> None:
        """Append plant rows already filled by :func:`fill_plant_row` (a compiled loop's block; no extras)."""
        rows = np.asarray(rows, dtype=float)
        if self._plant is None:
            self._n_cables = plant.n_cables
            self._plant_names = plant_columns(self._n_cables)
            self._plant = np.full((self._cap, len(self._plant_names)), np.nan)
            self._diag = np.zeros(5 + 2 * self._n_cables)
        if rows.ndim != 2 or rows.shape[1] != self._plant.shape[1]:
            raise ValueError(f"record_rows: expected rows of {self._plant.shape[1]} plant columns, got {rows.shape}")
        while self._n + len(rows) > self._cap:
            self._grow()
        self._plant[self._n:self._n + len(rows)] = rows
        self._n += len(rows)

    @property
    def n_plant_columns(self) -> int | None:
        """Number of plant columns (None before the first row)."""
        return None if self._plant is None else self._plant.shape[1]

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
