"""Histories as plain arrays with named columns, written as CSV (units in headers).

A history is a mapping ``column name -> 1-D array`` of equal length, with the
unit as the name's suffix (``t_s``, ``quad_x_m``, ``swing_angle_deg``). Files
are written atomically: a temporary file beside the target, renamed into place,
so a crash never leaves a half-written log.
"""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np


def _atomic_writer(path: Path, mode: str = "w"):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.fchmod(fd, new_file_mode())        # mkstemp gives 0600; be readable like the PNGs and the tlog
    return fd, Path(tmp)


def new_file_mode() -> int:
    """The mode ``open()`` gives a new file: 0o666 minus the umask (0644 with the usual 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_history_csv(path: str | Path, columns: Mapping[str, np.ndarray]) -> Path:
    """Write ``columns`` (name -> equal-length 1-D arrays) as CSV with a header row."""
    path = Path(path)
    names = list(columns)
    arrays = [np.asarray(columns[n], dtype=float).ravel() for n in names]
    lengths = {len(a) for a in arrays}
    if len(lengths) > 1:
        bad = {n: len(a) for n, a in zip(names, arrays)}
        raise ValueError(f"history columns differ in length: {bad}")
    fd, tmp = _atomic_writer(path)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in zip(*arrays):
                w.writerow([repr(float(v)) if math.isfinite(v) else "nan" for v in row])
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_history_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_history_csv` back into named arrays."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty history file")
    names, body = rows[0], rows[1:]
    data = np.array([[float(v) for v in r] for r in body], dtype=float).reshape(len(body), len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | Path, data: Mapping) -> Path:
    """Write a flat metrics mapping as JSON (NaN/inf become null), atomically."""
    path = Path(path)

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    fd, tmp = _atomic_writer(path)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(clean(dict(data)), fh, indent=2, default=_json_default)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
