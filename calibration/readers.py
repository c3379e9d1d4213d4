"""Readers for test-stand CSV files (thesis sec. 5.4).

Three layouts are understood:

* **Tyto Robotics / RCbenchmark exports** as the software writes them: UTF-8
  byte-order mark, ``µ`` (U+00B5 or U+03BC) and ``·`` (U+00B7) in headers such as
  ``ESC signal (µs)``, ``Torque (N·m)``, ``Thrust (kgf)``; a trailing comma on
  every line (an empty last column); an ``App message`` text column; torque
  of either sign. Units are taken from the header and converted to SI (N, N m)
  and RPM. The RPM column is ``Motor Optical Speed (RPM)`` when it holds readings,
  else ``Motor Electrical Speed (RPM)``; when both hold readings and their ratio
  is a constant other than 1, the motor pole count set in the software is wrong
  and a warning says so.
* **Plain CSV** with user-named columns (``rpm_col``, ``thrust_col``...) and units
  from the header's ``(unit)`` suffix or given explicitly.
* **Strobe-light table** for the ESC fit (sec. 5.4.2): one row per PWM value and
  one RPM reading per motor; rows are averaged across motors and the spread is
  kept.

Every error is a :class:`CalibrationInputError`, whose one-line message names
the file, the line and the column.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

STANDARD_GRAVITY = 9.80665  # kgf/gf are defined with standard gravity (not the vehicle's g)


class CalibrationInputError(ValueError):
    """Bad stand file: the message is one line ``FILE:LINE: column 'NAME': problem``."""

    def __init__(self, path: str | Path, line: int | None, message: str, column: str | None = None,
                 column_index: int | None = None):
        self.path, self.line, self.column, self.column_index = str(path), line, column, column_index
        where = f"{path}:{line}" if line is not None else f"{path}"
        col = ""
        if column is not None:
            col = f" column '{column}'"
            if column_index is not None:
                col += f" (column {column_index + 1})"
            col += ":"
        super().__init__(f"{where}:{col} {message}")


# ---------------------------------------------------------------------------
# units
# ---------------------------------------------------------------------------
_FORCE = {"n": 1.0, "kn": 1e3, "kgf": STANDARD_GRAVITY, "kg": STANDARD_GRAVITY,
          "gf": STANDARD_GRAVITY * 1e-3, "g": STANDARD_GRAVITY * 1e-3,
          "lbf": 4.4482216152605, "lb": 4.4482216152605, "ozf": 0.27801385095378125,
          "oz": 0.27801385095378125}
_TORQUE = {"nm": 1.0, "nmm": 1e-3, "ncm": 1e-2, "kgfm": STANDARD_GRAVITY,
           "kgfcm": STANDARD_GRAVITY * 1e-2, "gfcm": STANDARD_GRAVITY * 1e-5,
           "gfmm": STANDARD_GRAVITY * 1e-6, "ozfin": 0.0070615518333333,
           "ozin": 0.0070615518333333, "lbfin": 0.1129848290276167, "lbin": 0.1129848290276167,
           "lbfft": 1.3558179483314004, "lbft": 1.3558179483314004}
_SPEED = {"rpm": 1.0, "rads": 60.0 / (2.0 * math.pi), "rad/s": 60.0 / (2.0 * math.pi),
          "hz": 60.0, "rps": 60.0, "1/s": 60.0, "krpm": 1e3}
_PWM = {"us": 1.0, "µs": 1.0, "ms": 1e3, "s": 1e6}
_VOLT = {"v": 1.0, "mv": 1e-3}

QUANTITY_UNITS = {"thrust": _FORCE, "torque": _TORQUE, "rpm": _SPEED, "pwm": _PWM, "voltage": _VOLT}
SI_NAME = {"thrust": "N", "torque": "N·m", "rpm": "RPM", "pwm": "µs", "voltage": "V"}


def normalise_unit(unit: str) -> str:
    """Canonical spelling of a unit: lower case, micro sign -> ``u``, no ``·*. -`` separators.

    >>> normalise_unit("N·m"), normalise_unit("µs"), normalise_unit("N.mm")
    ('nm', 'us', 'nmm')
    """
    u = unit.strip().replace("\u00b5", "u").replace("\u03bc", "u")
    u = u.lower()
    if u in ("rad/s", "1/s"):
        return u
    for ch in ("\u00b7", "\u22c5", "\u2219", "*", ".", " ", "-", "\u00d7", "x"):
        u = u.replace(ch, "")
    return u.replace("/", "")


def unit_factor(quantity: str, unit: str) -> float:
    """Factor converting ``unit`` to the SI/RPM unit of ``quantity`` (N, N m, RPM, µs, V).

    Raises
    ------
    ValueError
        Unknown unit (the message lists the known ones).
    """
    table = QUANTITY_UNITS[quantity]
    key = normalise_unit(unit)
    if key in table:
        return table[key]
    raise ValueError(f"unknown {quantity} unit {unit!r} (known: {', '.join(sorted(table))})")


_HEADER_RE = re.compile(r"^(?P<name>.*?)\s*[\(\[](?P<unit>[^\)\]]*)[\)\]]\s*$")


def split_header(header: str) -> tuple[str, str | None]:
    """``"Thrust (kgf)" -> ("Thrust", "kgf")``; a header without a unit gives ``(header, None)``."""
    m = _HEADER_RE.match(header.strip())
    if not m:
        return header.strip(), None
    return m.group("name").strip(), m.group("unit").strip()


# ---------------------------------------------------------------------------
# raw table
# ---------------------------------------------------------------------------
@dataclass
class Table:
    """A CSV file as text cells, with 1-based file line numbers of every data row."""

    path: str
    header: list[str]
    rows: list[list[str]]
    lines: list[int]
    header_line: int = 1

    def index(self, name: str) -> int | None:
        """Column index of header ``name`` (exact, then case- and unit-spelling-insensitive)."""
        if name in self.header:
            return self.header.index(name)
        want = _canon(name)
        for i, h in enumerate(self.header):
            if _canon(h) == want:
                return i
        return None


def _canon(header: str) -> str:
    name, unit = split_header(header)
    key = " ".join(name.lower().split())
    return f"{key}|{normalise_unit(unit)}" if unit is not None else key


def read_table(path: str | Path) -> Table:
    """Read a CSV file: strip a UTF-8 BOM, drop the empty trailing column, skip blank lines.

    Raises
    ------
    CalibrationInputError
        File missing, not UTF-8 text, empty, or without data rows.
    """
    shown = str(path)
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CalibrationInputError(path, None, "file not found") from None
    except OSError as exc:
        raise CalibrationInputError(path, None, f"cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        try:
            text = raw.decode("cp1252")   # older Windows exports: µ = 0xB5, · = 0xB7
        except UnicodeDecodeError as exc:
            raise CalibrationInputError(path, None, f"not a text file ({exc.reason})") from None
    records = []
    reader = csv.reader(text.splitlines())
    for lineno, row in enumerate(reader, start=1):
        if not row or all(c.strip() == "" for c in row):
            continue
        records.append((lineno, row))
    if not records:
        raise CalibrationInputError(path, 1, "empty file (no header row)")
    header_line, header = records[0]
    header = [h.strip() for h in header]
    while header and header[-1] == "":
        header.pop()                      # trailing comma: empty last column
    if not header:
        raise CalibrationInputError(path, header_line, "empty header row")
    rows, lines = [], []
    for lineno, row in records[1:]:
        cells = [c.strip() for c in row]
        while len(cells) > len(header) and cells[-1] == "":
            cells.pop()
        if len(cells) > len(header):
            raise CalibrationInputError(path, lineno, f"{len(cells)} cells but the header has {len(header)} columns")
        cells += [""] * (len(header) - len(cells))
        rows.append(cells)
        lines.append(lineno)
    if not rows:
        raise CalibrationInputError(path, header_line + 1, "no data rows after the header")
    return Table(shown, header, rows, lines, header_line)


def numeric_column(table: Table, col: int, *, allow_empty: bool = False) -> np.ndarray:
    """Column ``col`` as floats; empty cells are NaN when ``allow_empty``, else an error.

    Raises
    ------
    CalibrationInputError
        A cell that is not a finite number, with its line and column.
    """
    out = np.empty(len(table.rows))
    name = table.header[col]
    for k, (row, line) in enumerate(zip(table.rows, table.lines)):
        cell = row[col]
        if cell == "":
            if allow_empty:
                out[k] = np.nan
                continue
            raise CalibrationInputError(table.path, line, "empty cell", name, col)
        try:
            v = float(cell)
        except ValueError:
            raise CalibrationInputError(table.path, line, f"non-numeric cell {cell!r}", name, col) from None
        if not math.isfinite(v):
            raise CalibrationInputError(table.path, line, f"non-finite value {cell!r}", name, col)
        out[k] = v
    return out


# ---------------------------------------------------------------------------
# column selection
# ---------------------------------------------------------------------------
TYTO_RPM_OPTICAL = "Motor Optical Speed (RPM)"
TYTO_RPM_ELECTRICAL = "Motor Electrical Speed (RPM)"


@dataclass(frozen=True)
class ColumnSpec:
    """Which columns to read and their units (``None`` = detect / take from the header).

    Parameters
    ----------
    rpm_col, thrust_col, torque_col, pwm_col, voltage_col : str or None
        Header names; ``None`` looks for the Tyto/RCbenchmark names.
    rpm_unit, thrust_unit, torque_unit, pwm_unit : str or None
        Units overriding the header's ``(unit)``; defaults RPM, N, N m, µs when neither gives one.
    rpm_source : {"auto", "optical", "electrical"}
        Tyto RPM column preference (``auto``: optical when it holds readings).
    """

    rpm_col: str | None = None
    thrust_col: str | None = None
    torque_col: str | None = None
    pwm_col: str | None = None
    voltage_col: str | None = None
    rpm_unit: str | None = None
    thrust_unit: str | None = None
    torque_unit: str | None = None
    pwm_unit: str | None = None
    rpm_source: str = "auto"


def _find_by_prefix(table: Table, prefixes: Sequence[str], exclude: Sequence[str] = ()) -> int | None:
    for i, h in enumerate(table.header):
        name, _unit = split_header(h)
        low = name.lower()
        if any(low.startswith(p) for p in prefixes) and not any(x in low for x in exclude):
            return i
    return None


def _locate(table: Table, quantity: str, explicit: str | None, prefixes: Sequence[str],
            exclude: Sequence[str] = (), required: bool = True) -> int | None:
    if explicit is not None:
        i = table.index(explicit)
        if i is None:
            raise CalibrationInputError(table.path, table.header_line,
                                        f"no column named {explicit!r} (columns: {', '.join(table.header)})",
                                        explicit)
        return i
    i = _find_by_prefix(table, prefixes, exclude)
    if i is None and required:
        raise CalibrationInputError(
            table.path, table.header_line, f"missing {quantity} column: no header starting with "
            f"{' or '.join(repr(p.title()) for p in prefixes)}; name it with --{quantity}-col "
            f"(columns: {', '.join(table.header)})")
    return i


def _factor(table: Table, col: int, quantity: str, override: str | None) -> tuple[float, str]:
    header = table.header[col]
    unit = override if override is not None else split_header(header)[1]
    if unit is None or unit == "":
        unit = {"thrust": "N", "torque": "N·m", "rpm": "RPM", "pwm": "us", "voltage": "V"}[quantity]
    try:
        return unit_factor(quantity, unit), unit
    except ValueError as exc:
        raise CalibrationInputError(table.path, table.header_line, str(exc), header, col) from None


def _series(table: Table, col: int, quantity: str, override: str | None,
            allow_empty: bool = False) -> tuple[np.ndarray, str]:
    f, unit = _factor(table, col, quantity, override)
    return numeric_column(table, col, allow_empty=allow_empty) * f, unit


@dataclass
class StandSeries:
    """Time series from a stand file in SI units and RPM (row ``k`` came from file line ``lines[k]``)."""

    path: str
    lines: np.ndarray
    rpm: np.ndarray
    rpm_column: str
    thrust_N: np.ndarray | None = None
    thrust_column: str | None = None
    torque_Nm: np.ndarray | None = None
    torque_column: str | None = None
    pwm_us: np.ndarray | None = None
    pwm_column: str | None = None
    voltage_V: np.ndarray | None = None
    voltage_column: str | None = None
    units: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _choose_rpm(table: Table, spec: ColumnSpec, series: StandSeries) -> tuple[int, np.ndarray, str]:
    if spec.rpm_col is not None:
        i = _locate(table, "rpm", spec.rpm_col, ())
        rpm, unit = _series(table, i, "rpm", spec.rpm_unit)
        return i, rpm, unit
    i_opt = table.index(TYTO_RPM_OPTICAL)
    i_el = table.index(TYTO_RPM_ELECTRICAL)
    if i_opt is None:
        i_opt = _find_by_prefix(table, ("motor optical speed", "optical speed", "optical rpm"))
    if i_el is None:
        i_el = _find_by_prefix(table, ("motor electrical speed", "electrical speed", "electrical rpm"))
    cands, errors = {}, {}
    for label, i in (("optical", i_opt), ("electrical", i_el)):
        if i is not None:
            try:
                cands[label] = (i,) + _series(table, i, "rpm", spec.rpm_unit, allow_empty=True)
            except CalibrationInputError as exc:   # only an error if this column is the one used
                errors[label] = exc
                cands[label] = (i, np.full(len(table.rows), np.nan), "RPM")
    if not cands:
        i = _locate(table, "rpm", None, ("rpm", "speed", "rotation", "motor speed"))
        rpm, unit = _series(table, i, "rpm", spec.rpm_unit)
        return i, rpm, unit
    if "optical" in cands and "electrical" in cands:
        _check_pole_ratio(table, cands["optical"][1], cands["electrical"][1], series)
    if spec.rpm_source in ("optical", "electrical"):
        if spec.rpm_source not in cands:
            raise CalibrationInputError(table.path, table.header_line, f"--rpm-source {spec.rpm_source}: the file has no "
                                        f"{spec.rpm_source} speed column (columns: {', '.join(table.header)})")
        pick = spec.rpm_source
    else:
        opt = cands.get("optical")
        pick = "optical" if opt is not None and np.nansum(np.abs(opt[1])) > 0 else "electrical"
        if pick == "electrical" and "electrical" not in cands:
            pick = "optical"
        if "optical" in cands and pick == "electrical":
            series.notes.append("optical RPM column holds no readings; using the electrical speed")
    if pick in errors:
        raise errors[pick]
    i, rpm, unit = cands[pick]
    rpm = numeric_column(table, i) * _factor(table, i, "rpm", spec.rpm_unit)[0]  # empties are errors
    return i, rpm, unit


def _check_pole_ratio(table: Table, opt: np.ndarray, el: np.ndarray, series: StandSeries) -> None:
    """Warn when electrical/optical RPM is a constant other than 1 (wrong pole count)."""
    ok = np.isfinite(opt) & np.isfinite(el) & (opt > 0.1 * np.nanmax(opt, initial=0.0)) & (el > 0)
    if np.count_nonzero(ok) < 5 or np.nanmax(opt, initial=0.0) <= 0:
        return
    ratio = el[ok] / opt[ok]
    med = float(np.median(ratio))
    iqr = float(np.subtract(*np.percentile(ratio, [75, 25])))
    if abs(med - 1.0) > 0.03 and iqr < 0.05 * med:
        series.warnings.append(
            f"{table.path}: electrical/optical RPM ratio is a constant {med:.3f} (not 1): the motor "
            f"pole count set in the stand software is probably wrong; "
            f"the electrical speed would be off by that factor")


def _drop_message_rows(table: Table) -> tuple[Table, int]:
    """Remove rows whose only non-empty cells are the time stamp and the ``App message``."""
    text_cols = {i for i, h in enumerate(table.header)
                 if split_header(h)[0].lower() in ("app message", "time", "message", "comment")}
    keep = [k for k, row in enumerate(table.rows)
            if any(c != "" for i, c in enumerate(row) if i not in text_cols)]
    if len(keep) == len(table.rows):
        return table, 0
    if not keep:
        raise CalibrationInputError(table.path, table.lines[0], "no data rows with readings")
    return (Table(table.path, table.header, [table.rows[k] for k in keep], [table.lines[k] for k in keep],
                  table.header_line), len(table.rows) - len(keep))


def read_stand(path: str | Path, spec: ColumnSpec = ColumnSpec(), *, need: Sequence[str] = ("thrust", "torque"),
               table: Table | None = None) -> StandSeries:
    """Read a Tyto/RCbenchmark export or a plain CSV into :class:`StandSeries`.

    Parameters
    ----------
    path : path
        The CSV file.
    spec : ColumnSpec
        Column names and units; defaults detect the Tyto/RCbenchmark headers.
    need : sequence of {"thrust", "torque", "pwm"}
        Columns that must be present (RPM always is); voltage is read when present.

    Raises
    ------
    CalibrationInputError
        Missing column, non-numeric or empty cell, unknown unit, all-zero RPM.
    """
    table = table if table is not None else read_table(path)
    table, dropped = _drop_message_rows(table)
    series = StandSeries(path=table.path, lines=np.asarray(table.lines), rpm=np.empty(0), rpm_column="")
    if dropped:
        series.notes.append(f"{dropped} rows with only a time stamp / app message and no readings skipped")
    i_rpm, rpm, unit = _choose_rpm(table, spec, series)
    series.rpm, series.rpm_column = rpm, table.header[i_rpm]
    series.units["rpm"] = unit
    if np.all(rpm == 0.0):
        raise CalibrationInputError(table.path, table.lines[0],
                                    f"every RPM reading is zero (lines {table.lines[0]}-{table.lines[-1]}); "
                                    "is the speed probe connected?", table.header[i_rpm], i_rpm)
    if np.any(rpm < 0):
        k = int(np.argmax(rpm < 0))
        raise CalibrationInputError(table.path, table.lines[k], f"negative RPM {rpm[k]:g}",
                                    table.header[i_rpm], i_rpm)
    if "thrust" in need or spec.thrust_col is not None:
        i = _locate(table, "thrust", spec.thrust_col, ("thrust",))
        series.thrust_N, series.units["thrust"] = _series(table, i, "thrust", spec.thrust_unit)
        series.thrust_column = table.header[i]
    if "torque" in need or spec.torque_col is not None:
        i = _locate(table, "torque", spec.torque_col, ("torque",))
        series.torque_Nm, series.units["torque"] = _series(table, i, "torque", spec.torque_unit)
        series.torque_column = table.header[i]
    i = _locate(table, "pwm", spec.pwm_col, ("esc signal", "esc", "pwm", "throttle signal"),
                exclude=("efficiency",), required="pwm" in need)
    if i is not None:
        series.pwm_us, series.units["pwm"] = _series(table, i, "pwm", spec.pwm_unit)
        series.pwm_column = table.header[i]
    i = _locate(table, "voltage", spec.voltage_col, ("voltage",), required=False)
    if i is not None:
        v, series.units["voltage"] = _series(table, i, "voltage", None, allow_empty=True)
        series.voltage_V, series.voltage_column = v, table.header[i]
    return series


# ---------------------------------------------------------------------------
# strobe table (sec. 5.4.2)
# ---------------------------------------------------------------------------
@dataclass
class StrobeTable:
    """Manual strobe readings: ``rpm[k, m]`` is motor ``m`` at ``pwm_us[k]`` (NaN = not read)."""

    path: str
    lines: np.ndarray
    pwm_us: np.ndarray
    rpm: np.ndarray
    motor_columns: list[str]
    voltage_V: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def rpm_mean(self) -> np.ndarray:
        """Per-row mean across motors [RPM] (the thesis averages the four motors)."""
        return np.nanmean(self.rpm, axis=1)

    @property
    def rpm_spread(self) -> np.ndarray:
        """Per-row max - min across motors [RPM] (thesis: about 400 RPM)."""
        return np.nanmax(self.rpm, axis=1) - np.nanmin(self.rpm, axis=1)


_MOTOR_RE = re.compile(r"^(motor|m|rpm|prop|propeller|rotor)\s*[_\- ]?\s*\d+", re.IGNORECASE)


def looks_like_strobe(table: Table) -> bool:
    """True when the header has two or more per-motor RPM columns and no Tyto speed column."""
    if table.index(TYTO_RPM_OPTICAL) is not None or table.index(TYTO_RPM_ELECTRICAL) is not None:
        return False
    return sum(1 for h in table.header if _MOTOR_RE.match(split_header(h)[0])) >= 2


def read_strobe(path: str | Path, *, pwm_col: str | None = None, motor_cols: Sequence[str] | None = None,
                pwm_unit: str | None = None, rpm_unit: str | None = None,
                table: Table | None = None) -> StrobeTable:
    """Read a strobe-light table (one row per PWM value, one RPM column per motor).

    Empty motor cells are allowed (a reading not taken) but every row needs at
    least one reading and a PWM value.

    Raises
    ------
    CalibrationInputError
        Missing PWM/motor columns, non-numeric cells, rows without readings, all-zero RPM.
    """
    table = table if table is not None else read_table(path)
    i_pwm = _locate(table, "pwm", pwm_col, ("pwm", "esc signal", "esc", "signal"))
    if motor_cols:
        idx = [_locate(table, "rpm", c, ()) for c in motor_cols]
    else:
        idx = [i for i, h in enumerate(table.header) if i != i_pwm and _MOTOR_RE.match(split_header(h)[0])]
        if not idx:
            raise CalibrationInputError(table.path, table.header_line, "missing motor RPM columns: no header like 'Motor 1 (RPM)'; "
                                        f"name them with --motor-cols (columns: {', '.join(table.header)})")
    pwm, _ = _series(table, i_pwm, "pwm", pwm_unit)
    cols = []
    for i in idx:
        v, _ = _series(table, i, "rpm", rpm_unit, allow_empty=True)
        cols.append(v)
    rpm = np.column_stack(cols)
    for k in range(rpm.shape[0]):
        if np.all(np.isnan(rpm[k])):
            raise CalibrationInputError(table.path, table.lines[k], "row has no RPM reading",
                                        table.header[idx[0]], idx[0])
        if np.any(rpm[k] < 0):
            m = int(np.nanargmin(rpm[k]))
            raise CalibrationInputError(table.path, table.lines[k], f"negative RPM {rpm[k, m]:g}",
                                        table.header[idx[m]], idx[m])
    if np.all(np.nan_to_num(rpm) == 0.0):
        raise CalibrationInputError(table.path, table.lines[0],
                                    f"every RPM reading is zero (lines {table.lines[0]}-{table.lines[-1]})",
                                    table.header[idx[0]], idx[0])
    i_v = _find_by_prefix(table, ("voltage",))
    volt = _series(table, i_v, "voltage", None, allow_empty=True)[0] if i_v is not None else None
    return StrobeTable(table.path, np.asarray(table.lines), pwm, rpm, [table.header[i] for i in idx], volt)
