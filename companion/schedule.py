"""Maneuver scheduler, thesis Algorithm 4 (sec. 5.1), and the schedule TOML file.

A schedule is a list of maneuvers, each with a start time, a duration and a
desired end state; the scheduler turns it into a reference (position, velocity,
acceleration, jerk, snap) at any time, running Algorithm 1 (``companion.trajectory.plan``)
whenever a maneuver comes due and Algorithm 2 (``ShapedTrajectory.sample``) on
every call.

Behaviour (Algorithm 4, with the choices the thesis leaves open stated):

* Before the first maneuver's start the reference holds the start position
  ``r_start`` recorded by :meth:`ManeuverScheduler.start`, with zero velocity,
  acceleration, jerk and snap.
* Maneuver ``k`` is triggered on the first call with ``t_global >= T_start^k``.
  (Algorithm 4 writes ``t_global > T_trigger``; with a strict inequality a call
  at exactly ``T_start^1`` would be neither holding nor flying, so ``>=`` is used.)
  It is planned from the state measured on that call: position, velocity and,
  if given, acceleration. When no acceleration is measured (``None``) the
  acceleration of the reference in force at that instant is used instead (zero
  while holding, the previous trajectory's acceleration otherwise), which keeps
  the commanded acceleration continuous at an interruption. The end position is
  ``r_start + position_m`` (positions in the file are relative to ``r_start``).
* As in Algorithm 4 (``T_maneuver start <- T_trigger``), the maneuver's clock
  starts at its scheduled ``T_start^k``, not at the call that triggered it:
  ``t_eval = t_global - T_start^k``. A loop running at any rate thus flies the
  same timed schedule; the plan's ``t = 0`` is the measured state.
* A maneuver due while another is still running interrupts it (re-planned from
  the measured state). If several maneuvers came due since the previous call
  (a pause in the calls), only the latest one is planned; the others would have
  been interrupted at once.
* Between and after maneuvers the last trajectory keeps being sampled: past its
  end, the constant-acceleration extension of eq. (2.30) keeps supplying a
  reference, so there is always one (a maneuver ending at a velocity keeps
  flying at it).
* Before flight (at construction) a maneuver not longer than the shaper
  (``duration_s <= T_S``: nothing left for the quintic) is a ``ValueError``,
  and one with ``T_U = duration_s - T_S <= T_S`` a warning (aggressive, sec. 2.3).
* A non-finite or missing measured quantity at a trigger is replaced by the
  current reference's value, and the output says which (``measurement_fallback``).

Schedule files (TOML, NED, SI)::

    name = "north-turn-stop"              # optional
    description = "..."                   # optional
    [shaper]
    kind = "2ei"          # none, zv, zvd, zvdd, zvddd, ei, 2ei, 3ei
    period_s = 1.4192     # optional T_d [s]; or cable_length_m (eq. (2.56)); else the caller's
    vtol = 0.05           # optional, EI family
    zeta = 0.0            # optional
    [[maneuver]]
    start_s = 2.0
    duration_s = 6.0
    position_m = [10.0, 0.0, 0.0]         # relative to the start position
    velocity_m_s = [2.0, 0.0, 0.0]        # optional, default 0
    acceleration_m_s2 = [0.0, 0.0, 0.0]   # optional, default 0

Loading is the only I/O here (``companion.config.load_toml``), validation goes through
``companion.config.Reader`` (:class:`ScheduleReader`, the schedule's places in its messages); the
scheduler itself is pure.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from companion.frames import GRAVITY_M_S2
from companion.config import MISSING, Reader, load_toml
from companion.pendulum import point_mass_period
from companion.errors import SlungloadError

#: Shaper kinds a schedule may name (``"none"`` = unshaped quintic of the same duration).
SCHEDULE_SHAPER_KINDS = ("none", "zv", "zvd", "zvdd", "zvddd", "ei", "2ei", "3ei", "si")

_TOP_KEYS = {"name", "description", "shaper", "maneuver", "limits"}
#: the top-level keys of a schedule file (a TOML with only these is a schedule, not a scenario)
SCHEDULE_KEYS = frozenset(_TOP_KEYS)
_SHAPER_KEYS = {"kind", "period_s", "cable_length_m", "vtol", "zeta", "adapt", "frequency_range_hz",
                "cable_length_range_m"}
_MANEUVER_KEYS = {"start_s", "duration_s", "position_m", "velocity_m_s", "acceleration_m_s2"}

Vec3 = tuple[float, float, float]

#: the longest schedule [s]: no start time, duration or maneuver end beyond it, checked on load
#: (before anything is planned: the pre-flight check samples the whole schedule every 10 ms)
MAX_SCHEDULE_TIME_S = 3600.0
#: the longest hold after the last maneuver that ``check`` and ``fly`` accept [s]
MAX_HOLD_S = 3600.0
#: below these the last maneuver ends at rest (m/s, m/s^2): see :func:`end_motion_problem`
AT_REST_SPEED_M_S = 1e-6
AT_REST_ACCELERATION_M_S2 = 1e-6


def example_schedule_path() -> Path:
    """Path of the shipped example schedule (``companion/data/example_schedule.toml``)."""
    return Path(str(resources.files("companion") / "data" / "example_schedule.toml"))


@dataclass(frozen=True)
class ShaperSpec:
    """The ``[shaper]`` table: which input shaper Algorithm 1 uses.

    Attributes
    ----------
    kind : one of :data:`SCHEDULE_SHAPER_KINDS`.
    period_s : damped period ``T_d`` [s] (eq. (2.4)), or None.
    cable_length_m : cable length [m] giving ``T_d = 2 pi sqrt(l / g)``
        (eq. (2.56)) when ``period_s`` is absent, or None.
    vtol : tolerable residual vibration of the EI family and of ``si`` (fraction).
    zeta : design damping ratio ``zeta_IS``.
    adapt : beyond the thesis: shape each maneuver, when it comes due, with the
        in-flight estimate of ``T_d`` (``companion.estimation.swing_frequency``)
        once it is confident; until then the configured or derived value.
    frequency_range_hz : ``kind = "si"`` only: the range of swing frequencies [Hz]
        the specified-insensitivity shaper covers, or None.
    cable_length_range_m : ``kind = "si"`` only, instead of ``frequency_range_hz``:
        the range of cable (pendulum) lengths [m], mapped by eq. (2.56).
    """

    kind: str = "none"
    period_s: float | None = None
    cable_length_m: float | None = None
    vtol: float = 0.05
    zeta: float = 0.0
    adapt: bool = False
    frequency_range_hz: tuple[float, float] | None = None
    cable_length_range_m: tuple[float, float] | None = None


@dataclass(frozen=True)
class Maneuver:
    """One ``[[maneuver]]``: reach an end state ``duration_s`` after ``start_s``.

    Attributes
    ----------
    start_s : T_start [s] since the start of autonomous flight.
    duration_s : T_F [s], the shaped trajectory's total duration.
    position_m : end position relative to the start position, NED [m].
    velocity_m_s : end velocity, NED [m/s].
    acceleration_m_s2 : end acceleration, NED [m/s^2].
    """

    start_s: float
    duration_s: float
    position_m: Vec3
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    acceleration_m_s2: Vec3 = (0.0, 0.0, 0.0)

    @property
    def end_s(self) -> float:
        """Scheduled end time ``start_s + duration_s`` [s]."""
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class Schedule:
    """A validated maneuver schedule (see the module docstring for the file format)."""

    shaper: ShaperSpec
    maneuvers: tuple[Maneuver, ...]
    name: str = ""
    description: str = ""
    source: str = "<schedule>"
    #: the ``[limits]`` table, validated numbers (``on_breach`` a string), as (key, value) pairs
    limits: tuple[tuple[str, Any], ...] = ()

    @property
    def end_time_s(self) -> float:
        """End of the last maneuver, ``T_start^N + T_F^N`` [s]."""
        return self.maneuvers[-1].end_s

    @property
    def limits_dict(self) -> dict[str, Any]:
        """The ``[limits]`` table as a dict (see ``companion.envelope.Envelope.tightened``)."""
        return dict(self.limits)

    def to_dict(self) -> dict[str, Any]:
        """The schedule as a file's tables (``from_dict``'s input; TOML-writable: lists, no None); the keys
        a file may omit are left out where they hold their defaults, so ``from_dict(to_dict())`` is equal."""
        shaper = {f.name: getattr(self.shaper, f.name) for f in fields(ShaperSpec)
                  if getattr(self.shaper, f.name) != f.default}
        shaper = {k: list(v) if isinstance(v, tuple) else v for k, v in shaper.items()}
        shaper.setdefault("kind", self.shaper.kind)
        maneuvers = [{"start_s": m.start_s, "duration_s": m.duration_s, "position_m": list(m.position_m),
                      "velocity_m_s": list(m.velocity_m_s), "acceleration_m_s2": list(m.acceleration_m_s2)}
                     for m in self.maneuvers]
        out: dict[str, Any] = {}
        if self.name:
            out["name"] = self.name
        if self.description:
            out["description"] = self.description
        out["shaper"] = shaper
        out["maneuver"] = maneuvers
        if self.limits:
            out["limits"] = dict(self.limits)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<schedule>") -> "Schedule":
        """Validate a parsed schedule mapping, through ``companion.config.Reader``.

        Parameters
        ----------
        data : mapping with the file's structure (``shaper``, ``maneuver`` list, ...).
        source : name used in error messages (the file name when loading).

        Raises
        ------
        ValueError
            Naming ``source``, the table or maneuver (1-based) and the field, e.g.
            ``"s.toml: maneuver 2: velocity_m_s: expected 3 finite numbers"``,
            ``"s.toml: [shaper]: kind: unknown shaper 'zvx'; ..."``.
        """
        reader = ScheduleReader(data, source)
        if not isinstance(data, Mapping):
            raise reader.error(None, None, "expected a table at the top level")
        reader.known_keys(None, _TOP_KEYS)
        name = reader.string(None, "name", "")
        description = reader.string(None, "description", "")
        return cls(_read_shaper(reader), _read_maneuvers(reader), name, description, source,
                   _read_limits(reader))


def end_motion_problem(schedule: Schedule, *, shaped_stop: bool = False) -> str | None:
    """Why ``schedule`` would hand the vehicle back moving, or None when it ends at rest.

    The last maneuver's end velocity and acceleration must be zero (within
    :data:`AT_REST_SPEED_M_S`, :data:`AT_REST_ACCELERATION_M_S2`): past its end the reference
    keeps flying at that velocity and acceleration (eq. (2.30)), and at hand-back PX4's HOLD
    brakes as hard as its limits allow (measured: handed back at 8 m/s, 52 deg of tilt and a
    92 deg swing within 6 s). ``check``, ``fly`` and ``hitl SCHEDULE.toml`` refuse such a schedule.

    ``shaped_stop``: the seam for a shaped stop (``companion.shaped_stop``): a caller that brings the vehicle to
    rest itself after the last maneuver passes True, and the schedule may end moving.
    """
    if shaped_stop:
        return None
    last = schedule.maneuvers[-1]
    v = float(np.linalg.norm(last.velocity_m_s))
    a = float(np.linalg.norm(last.acceleration_m_s2))
    if v <= AT_REST_SPEED_M_S and a <= AT_REST_ACCELERATION_M_S2:
        return None
    return (f"{schedule.source}: maneuver {len(schedule.maneuvers)} (the last) ends moving ({v:.3g} m/s, "
            f"{a:.3g} m/s^2): the vehicle would be handed back at speed; end the schedule with a maneuver "
            "to velocity_m_s = acceleration_m_s2 = [0, 0, 0]")


class ScheduleReader(Reader):
    """``companion.config.Reader`` with a schedule file's places in its messages.

    A table's field is ``FILE: [shaper]: field: message``, a maneuver's
    ``FILE: maneuver N: field: message`` (1-based; the label of the maneuver's own reader),
    a top-level key ``FILE: field: message``: the form the schedule docs quote.
    """

    def where(self, section: str | None, key: str | None = None) -> str:
        parts = [str(self.source)]
        if self.label:
            parts.append(self.label)
        elif section:
            parts.append(f"[{section}]")
        if key:
            parts.append(key)
        return ": ".join(parts)

    def maneuver(self, index: int, table: Any) -> "ScheduleReader":
        """The reader of the ``index``-th (1-based) ``[[maneuver]]`` table."""
        return ScheduleReader(table, self.source, label=f"maneuver {index}")

    def known_keys(self, section: str | None, allowed: Iterable[str]) -> Mapping[str, Any]:
        """The table ``section`` (``None``: this reader's own); a key not in ``allowed`` is an error."""
        table = self.data if section is None else self.data.get(section, {})
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            raise self.error(section, None, f"unknown key(s) {', '.join(map(repr, unknown))}; "
                                            f"expected {', '.join(sorted(allowed))}")
        return table

    def bounded(self, section: str | None, key: str, default: Any = MISSING, *, low: float | None = None,
                low_open: bool = False, high: float | None = None, high_open: bool = False) -> float:
        """A finite number within ``[low, high]`` (``low_open`` / ``high_open``: that end excluded)."""
        v = self.number(section, key, default)
        if low is not None and (v < low or (low_open and v == low)):
            raise self.error(section, key, f"must be {'>' if low_open else '>='} {low}, got {v!r}")
        if high is not None and (v > high or (high_open and v == high)):
            raise self.error(section, key, f"must be {'<' if high_open else '<='} {high}, got {v!r}")
        return v

    def optional_positive(self, section: str | None, key: str) -> float | None:
        """A number > 0, or None when the key is absent (or ``None``)."""
        if self.raw(section, key, None) is None:
            return None
        return self.bounded(section, key, low=0.0, low_open=True)

    def positive_range(self, section: str | None, key: str) -> tuple[float, float] | None:
        """``[low, high]``: two positive finite numbers with ``low < high``; None when absent."""
        if not self.has(section, key):
            return None
        val = self.raw(section, key)
        if (not isinstance(val, Sequence) or isinstance(val, (str, bytes)) or len(val) != 2
                or not all(not isinstance(c, bool) and isinstance(c, (int, float)) and math.isfinite(c)
                           and c > 0 for c in val) or not val[0] < val[1]):
            raise self.error(section, key, f"expected [low, high], two positive numbers, low < high, got {val!r}")
        return float(val[0]), float(val[1])


_EI_KINDS = ("ei", "2ei", "3ei")


def _read_shaper(reader: ScheduleReader) -> ShaperSpec:
    """The ``[shaper]`` table: the kind, its design period or range, vtol, zeta, adapt."""
    if not isinstance(reader.data.get("shaper", {}), Mapping):
        raise reader.error(None, "shaper", "expected a [shaper] table")
    reader.known_keys("shaper", _SHAPER_KEYS)
    kind = reader.raw("shaper", "kind", "none")
    if not isinstance(kind, str) or kind.strip().lower() not in SCHEDULE_SHAPER_KINDS:
        raise reader.error("shaper", "kind", f"unknown shaper {kind!r}; expected one of "
                                             f"{', '.join(SCHEDULE_SHAPER_KINDS)}")
    kind = kind.strip().lower()
    period = reader.optional_positive("shaper", "period_s")
    cable = reader.optional_positive("shaper", "cable_length_m")
    if period is not None and cable is not None:
        raise reader.error("shaper", None, "give either period_s or cable_length_m, not both")
    vtol = reader.bounded("shaper", "vtol", 0.05, low=0.0, low_open=True, high=1.0, high_open=True)
    zeta = reader.bounded("shaper", "zeta", 0.0, low=0.0, high=1.0, high_open=True)
    if kind in _EI_KINDS and zeta != 0.0:
        raise reader.error("shaper", "zeta", f"the {kind.upper()} shaper supports zeta = 0 only, got {zeta!r}")
    adapt = reader.boolean("shaper", "adapt", False)
    ranges = {key: rng for key in ("frequency_range_hz", "cable_length_range_m")
              if (rng := reader.positive_range("shaper", key)) is not None}
    _check_shaper_design(reader, kind, period is not None or cable is not None, adapt, ranges)
    return ShaperSpec(kind, period, cable, vtol, zeta, adapt, ranges.get("frequency_range_hz"),
                      ranges.get("cable_length_range_m"))


def _check_shaper_design(reader: ScheduleReader, kind: str, has_period: bool, adapt: bool,
                         ranges: Mapping[str, tuple[float, float]]) -> None:
    """What a kind is designed from: ``si`` a range (eq. (2.56) maps lengths), the others a period."""
    if kind == "si":
        if len(ranges) != 1:
            raise reader.error("shaper", None,
                               "kind = 'si' needs exactly one of frequency_range_hz or cable_length_range_m")
        if has_period:
            raise reader.error("shaper", None,
                               "kind = 'si' is designed for a range: give no period_s or cable_length_m")
        if adapt:
            raise reader.error("shaper", "adapt",
                               "an 'si' shaper covers a range already; adapt needs a period-designed kind")
    elif ranges:
        raise reader.error("shaper", next(iter(ranges)), "only kind = 'si' takes a range")
    if adapt and kind == "none":
        raise reader.error("shaper", "adapt", "there is no shaper to adapt (kind = 'none')")


def _read_maneuvers(reader: ScheduleReader) -> tuple[Maneuver, ...]:
    """The ``[[maneuver]]`` array: at least one, start times increasing, all within the longest schedule."""
    raw = reader.raw(None, "maneuver", None)
    if raw is None:
        raise reader.error(None, None, "no [[maneuver]] entries")
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        raise reader.error(None, "maneuver", "expected an array of tables [[maneuver]]")
    if len(raw) == 0:
        raise reader.error(None, None, "no [[maneuver]] entries")
    maneuvers: list[Maneuver] = []
    for i, table in enumerate(raw, start=1):
        previous_start_s = maneuvers[-1].start_s if maneuvers else -math.inf
        maneuvers.append(_read_maneuver(reader.maneuver(i, table), i, previous_start_s))
    return tuple(maneuvers)


def _read_maneuver(reader: ScheduleReader, index: int, previous_start_s: float) -> Maneuver:
    """The ``index``-th ``[[maneuver]]`` table (its reader labelled ``maneuver N``), starting after the previous."""
    if not isinstance(reader.data, Mapping):
        raise reader.error(None, None, "expected a table")
    reader.known_keys(None, _MANEUVER_KEYS)
    for key in ("start_s", "duration_s", "position_m"):
        reader.raw(None, key)                       # "missing", before any value is judged
    start = reader.bounded(None, "start_s", low=0.0, high=MAX_SCHEDULE_TIME_S)
    duration = reader.bounded(None, "duration_s", low=0.0, low_open=True, high=MAX_SCHEDULE_TIME_S)
    if start + duration > MAX_SCHEDULE_TIME_S:
        raise reader.error(None, None, f"ends at {start + duration:g} s, after the longest schedule "
                                       f"({MAX_SCHEDULE_TIME_S:g} s)")
    if start <= previous_start_s:
        raise reader.error(None, "start_s", f"start times must increase; {start!r} does not follow "
                                            f"maneuver {index - 1}'s {previous_start_s!r}")
    return Maneuver(start_s=start, duration_s=duration,
                    position_m=reader.vec3(None, "position_m"),
                    velocity_m_s=reader.vec3(None, "velocity_m_s", (0.0, 0.0, 0.0)),
                    acceleration_m_s2=reader.vec3(None, "acceleration_m_s2", (0.0, 0.0, 0.0)))


def _read_limits(reader: ScheduleReader) -> tuple[tuple[str, Any], ...]:
    """The ``[limits]`` table (keys: ``companion.envelope.LIMIT_KEYS`` and ``on_breach``), sorted by key."""
    from companion.envelope import BREACH_ACTIONS, LIMIT_KEYS

    if not isinstance(reader.data.get("limits", {}), Mapping):
        raise reader.error(None, "limits", "expected a [limits] table")
    table = reader.known_keys("limits", set(LIMIT_KEYS) | {"on_breach"})
    out = []
    for key in sorted(table):
        if key == "on_breach":
            value = table[key]
            if not isinstance(value, str) or value.strip().upper() not in BREACH_ACTIONS:
                raise reader.error("limits", key, f"expected one of {', '.join(BREACH_ACTIONS)}, got {value!r}")
            out.append((key, value.strip().upper()))
        else:
            out.append((key, reader.bounded("limits", key, low=0.0)))
    return tuple(out)


#: deepest nesting a schedule file may have before the TOML reader is not even tried
_MAX_NESTING = 64


def read_schedule_file(path: str | Path) -> dict[str, Any]:
    """Read a schedule (or scenario) TOML file through ``companion.config.load_toml``, safely.

    Every failure is a one-line ``ValueError`` starting with the file name: missing or unreadable
    file, invalid TOML, a binary (non UTF-8) file, a file nested too deeply for the reader.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        reason = "file not found" if isinstance(exc, FileNotFoundError) else exc.strerror
        raise ValueError(f"{path}: cannot read schedule file: {reason}") from None
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text (UTF-8) TOML file: byte 0x{raw[exc.start]:02x} at offset "
                         f"{exc.start}") from None
    depth = max_depth = 0
    for ch in raw:                 # brackets/braces, also inside strings: an upper bound is enough
        if ch in (0x5B, 0x7B):
            depth += 1
            max_depth = max(max_depth, depth)
        elif ch in (0x5D, 0x7D):
            depth = max(0, depth - 1)
    if max_depth > _MAX_NESTING:
        raise ValueError(f"{path}: not a schedule file: arrays or tables nested {max_depth} deep "
                         f"(at most {_MAX_NESTING})")
    try:
        return load_toml(path, "schedule file")
    except RecursionError:
        raise ValueError(f"{path}: not a schedule file: nested too deeply to read") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text (UTF-8) TOML file: {exc.reason}") from None


def shaper_for(schedule: Schedule, period_s: float | None = None, g: float = GRAVITY_M_S2):
    """The schedule's input shaper (None for ``kind = "none"``), checked against every maneuver.

    The period is the file's (``period_s``, or ``cable_length_m`` by eq. (2.56)), else ``period_s``.

    Raises
    ------
    ValueError
        No period for a shaped schedule, or ``FILE: maneuver N: duration_s: ...`` for a maneuver
        not longer than the shaper (nothing left for the unshaped quintic, ``T_U <= 0``).
    """
    from companion.shaping import length_range_to_frequency_range_hz, make_shaper

    spec = schedule.shaper
    if spec.kind == "none":
        return None
    if spec.kind == "si":
        rng = spec.frequency_range_hz or length_range_to_frequency_range_hz(spec.cable_length_range_m, g)
        shaper = make_shaper("si", 1.0, zeta=spec.zeta, vtol=spec.vtol, frequency_range_hz=rng)
        _check_durations(schedule, shaper)
        return shaper
    if spec.period_s is not None:
        period = spec.period_s
    elif spec.cable_length_m is not None:
        if not (isinstance(g, (int, float)) and math.isfinite(g) and g > 0):
            raise ValueError(f"g must be a positive number, got {g!r}")
        period = point_mass_period(spec.cable_length_m, g)   # eq. (2.56)
    elif period_s is not None:
        period = period_s
    else:
        raise ValueError(f"{schedule.source}: [shaper]: period_s: a {spec.kind} shaper needs period_s or "
                         "cable_length_m (or the vehicle's T_d, eq. (3.20))")
    shaper = make_shaper(spec.kind, period, zeta=spec.zeta, vtol=spec.vtol)
    _check_durations(schedule, shaper)
    return shaper


def _check_durations(schedule: Schedule, shaper, maneuvers=None) -> None:
    """``FILE: maneuver N: duration_s: ...`` for a maneuver not longer than ``shaper`` (T_U <= 0)."""
    t_s = shaper.duration
    for i, m in enumerate(schedule.maneuvers, start=1):
        if maneuvers is not None and i not in maneuvers:
            continue
        if m.duration_s <= t_s:         # no unshaped quintic is left (T_U <= 0)
            raise ValueError(
                f"{schedule.source}: maneuver {i}: duration_s: {m.duration_s} s must "
                f"exceed the {schedule.shaper.kind} shaper duration T_S = {t_s:.4g} s "
                f"(T_d = {float(shaper.period_s):.4g} s)")


def load_schedule(path: str | Path, period_s: float | None = None, g: float = GRAVITY_M_S2) -> Schedule:
    """Read and validate a schedule TOML file: the one loader of every command.

    With ``period_s`` (the vehicle's T_d) or a period in the file, the maneuvers are also
    checked against the shaper's duration (:func:`shaper_for`), so that a flight never starts
    with a schedule its scheduler would refuse.

    Raises
    ------
    ValueError
        Unreadable, binary or too deeply nested file, invalid TOML, or any field error; the
        message is one line starting with the file name
        (``FILE: maneuver N: field: message``).
    """
    path = Path(path)
    try:
        schedule = Schedule.from_dict(read_schedule_file(path), source=str(path))
        spec = schedule.shaper
        if spec.kind != "none" and (period_s is not None or spec.period_s is not None
                                    or spec.cable_length_m is not None):
            shaper_for(schedule, period_s, g)
    except RecursionError:
        raise ValueError(f"{path}: not a schedule file: nested too deeply to read") from None
    return schedule


class ReplanRejected(SlungloadError, RuntimeError):
    """A maneuver planned in flight failed the validator (``ManeuverScheduler(validator=...)``).

    Attributes: ``maneuver`` (1-based index), ``t_s`` (flight time), ``problems`` (list of str).
    """

    def __init__(self, maneuver: int, t_s: float, problems):
        self.maneuver, self.t_s, self.problems = int(maneuver), float(t_s), list(problems)
        super().__init__(f"replan of maneuver {maneuver} at t = {t_s:.2f} s failed the check: "
                         + "; ".join(self.problems))


@dataclass(frozen=True)
class SchedulerOutput:
    """One reference from :meth:`ManeuverScheduler.reference`.

    Attributes
    ----------
    sample : TrajectorySample
        position, velocity, acceleration, jerk, snap, each (3,), NED, SI.
    maneuver_index : 0 while holding before the first maneuver, else k (1-based)
        of the active maneuver.
    n_maneuvers : number of maneuvers in the schedule.
    maneuvering : True while ``0 <= t_maneuver_s <= duration`` of the active
        maneuver, and for ever after it if it ends with non-zero acceleration.
    t_maneuver_s : ``t_eval = t_global - T_start^k`` [s]; while holding,
        ``t_global - T_start^1`` (negative: time until the first maneuver).
    new_maneuver : True on the call that planned a maneuver.
    trajectory : the active ``ShapedTrajectory``, or None while holding.
    measurement_fallback : names of measured quantities (``"position"``,
        ``"velocity"``, ``"acceleration"``) that were missing or non-finite at
        this call's trigger and were replaced by the reference's; empty otherwise.
    """

    sample: Any
    maneuver_index: int
    n_maneuvers: int
    maneuvering: bool
    t_maneuver_s: float
    new_maneuver: bool
    trajectory: Any
    measurement_fallback: tuple[str, ...] = ()


def _vec3_or_none(value) -> np.ndarray | None:
    if value is None:
        return None
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        return None
    return v


class ManeuverScheduler:
    """Algorithm 4: run a :class:`Schedule`, planning each maneuver when it comes due.

    Parameters
    ----------
    schedule : Schedule
    period_s : float, optional
        Damped period ``T_d`` [s] to design the shaper for, normally the
        vehicle's eq. (3.20) value. Used only when the schedule's ``[shaper]``
        gives neither ``period_s`` nor ``cable_length_m`` (the file wins: a
        schedule may deliberately design for another period).
    g : float
        Gravity [m/s^2] for a ``cable_length_m`` given in the file, eq. (2.56).
    validator : callable, optional
        ``validator(index, trajectory, t_start_s, t_until_s, start_position) -> list of str``,
        called on every plan (``companion.preflight.replan_validator``); a non-empty answer
        raises :class:`ReplanRejected` from :meth:`reference` and the plan is not adopted.
        ``t_until_s`` is the next maneuver's start (None for the last maneuver).

    Raises
    ------
    ValueError
        A shaped schedule with no period from either the file or ``period_s``, or a
        maneuver not longer than the shaper.
    """

    def __init__(self, schedule: Schedule, period_s: float | None = None,
                 g: float = GRAVITY_M_S2, validator=None) -> None:
        if not isinstance(schedule, Schedule):
            raise ValueError(f"schedule must be a Schedule, got {type(schedule).__name__}")
        self.schedule = schedule
        self.validator = validator
        self.shaper = shaper_for(schedule, period_s, g)
        self.period_s: float | None = None if self.shaper is None else float(self.shaper.period_s)
        if self.shaper is not None:
            t_s = self.shaper.duration
            for i, m in enumerate(schedule.maneuvers, start=1):
                if m.duration_s <= 2.0 * t_s:   # T_U = T_F - T_S <= T_S
                    warnings.warn(
                        f"{schedule.source}: maneuver {i}: duration_s {m.duration_s} s leaves the "
                        f"unshaped quintic T_U = {m.duration_s - t_s:.4g} s, not longer than the "
                        f"{schedule.shaper.kind} shaper's T_S = {t_s:.4g} s; the plan will be aggressive "
                        f"(thesis sec. 2.3); durations above {2 * t_s:.4g} s avoid this",
                        UserWarning, stacklevel=2)
        self._r_start: np.ndarray | None = None
        self._index = 0
        self._trajectory = None
        self._t_last = -math.inf
        #: ``[shaper] adapt``: the in-flight T_d estimate to shape the next maneuver with (None: not yet)
        self.adapt = bool(schedule.shaper.adapt)
        self._estimated_period_s: float | None = None
        #: T_d [s] each planned maneuver was shaped with (None: unshaped), in maneuver order
        self.maneuver_periods_s: list[float | None] = []

    # -- properties -----------------------------------------------------------------
    @property
    def n_maneuvers(self) -> int:
        """Number of maneuvers in the schedule."""
        return len(self.schedule.maneuvers)

    @property
    def end_time_s(self) -> float:
        """End of the last maneuver, ``T_start^N + T_F^N`` [s]."""
        return self.schedule.end_time_s

    @property
    def maneuvers_planned(self) -> int:
        """1-based index of the maneuver planned last (0: none yet; the reference holds ``r_start``)."""
        return self._index

    @property
    def start_position(self) -> np.ndarray | None:
        """``r_start`` recorded by :meth:`start` (NED, m), or None before it."""
        return None if self._r_start is None else self._r_start.copy()

    def set_swing_period(self, period_s: float) -> None:
        """Beyond the thesis (``[shaper] adapt = true``): shape maneuvers that come due from now on with
        this damped period ``T_d`` [s] (a confident in-flight estimate); maneuvers already planned keep theirs.
        Ignored for a schedule without ``adapt``.
        """
        p = float(period_s)
        if not (math.isfinite(p) and p > 0.0):
            raise ValueError(f"period_s must be a positive finite number, got {period_s!r}")
        if self.adapt:
            self._estimated_period_s = p

    def _shaper_now(self, index: int):
        """The shaper for maneuver ``index`` (1-based) planned now: the estimate's when adapting."""
        if not self.adapt or self._estimated_period_s is None or self.shaper is None:
            return self.shaper
        from companion.shaping import make_shaper

        spec = self.schedule.shaper
        shaper = make_shaper(spec.kind, self._estimated_period_s, zeta=spec.zeta, vtol=spec.vtol)
        m = self.schedule.maneuvers[index - 1]
        if m.duration_s <= shaper.duration:   # the estimate would leave no unshaped quintic: keep the plan's
            warnings.warn(f"{self.schedule.source}: maneuver {index}: the estimated T_d = "
                          f"{self._estimated_period_s:.4g} s makes the {spec.kind} shaper {shaper.duration:.4g} s "
                          f"long, not shorter than duration_s {m.duration_s} s; shaping with the configured "
                          f"T_d = {self.period_s:.4g} s", UserWarning, stacklevel=3)
            return self.shaper
        return shaper

    def finished(self, t_global: float) -> bool:
        """True once ``t_global`` is past the last maneuver's end."""
        return float(t_global) > self.end_time_s

    # -- Algorithm 4 ------------------------------------------------------------------
    def start(self, start_position) -> None:
        """Record the start position ``r_start`` (Algorithm 4's initialisation) and reset.

        Parameters
        ----------
        start_position : (3,) measured position of the vehicle, NED [m].
        """
        r = _vec3_or_none(start_position)
        if r is None:
            raise ValueError(f"start_position must be 3 finite numbers, got {start_position!r}")
        self._r_start = r
        self._index = 0
        self._trajectory = None
        self._t_last = -math.inf
        self.maneuver_periods_s = []

    def _hold_sample(self):
        from companion.trajectory import TrajectorySample

        z = np.zeros(3)
        return TrajectorySample(self._r_start.copy(), z, z.copy(), z.copy(), z.copy())

    def reference(self, t_global: float, position=None, velocity=None,
                  acceleration=None) -> SchedulerOutput:
        """Reference at ``t_global``; plans a maneuver if one came due.

        Parameters
        ----------
        t_global : time since the start of autonomous flight [s]; must not decrease.
        position, velocity : (3,) measured state, NED [m], [m/s]. Used only on a
            call that triggers a maneuver.
        acceleration : (3,) measured acceleration [m/s^2], or None to use the
            current reference's acceleration (see the module docstring).

        Returns
        -------
        SchedulerOutput
        """
        from companion.trajectory import plan

        if self._r_start is None:
            raise RuntimeError("ManeuverScheduler.start(start_position) must be called first")
        t = float(t_global)
        if not math.isfinite(t):
            raise ValueError(f"t_global must be finite, got {t_global!r}")
        if t < self._t_last:
            raise ValueError(f"t_global went backwards: {t} s after {self._t_last} s")
        self._t_last = t
        maneuvers = self.schedule.maneuvers
        due = sum(1 for m in maneuvers if m.start_s <= t)
        new = False
        fallback: tuple[str, ...] = ()
        if due > self._index:
            # Reference in force now (before re-planning): the fallback for
            # missing measurements and the source of an unmeasured acceleration.
            current = self._sample_active(t)
            p = _vec3_or_none(position)
            v = _vec3_or_none(velocity)
            a = _vec3_or_none(acceleration)
            missing = []
            if p is None:
                p = np.asarray(current.position, dtype=float)
                missing.append("position")
            if v is None:
                v = np.asarray(current.velocity, dtype=float)
                missing.append("velocity")
            if a is None:
                if acceleration is not None:
                    missing.append("acceleration")
                a = np.asarray(current.acceleration, dtype=float)
            fallback = tuple(missing)
            m = maneuvers[due - 1]
            end = {"position": self._r_start + np.asarray(m.position_m),
                   "velocity": np.asarray(m.velocity_m_s, dtype=float),
                   "acceleration": np.asarray(m.acceleration_m_s2, dtype=float)}
            shaper = self._shaper_now(due)
            traj = plan({"position": p, "velocity": v, "acceleration": a},
                        end, m.duration_s, shaper=shaper)
            if self.validator is not None:
                until = maneuvers[due].start_s if due < len(maneuvers) else None
                problems = self.validator(due, traj, m.start_s, until, self._r_start.copy())
                if problems:
                    raise ReplanRejected(due, t, problems)
            self._trajectory = traj
            self._index = due
            while len(self.maneuver_periods_s) < due - 1:   # maneuvers skipped by a late call
                self.maneuver_periods_s.append(None)
            self.maneuver_periods_s.append(None if shaper is None else float(shaper.period_s))
            new = True
        if self._index == 0:
            return SchedulerOutput(self._hold_sample(), 0, self.n_maneuvers, False,
                                   t - maneuvers[0].start_s, False, None, fallback)
        m = maneuvers[self._index - 1]
        t_eval = t - m.start_s
        maneuvering = (0.0 <= t_eval <= m.duration_s) or any(c != 0.0 for c in m.acceleration_m_s2)
        return SchedulerOutput(self._trajectory.sample(t_eval), self._index, self.n_maneuvers,
                               bool(maneuvering), t_eval, new, self._trajectory, fallback)

    def _sample_active(self, t: float):
        if self._index == 0:
            return self._hold_sample()
        return self._trajectory.sample(t - self.schedule.maneuvers[self._index - 1].start_s)
