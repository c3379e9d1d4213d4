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
  from the header's ``(unit)`` suffix or given explicitly; a column whose unit
  cannot be determined is refused, never guessed.
* **Strobe-light table** for the ESC fit (sec. 5.4.2): one row per PWM value and
  one RPM reading per motor; rows are averaged across motors and the spread is
  kept.

Files are streamed (``calibration.csvsource``: UTF-8/UTF-16/cp1252, ``,``/``;``/tab
separators with decimal commas, RFC 4180 quoting); only the columns a fit uses
are kept, as float arrays. A column is refused when it is ambiguous (two headers
match), and a used cell when it is empty, non-numeric, non-finite or implausibly
large (:data:`PLAUSIBLE_LIMIT`). Every error is a :class:`CalibrationInputError`,
whose one-line message is ``FILE:LINE:COLUMN: column 'NAME': problem``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from calibration.csvsource import CalibrationInputError, Extract, Table, open_table
from calibration.headers import canonical_header, normalise_unit, split_header

__all__ = ["CalibrationInputError", "Table", "read_table", "read_stand", "read_strobe", "ColumnSpec",
           "StandSeries", "StrobeTable", "looks_like_strobe", "unit_factor", "split_header"]

STANDARD_GRAVITY = 9.80665  # kgf/gf are defined with standard gravity (not the vehicle's g)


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


# ---------------------------------------------------------------------------
# table
# ---------------------------------------------------------------------------
def read_table(path: str | Path) -> Table:
    """Open a CSV file (header, encoding, separator); rows are streamed later (``calibration.csvsource``)."""
    return open_table(path)


#: |value| above which a reading is refused as implausible, in SI units / RPM (catches 1e308,
#: unit mix-ups by 10^6 and corrupted cells before they reach a fit or a TOML file).
PLAUSIBLE_LIMIT = {"thrust": 1e5, "torque": 1e4, "rpm": 1e6, "pwm": 1e5, "voltage": 1e4}


def _values(table: Table, ex: Extract, col: int, quantity: str, factor: float, unit: str,
            allow_empty: bool = False) -> np.ndarray:
    """Column ``col`` of ``ex`` in SI units; raises the first bad, empty or implausible cell."""
    c = ex.columns[col]
    if c.error is not None:
        line, msg = c.error
        raise CalibrationInputError(table.path, line, msg, c.name, col)
    if not allow_empty and c.n_empty:
        line = table.first_empty_line(ex, col)
        raise CalibrationInputError(table.path, line, "empty cell", c.name, col)
    with np.errstate(invalid="ignore", over="ignore"):
        big = np.abs(c.values) > PLAUSIBLE_LIMIT[quantity] / factor
    if np.any(big):
        k = int(np.argmax(big))
        raw = c.values[k]
        raise CalibrationInputError(
            table.path, int(ex.lines[k]), f"value {raw:g} {unit} is not a plausible {quantity} "
            f"(|{quantity}| > {PLAUSIBLE_LIMIT[quantity]:g} {SI_NAME[quantity]})", c.name, col)
    if factor != 1.0:          # in place: the extracted column is ours, and used once
        c.values *= factor
        c.values.flags.writeable = False
    return c.values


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
        Units overriding the header's ``(unit)``. A column whose header gives no unit (and
        is not itself a unit name such as ``RPM``) is refused unless its unit is given here.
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


def _all_by_prefix(table: Table, prefixes: Sequence[str], exclude: Sequence[str] = ()) -> list[int]:
    out = []
    for i, h in enumerate(table.header):
        name, _unit = split_header(h)
        low = name.lower()
        if any(low.startswith(p) for p in prefixes) and not any(x in low for x in exclude):
            out.append(i)
    return out


def _ambiguous(table: Table, quantity: str, idx: list[int], flag: bool = True) -> CalibrationInputError:
    names = [table.header[i] for i in idx]
    cols = ", ".join(f"{i + 1} '{n}'" for i, n in zip(idx, names))
    if len(set(canonical_header(n) for n in names)) == 1:
        hint = "the same column appears twice: delete or rename one"
    else:
        hint = f"name the one to use with --{quantity}-col" if flag else "remove the others"
    return CalibrationInputError(table.path, table.header_line,
                                 f"ambiguous {quantity} column: columns {cols} all match; {hint}",
                                 table.header[idx[1]], idx[1])


def _find_one(table: Table, quantity: str, prefixes: Sequence[str], exclude: Sequence[str] = ()) -> int | None:
    idx = _all_by_prefix(table, prefixes, exclude)
    if len(idx) > 1:
        raise _ambiguous(table, quantity, idx)
    return idx[0] if idx else None


def _named(table: Table, quantity: str, name: str) -> int | None:
    """Index of the column called ``name`` (exact, else canonical); two matches are refused."""
    exact = [i for i, h in enumerate(table.header) if h == name]
    idx = exact or [i for i, h in enumerate(table.header) if canonical_header(h) == canonical_header(name)]
    if len(idx) > 1:
        raise _ambiguous(table, quantity, idx)
    return idx[0] if idx else None


def _locate(table: Table, quantity: str, explicit: str | None, prefixes: Sequence[str],
            exclude: Sequence[str] = (), required: bool = True) -> int | None:
    if explicit is not None:
        i = _named(table, quantity, explicit)
        if i is None:
            raise CalibrationInputError(table.path, table.header_line,
                                        f"no column named {explicit!r} (columns: {', '.join(table.header)})",
                                        explicit)
        return i
    i = _find_one(table, quantity, prefixes, exclude)
    if i is None and required:
        raise CalibrationInputError(
            table.path, table.header_line, f"missing {quantity} column: no header starting with "
            f"{' or '.join(repr(p.title()) for p in prefixes)}; name it with --{quantity}-col "
            f"(columns: {', '.join(table.header)})")
    return i


def _factor(table: Table, col: int, quantity: str, override: str | None) -> tuple[float, str]:
    """Unit factor of column ``col``: ``override``, else the header's ``(unit)``, else a header
    that is itself a unit (``RPM``); a column whose unit cannot be determined is refused
    (guessing N for a kgf column would make k_t 9.8 times too small)."""
    header = table.header[col]
    name, unit = split_header(header)
    if override is not None:
        unit = override
    elif unit is None or unit == "":
        if normalise_unit(name) in QUANTITY_UNITS[quantity]:
            unit = name
        elif quantity == "voltage":
            unit = "V"     # recorded only, never fitted
        else:
            known = ", ".join(sorted(QUANTITY_UNITS[quantity]))
            raise CalibrationInputError(
                table.path, table.header_line, f"no unit in the header: write it as '{name} (UNIT)' or give "
                f"--{quantity}-unit (known: {known})", header, col)
    try:
        return unit_factor(quantity, unit), unit
    except ValueError as exc:
        raise CalibrationInputError(table.path, table.header_line, str(exc), header, col) from None


@dataclass
class StandSeries:
    """Time series from a stand file in SI units and RPM (row ``k`` came from file line ``lines[k]``).

    ``rpm_source`` says which speed column was used and why (``optical``,
    ``electrical``, ``electrical (optical column holds no readings)`` or ``column``).
    """

    path: str
    lines: np.ndarray
    rpm: np.ndarray
    rpm_column: str
    rpm_source: str = "column"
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


def _rpm_candidates(table: Table, spec: ColumnSpec) -> dict[str, int]:
    if spec.rpm_col is not None:
        return {"column": _locate(table, "rpm", spec.rpm_col, ())}
    i_opt = _named(table, "rpm", TYTO_RPM_OPTICAL)
    i_el = _named(table, "rpm", TYTO_RPM_ELECTRICAL)
    if i_opt is None:
        i_opt = _find_one(table, "rpm", ("motor optical speed", "optical speed", "optical rpm"))
    if i_el is None:
        i_el = _find_one(table, "rpm", ("motor electrical speed", "electrical speed", "electrical rpm"))
    cands = {k: i for k, i in (("optical", i_opt), ("electrical", i_el)) if i is not None}
    if not cands:
        cands["column"] = _locate(table, "rpm", None, ("rpm", "speed", "rotation", "motor speed"))
    return cands


def _holds_readings(ex: Extract, col: int) -> bool:
    c = ex.columns[col]
    if c.error is not None:
        return True           # something is written there: it is a reading, even if a bad one
    v = c.values
    return bool(np.any(np.nan_to_num(v) != 0.0))


def _choose_rpm(table: Table, ex: Extract, cands: dict[str, int], spec: ColumnSpec,
                series: StandSeries) -> None:
    """Pick the RPM column (optical when it holds readings) and report the choice; never
    switch silently: a bad cell in the chosen column is an error, not a reason to switch."""
    if "column" in cands:
        pick = "column"
    elif spec.rpm_source in ("optical", "electrical"):
        if spec.rpm_source not in cands:
            raise CalibrationInputError(table.path, table.header_line, f"--rpm-source {spec.rpm_source}: the file has no "
                                        f"{spec.rpm_source} speed column (columns: {', '.join(table.header)})")
        pick = spec.rpm_source
    elif "optical" in cands and ("electrical" not in cands or _holds_readings(ex, cands["optical"])):
        pick = "optical"
    else:
        pick = "electrical"
    i = cands[pick]
    f, unit = _factor(table, i, "rpm", spec.rpm_unit)
    rpm = _values(table, ex, i, "rpm", f, unit)
    source = pick
    if pick == "electrical" and spec.rpm_source == "auto" and "optical" in cands:
        source = "electrical (optical column holds no readings)"
        series.notes.append("optical RPM column holds no readings (all empty or zero); using the electrical speed")
    if pick == "optical" and "electrical" in cands and ex.columns[cands["electrical"]].error is None:
        el = ex.columns[cands["electrical"]].values * f
        _check_pole_ratio(table, rpm, el, series)
    elif pick == "electrical" and "optical" in cands and ex.columns[cands["optical"]].error is None:
        _check_pole_ratio(table, ex.columns[cands["optical"]].values * f, rpm, series)
    series.rpm, series.rpm_column, series.rpm_source = rpm, table.header[i], source
    series.units["rpm"] = unit
    if np.all(rpm == 0.0):
        raise CalibrationInputError(table.path, int(ex.lines[0]),
                                    f"every RPM reading is zero (lines {ex.lines[0]}-{ex.lines[-1]}); "
                                    "is the speed probe connected?", table.header[i], i)
    if np.any(rpm < 0):
        k = int(np.argmax(rpm < 0))
        raise CalibrationInputError(table.path, int(ex.lines[k]), f"negative RPM {rpm[k]:g}",
                                    table.header[i], i)


def _check_pole_ratio(table: Table, opt: np.ndarray, el: np.ndarray, series: StandSeries) -> None:
    """Warn when electrical/optical RPM is a constant other than 1 (wrong pole count)."""
    with np.errstate(invalid="ignore"):
        top = np.nanmax(opt, initial=0.0)
        ok = np.isfinite(opt) & np.isfinite(el) & (opt > 0.1 * top) & (el > 0)
    if np.count_nonzero(ok) < 5 or top <= 0:
        return
    ratio = el[ok] / opt[ok]
    med = float(np.median(ratio))
    iqr = float(np.subtract(*np.percentile(ratio, [75, 25])))
    if abs(med - 1.0) > 0.03 and iqr < 0.05 * med:
        series.warnings.append(
            f"{table.path}: electrical/optical RPM ratio is a constant {med:.3f} (not 1): the motor "
            f"pole count set in the stand software is probably wrong; "
            f"the electrical speed would be off by that factor")


def read_stand(path: str | Path, spec: ColumnSpec = ColumnSpec(), *, need: Sequence[str] = ("thrust", "torque"),
               table: Table | None = None) -> StandSeries:
    """Read a Tyto/RCbenchmark export or a plain CSV into :class:`StandSeries` (streaming).

    Columns are chosen from the header first; then the file is streamed once and
    only those columns are kept, as float arrays.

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
        Missing, ambiguous or unit-less column, non-numeric, non-finite, empty or
        implausible cell, unknown unit, all-zero RPM.
    """
    table = table if table is not None else open_table(path)
    cands = _rpm_candidates(table, spec)
    want: dict[str, tuple[int, float, str]] = {}
    for q, col, prefixes, excl, req in (
            ("thrust", spec.thrust_col, ("thrust",), (), "thrust" in need or spec.thrust_col is not None),
            ("torque", spec.torque_col, ("torque",), (), "torque" in need or spec.torque_col is not None),
            ("pwm", spec.pwm_col, ("esc signal", "esc", "pwm", "throttle signal"), ("efficiency",),
             "pwm" in need or spec.pwm_col is not None)):
        if not req:
            continue
        i = _locate(table, q, col, prefixes, exclude=excl, required=req)
        if i is None:
            continue
        try:
            f, unit = _factor(table, i, q, getattr(spec, f"{q}_unit"))
        except CalibrationInputError:
            if not req:
                continue         # an optional PWM column we cannot read: leave it out
            raise
        want[q] = (i, f, unit)
    iv = _locate(table, "voltage", spec.voltage_col, ("voltage",), required=False)
    if iv is not None:
        want["voltage"] = (iv, *_factor(table, iv, "voltage", None))
    if "column" in cands:     # fail on a unit-less RPM column before streaming the file
        _factor(table, cands["column"], "rpm", spec.rpm_unit)
    ex = table.extract(list(cands.values()) + [w[0] for w in want.values()])
    series = StandSeries(path=table.path, lines=ex.lines, rpm=np.empty(0), rpm_column="")
    series.notes.extend(table.notes)
    _choose_rpm(table, ex, cands, spec, series)
    for q, (i, f, unit) in want.items():
        v = _values(table, ex, i, q, f, unit, allow_empty=(q == "voltage"))
        setattr(series, {"thrust": "thrust_N", "torque": "torque_Nm", "pwm": "pwm_us", "voltage": "voltage_V"}[q], v)
        setattr(series, f"{q}_column", table.header[i])
        series.units[q] = unit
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
    notes: list[str] = field(default_factory=list)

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
        Missing, duplicated or unit-less PWM/motor columns, non-numeric or
        implausible cells, rows without readings, all-zero RPM.
    """
    table = table if table is not None else open_table(path)
    i_pwm = _locate(table, "pwm", pwm_col, ("pwm", "esc signal", "esc", "signal"))
    if motor_cols:
        idx = [_locate(table, "rpm", c, ()) for c in motor_cols]
        if len(set(idx)) != len(idx):
            raise CalibrationInputError(table.path, table.header_line, "--motor-cols names one column twice")
    else:
        idx = [i for i, h in enumerate(table.header) if i != i_pwm and _MOTOR_RE.match(split_header(h)[0])]
        if not idx:
            raise CalibrationInputError(table.path, table.header_line, "missing motor RPM columns: no header like 'Motor 1 (RPM)'; "
                                        f"name them with --motor-cols (columns: {', '.join(table.header)})")
        seen: dict[str, int] = {}
        for i in idx:
            key = canonical_header(table.header[i])
            if key in seen:
                raise _ambiguous(table, "motor", [seen[key], i], flag=False)
            seen[key] = i
    f_pwm, u_pwm = _factor(table, i_pwm, "pwm", pwm_unit)
    f_rpm = [_factor(table, i, "rpm", rpm_unit) for i in idx]
    i_v = _find_one(table, "voltage", ("voltage",))
    ex = table.extract([i_pwm] + idx + ([i_v] if i_v is not None else []))
    pwm = _values(table, ex, i_pwm, "pwm", f_pwm, u_pwm)
    rpm = np.column_stack([_values(table, ex, i, "rpm", f, u, allow_empty=True) for i, (f, u) in zip(idx, f_rpm)])
    lines = ex.lines
    for k in range(rpm.shape[0]):
        if np.all(np.isnan(rpm[k])):
            raise CalibrationInputError(table.path, int(lines[k]), "row has no RPM reading",
                                        table.header[idx[0]], idx[0])
        if np.any(rpm[k] < 0):
            m = int(np.nanargmin(rpm[k]))
            raise CalibrationInputError(table.path, int(lines[k]), f"negative RPM {rpm[k, m]:g}",
                                        table.header[idx[m]], idx[m])
    if np.all(np.nan_to_num(rpm) == 0.0):
        raise CalibrationInputError(table.path, int(lines[0]),
                                    f"every RPM reading is zero (lines {lines[0]}-{lines[-1]})",
                                    table.header[idx[0]], idx[0])
    volt = None
    if i_v is not None:
        fv, uv = _factor(table, i_v, "voltage", None)
        volt = _values(table, ex, i_v, "voltage", fv, uv, allow_empty=True)
    return StrobeTable(table.path, np.asarray(lines), pwm, rpm, [table.header[i] for i in idx], volt,
                       notes=list(table.notes))
