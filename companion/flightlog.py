"""Histories as plain arrays with named columns, written as CSV (units in headers).

A history is a mapping ``column name -> 1-D array`` of equal length, with the
unit as the name's suffix (``t_s``, ``quad_x_m``, ``swing_angle_deg``). Whole
files (:func:`write_history_csv`, :func:`write_json`) are written atomically: a
temporary file beside the target, renamed into place, so a crash never leaves a
half-written file.

A history of any length is streamed instead (:class:`RowLog`): the header when the
first row comes, then rows appended in whole lines (one ``write`` per flush, at
least every ``flush_interval_s``), so ``kill -9`` leaves every row up to the last
flush and memory stays constant. :func:`read_history_csv` reads such a file
(optionally some columns, every k-th row) and ignores a last line cut short;
:class:`HistoryFile` is a lazily read, read-only mapping of one.
"""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
import time
from collections.abc import Mapping as _MappingABC
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np


def _atomic_writer(path: Path, mode: str = "w"):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.fchmod(fd, new_file_mode())        # mkstemp gives 0600; be readable like the PNGs and the tlog
    return fd, Path(tmp)


@contextmanager
def atomic_file(path: str | Path, mode: str = "wb"):
    """``with atomic_file(p) as fh``: write a file beside ``p`` and rename it into place when the block
    ends without an exception (then nothing is left behind); readable like the other logs."""
    path = Path(path)
    fd, tmp = _atomic_writer(path)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def utc_plus_vehicle_time(vehicle_time_s: Callable[[], float]) -> Callable[[], float]:
    """A tlog clock [s since the Unix epoch] for a vehicle whose clock is not the wall's (lockstep, faster than
    real time): the UTC when the vehicle's first time stamp was seen, plus the vehicle time since, as PX4's own
    logs are stamped (boot UTC + boot time). ``vehicle_time_s()`` is the latest vehicle time [s] (NaN before
    the first); until it is finite the clock is the wall's, so the stamps never go backwards."""
    base: list[float] = []

    def clock() -> float:
        t = vehicle_time_s()
        if not math.isfinite(t):
            return time.time()
        if not base:
            base.append(time.time() - t)
        return base[0] + t

    return clock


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
                w.writerow([_cell(v) for v in row])
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _cell(v) -> str:
    v = float(v)
    return repr(v) if math.isfinite(v) else "nan"


def read_header(path: str | Path) -> list[str]:
    """The column names of a history CSV (its first line)."""
    with open(path, newline="") as fh:
        header = next(csv.reader(fh), None)
    if not header:
        raise ValueError(f"{path}: empty history file")
    return header


def read_history_csv(path: str | Path, columns: Iterable[str] | None = None,
                     every: int = 1) -> dict[str, np.ndarray]:
    """Read a history CSV (:func:`write_history_csv`, :class:`RowLog`) back into named arrays.

    Streams the file into one preallocated array: only ``columns`` (default all) of every
    ``every``-th row are kept, so memory is the kept numbers (8 bytes each) and no more. A last
    line without its newline (a stream cut by a crash) is ignored; a malformed line is a
    ``ValueError`` naming file and line.
    """
    every = max(1, int(every))
    n_lines = _count_rows(path)              # whole data lines (each ends with a newline)
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        names = next(reader, None)
        if not names:
            raise ValueError(f"{path}: empty history file")
        want = list(names) if columns is None else [c for c in columns if c in names]
        idx = [names.index(c) for c in want]
        data = np.full((-(-n_lines // every), len(idx)), np.nan)
        r = 0
        for k, cells in enumerate(reader):
            if k >= n_lines:
                break                        # the last line, cut short
            if k % every:
                continue
            if len(cells) != len(names):
                raise ValueError(f"{path}:{reader.line_num}: {len(cells)} cells, the header has "
                                 f"{len(names)} columns")
            try:
                data[r] = [float(cells[i]) for i in idx]
            except ValueError as exc:
                raise ValueError(f"{path}:{reader.line_num}: {exc}") from None
            r += 1
    return {n: data[:r, i] for i, n in enumerate(want)}


class RowLog:
    """The rows of a history with fixed columns ``names``, in memory or streamed to ``path``.

    ``path=None``: rows are kept in a compact float array (grown by doubling) and
    :meth:`history` returns the arrays. With a ``path``: the file is created with the header
    when the first row comes; rows are buffered as text and written in whole lines, flushed when
    ``flush_interval_s`` (wall) has passed since the last flush (checked per row) and by
    :meth:`flush` (call it at least once a second from a timer when rows may stop coming);
    :meth:`history` returns a :class:`HistoryFile`. Memory is constant: one flush worth of lines.

    ``track`` names columns whose running maximum and mean square are kept (``summary()``:
    metrics of the rows so far without reading the file back).
    """

    def __init__(self, names: Sequence[str], path: str | Path | None = None, flush_interval_s: float = 0.5,
                 track: Iterable[str] = ()):
        self.names = list(names)
        self.path = Path(path) if path is not None else None
        self.flush_interval_s = float(flush_interval_s)
        self.rows = 0
        self.last: dict[str, float] = {}
        self._fd: int | None = None
        self._lines: list[str] = []
        self._last_flush = time.monotonic()
        self._mem: np.ndarray | None = None
        self._track = {n: self.names.index(n) for n in track if n in self.names}
        self._max = {n: -math.inf for n in self._track}
        self._sumsq = {n: 0.0 for n in self._track}
        self._finite = {n: 0 for n in self._track}
        self.closed = False

    def append_mapping(self, row: Mapping[str, float]) -> None:
        """Append ``row`` (missing columns NaN)."""
        self.append([row.get(n, math.nan) for n in self.names])

    def append(self, values: Sequence[float]) -> None:
        """Append one row of ``len(names)`` values."""
        if self.closed:
            raise ValueError("RowLog: append after close")
        if len(values) != len(self.names):
            raise ValueError(f"RowLog: {len(values)} values for {len(self.names)} columns")
        vals = [float(v) for v in values]
        for n, i in self._track.items():
            v = vals[i]
            if math.isfinite(v):
                self._finite[n] += 1
                self._sumsq[n] += v * v
                if v > self._max[n]:
                    self._max[n] = v
        self.last = dict(zip(self.names, vals))
        self.rows += 1
        if self.path is None:
            self._append_memory(vals)
            return
        self._lines.append(",".join(_cell(v) for v in vals))
        if time.monotonic() - self._last_flush >= self.flush_interval_s or len(self._lines) >= 4096:
            self.flush()

    def _append_memory(self, vals: list[float]) -> None:
        n = self.rows - 1
        if self._mem is None:
            self._mem = np.full((1024, len(self.names)), np.nan)
        elif n >= len(self._mem):
            grown = np.full((2 * len(self._mem), len(self.names)), np.nan)
            grown[:n] = self._mem[:n]
            self._mem = grown
        self._mem[n] = vals

    def flush(self) -> None:
        """Write the buffered rows to the file in whole lines (a no-op in memory)."""
        self._last_flush = time.monotonic()
        if self.path is None or (not self._lines and self._fd is not None):
            return
        if self._fd is None:
            if not self._lines:
                return
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            self._lines.insert(0, ",".join(self.names))
        data = ("\n".join(self._lines) + "\n").encode()
        self._lines = []
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self.closed:
            return
        self.flush()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self.closed = True

    def summary(self) -> dict[str, float]:
        """``rows``, ``t_s`` of the last row and, per tracked column, ``max_<name>`` and ``rms_<name>``."""
        out: dict[str, float] = {"rows": self.rows, "t_s": self.last.get("t_s", math.nan)}
        for n in self._track:
            out[f"max_{n}"] = self._max[n] if self._finite[n] else math.nan
            out[f"rms_{n}"] = math.sqrt(self._sumsq[n] / self._finite[n]) if self._finite[n] else math.nan
        return out

    def history(self, keep: Iterable[str] | None = None):
        """The rows as a history mapping (``{}`` before the first row): arrays in memory, or a
        :class:`HistoryFile` of the streamed file. ``keep``: in memory, only these columns."""
        if self.rows == 0:
            return {}
        if self.path is not None:
            self.flush()
            return HistoryFile(self.path)
        names = self.names if keep is None else [n for n in self.names if n in set(keep)]
        return {n: self._mem[:self.rows, self.names.index(n)].copy() for n in names}


class HistoryFile(_MappingABC):
    """A history CSV as a read-only ``name -> array`` mapping, read from disk on first use.

    The first column asked for is read together with ``preload`` (by default every column)
    in one pass; further columns one pass each. ``rows`` reads only ``t_s``'s count.
    """

    def __init__(self, path: str | Path, preload: Iterable[str] | None = None):
        self.path = Path(path)
        self.names = read_header(self.path)
        self.preload = None if preload is None else list(preload)
        self._cache: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._cache:
            if name not in self.names:
                raise KeyError(name)
            want = self.names if self.preload is None else list(dict.fromkeys([name, *self.preload]))
            want = [c for c in want if c not in self._cache]
            self._cache.update(read_history_csv(self.path, want))
        return self._cache[name]

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def decimated(self, max_rows: int = 20000, columns: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Every k-th row (k so that at most ``max_rows`` remain) of ``columns`` (default all): for plots."""
        n = len(self["t_s"]) if "t_s" in self._cache else _count_rows(self.path)
        return read_history_csv(self.path, columns, every=max(1, -(-n // max(1, max_rows))))


def _count_rows(path) -> int:
    with open(path, "rb") as fh:
        return max(0, sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20), b"")) - 1)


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
