"""The companion's flight as a ULog (``flight.ulg``), the log format of PX4, Flight Review and PlotJuggler.

Written from PX4's ULog file-format specification (docs.px4.io, "ULog File Format", file version 1):
little endian throughout; a 16-byte header (magic ``ULog`` 0x01 0x12 0x35, version, start timestamp
[us]); the definitions section: the flag-bits message ``B`` first, then formats ``F``
(``name:type field;...``), information ``I`` (``"type key"`` + value) and parameters ``P``
(``int32_t`` or ``float``); the data section from the first subscription ``A`` on: data ``D``
(``msg_id`` then the fields in format order) and logged strings ``L`` (``log_level`` as the ASCII
digit of the Linux level, ``'0'`` EMERG .. ``'7'`` DEBUG, then ``timestamp`` [us], then the text), in
time order. Every format starts with ``uint64_t timestamp`` (PlotJuggler reads a data message's
first eight bytes as its time stamp); the other fields are ``double``, so the values are those of
history.csv bit for bit.

Why not a library: pyulog 1.3 (the maintained reader, also used by Flight Review) has
``ULog.write_ulog``, but only serialises a ``ULog`` parsed from a file; building one needs its
private parsing objects (``_message_formats``, ``_MessageAddLogged``), and it holds the whole log in
memory. This writer streams: constant memory, one history row at a time.

Layout of ``flight.ulg`` (:func:`write_flight_ulog`): each history column (names and units of
``companion.history_schema``) becomes the field of the same name in one of the topics of
:data:`FLIGHT_TOPICS` (``slungload_quad.quad_x_m``); every history row is one sample of each topic,
stamped with the row's ``vehicle_t_s`` (the vehicle's clock: PX4's boot time, the time base of
PX4's own ULog), or ``t_s`` in a history without it. The flight's parameters are ULog parameters,
the vehicle's STATUSTEXT and the companion's events logged strings at their vehicle time.

Pure I/O of a log writer (like ``companion.flightlog``); the file is written beside the target
and renamed into place.
"""
from __future__ import annotations

import csv
import math
import struct
from pathlib import Path
from typing import BinaryIO, Iterable, Mapping, Sequence

import numpy as np

from companion import history_schema as hs

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1

#: ULog log levels (the ASCII digits of the Linux kernel levels) by MAVLink MAV_SEVERITY (same numbering)
LOG_LEVELS = {"EMERGENCY": 0, "ALERT": 1, "CRITICAL": 2, "ERROR": 3, "WARNING": 4, "NOTICE": 5, "INFO": 6,
              "DEBUG": 7}

_VALUE_TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
                "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?"}


class ULogWriter:
    """A ULog file written in order: definitions (info, parameters, formats), then data.

    >>> w = ULogWriter(fh, start_timestamp_us=0)
    >>> w.info("sys_name", "slungload"); w.parameter("rate_hz", 100)
    >>> w.format("topic", ["x_m"]); tid = w.subscribe("topic")
    >>> w.data(tid, 1000, [1.5]); w.log(6, 1000, "hello")

    Formats take ``double`` fields after the mandatory ``uint64_t timestamp``. Calling a definition
    method after the first :meth:`subscribe` raises (the spec puts definitions before data).
    """

    def __init__(self, fh: BinaryIO, start_timestamp_us: int):
        self._fh = fh
        self._formats: dict[str, struct.Struct] = {}
        self._subs: dict[int, struct.Struct] = {}
        self._data_started = False
        fh.write(MAGIC + struct.pack("<BQ", FILE_VERSION, int(start_timestamp_us)))
        # flag bits: no compat flags, no incompat flags (no appended data), no appended offsets
        self._message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))

    def _message(self, kind: str, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ValueError(f"ULog message {kind!r} of {len(payload)} bytes (at most 65535)")
        self._fh.write(struct.pack("<HB", len(payload), ord(kind)) + payload)

    def _definition(self, what: str) -> None:
        if self._data_started:
            raise ValueError(f"ULog: {what} after the data section started")

    @staticmethod
    def _key_value(type_name: str, key: str, value) -> bytes:
        if type_name.startswith("char["):
            raw = str(value).encode()
            type_name = f"char[{len(raw)}]"
        else:
            raw = struct.pack("<" + _VALUE_TYPES[type_name], value)
        k = f"{type_name} {key}".encode()
        if len(k) > 255:
            raise ValueError(f"ULog key too long: {key!r}")
        return struct.pack("<B", len(k)) + k + raw

    def info(self, key: str, value, type_name: str | None = None) -> None:
        """An information message: a string (``char[len]``) or a number of ``type_name``."""
        self._definition("info")
        if type_name is None:
            type_name = "char[]" if isinstance(value, str) else ("int32_t" if isinstance(value, int) else "float")
        self._message("I", self._key_value(type_name, key, value))

    def parameter(self, name: str, value: int | float) -> None:
        """A parameter: ``int32_t`` for ints and bools, ``float`` otherwise (ULog has no other)."""
        self._definition("parameter")
        if isinstance(value, bool) or isinstance(value, int):
            self._message("P", self._key_value("int32_t", name, int(value)))
        else:
            self._message("P", self._key_value("float", name, float(value)))

    def format(self, name: str, fields: Sequence[str]) -> None:
        """The format of topic ``name``: ``uint64_t timestamp`` then a ``double`` per field."""
        self._definition("format")
        if name in self._formats:
            raise ValueError(f"ULog: format {name!r} defined twice")
        for f in fields:
            if not f or any(c in f for c in " ;:[]") or f == "timestamp":
                raise ValueError(f"ULog: bad field name {f!r} in {name!r}")
        text = f"{name}:uint64_t timestamp;" + "".join(f"double {f};" for f in fields)
        self._message("F", text.encode())
        self._formats[name] = struct.Struct("<HQ" + "d" * len(fields))

    def subscribe(self, name: str, multi_id: int = 0) -> int:
        """Start logging topic ``name`` (an ``A`` message); returns its ``msg_id``."""
        if name not in self._formats:
            raise ValueError(f"ULog: no format {name!r}")
        self._data_started = True
        msg_id = len(self._subs)
        self._message("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        self._subs[msg_id] = self._formats[name]
        return msg_id

    def data(self, msg_id: int, timestamp_us: int, values: Sequence[float]) -> None:
        """One sample of subscription ``msg_id``."""
        self._message("D", self._subs[msg_id].pack(msg_id, int(timestamp_us), *values))

    def data_block(self, timestamps_us: np.ndarray, topics: Sequence[tuple[int, np.ndarray]]) -> np.ndarray:
        """Data messages of many samples at once, as a packed record array (``.tobytes()`` writes them):
        record ``i`` holds sample ``i`` of every topic ``(msg_id, values (n, fields))``, in that order."""
        fields: list = []
        for j, (msg_id, vals) in enumerate(topics):
            if self._subs[msg_id].size != 2 + 8 + 8 * vals.shape[1]:
                raise ValueError(f"ULog: {vals.shape[1]} values for subscription {msg_id}")
            fields += [(f"size{j}", "<u2"), (f"kind{j}", "u1"), (f"id{j}", "<u2"), (f"t{j}", "<u8"),
                       (f"v{j}", "<f8", (vals.shape[1],))]
        rec = np.zeros(len(timestamps_us), dtype=np.dtype(fields))
        for j, (msg_id, vals) in enumerate(topics):
            rec[f"size{j}"] = self._subs[msg_id].size
            rec[f"kind{j}"] = ord("D")
            rec[f"id{j}"] = msg_id
            rec[f"t{j}"] = timestamps_us
            rec[f"v{j}"] = vals
        return rec

    def log(self, level: int, timestamp_us: int, text: str) -> None:
        """A logged string at ``level`` (0 EMERGENCY .. 7 DEBUG, as MAV_SEVERITY)."""
        self._data_started = True
        level = min(7, max(0, int(level)))
        self._message("L", struct.pack("<BQ", ord("0") + level, int(timestamp_us)) + text.encode()[:65000])


#: topic -> the history columns it may hold (in this order); columns named nowhere go to ``slungload_flight``
FLIGHT_TOPICS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("slungload_flight", ("t_s", "vehicle_t_s", "maneuvering", "maneuver_index", "camera_ok",
                          "true_payload_age_s")),
    ("slungload_quad", tuple(hs.rigid_body_columns("quad"))),
    ("slungload_payload", tuple(hs.rigid_body_columns("payload") + ["swing_angle_deg", "swing_angle_est_deg"])),
    ("slungload_payload_estimate", tuple(hs.position_columns("payload_est") + hs.velocity_columns("payload_est"))),
    ("slungload_reference", tuple(hs.position_columns("ref") + hs.velocity_columns("ref")
                                  + hs.acceleration_columns("ref") + ["xy_error_m", "ref_swing_angle_deg"])),
    ("slungload_control", tuple(list(hs.CONTROL_COLUMNS) + ["thrust_normalized"])),
    ("slungload_motors", tuple(hs.indexed("motor_rpm_{}", hs.N_MOTORS) + hs.indexed("motor_thrust_{}_N", hs.N_MOTORS)
                               + hs.cable_tension_columns(8))),
)
_CATCH_ALL = "slungload_flight"


def topic_layout(columns: Sequence[str]) -> list[tuple[str, list[str]]]:
    """The topics of a history with ``columns`` and the columns of each (topics without one are left out)."""
    home = {c: topic for topic, cols in FLIGHT_TOPICS for c in cols}
    out: dict[str, list[str]] = {topic: [] for topic, _ in FLIGHT_TOPICS}
    for c in columns:
        out[home.get(c, _CATCH_ALL)].append(c)
    return [(topic, cols) for topic, cols in out.items() if cols]


def _timestamp_us(t_s: float) -> int:
    return int(round(t_s * 1e6))


def write_flight_ulog(path: str | Path, history_csv: str | Path, *, parameters: Mapping[str, int | float] = {},
                      info: Mapping[str, object] = {},
                      messages: Iterable[tuple[float, int, str]] = ()) -> Path:
    """Write ``path`` (``flight.ulg``) from a history CSV, streamed row by row (memory: one chunk of 4096 rows).

    ``parameters``: ULog parameters (name -> int or float). ``info``: information messages
    (strings, ints; an int key ending in ``_us`` is written ``uint64_t``, as PX4's ``boot_time_utc_us``).
    ``messages``: ``(vehicle time [s], level 0-7, text)``; a message without a finite time is
    stamped with the first sample's time. The time of each row is its ``vehicle_t_s`` (``t_s``
    when the history has no vehicle clock); a row whose time is not finite or goes backwards takes
    the previous row's (ULog data is in time order). A last line cut short (a killed flight) is
    left out, as ``companion.flightlog.read_history_csv`` does.
    """
    from companion.flightlog import atomic_file
    path, history_csv = Path(path), Path(history_csv)
    with open(history_csv, newline="") as fh:
        reader = csv.reader(fh)
        names = next(reader, None)
        if not names:
            raise ValueError(f"{history_csv}: empty history file")
        time_col = names.index("vehicle_t_s") if "vehicle_t_s" in names else names.index("t_s")
        first_row = next(reader, None)
        t_first = _row_time(first_row, time_col) if first_row else math.nan
        msgs = sorted(((_timestamp_us(t) if math.isfinite(t) else None, lvl, txt) for t, lvl, txt in messages),
                      key=lambda m: -1 if m[0] is None else m[0])
        t0_candidates = [_timestamp_us(t_first)] if math.isfinite(t_first) else []
        t0_candidates += [m[0] for m in msgs if m[0] is not None][:1]
        t0 = min(t0_candidates) if t0_candidates else 0
        msgs = [(t0 if t is None else t, lvl, txt) for t, lvl, txt in msgs]
        layout = topic_layout(names)
        with atomic_file(path, "wb") as out:
            w = ULogWriter(out, t0)
            for key, value in info.items():
                w.info(key, value, "uint64_t" if isinstance(value, int) and key.endswith("_us") else None)
            for name, value in parameters.items():
                w.parameter(name, value)
            for topic, cols in layout:
                w.format(topic, cols)
            subs = [(w.subscribe(topic), [names.index(c) for c in cols]) for topic, cols in layout]
            rows = [first_row] if first_row else []
            k, last_us = 0, t0
            for vals in _chunks(_chain(rows, reader), len(names)):
                t = vals[:, time_col]
                t_us = _monotonic_us(t, last_us)
                block = w.data_block(t_us, [(msg_id, vals[:, idx]) for msg_id, idx in subs])
                start = 0
                while k < len(msgs) and msgs[k][0] <= t_us[-1]:
                    pos = int(np.searchsorted(t_us, msgs[k][0], side="left"))
                    out.write(block[start:pos].tobytes())
                    w.log(msgs[k][1], msgs[k][0], msgs[k][2])
                    start, k = pos, k + 1
                out.write(block[start:].tobytes())
                last_us = int(t_us[-1])
            for t_us_msg, lvl, txt in msgs[k:]:
                w.log(lvl, max(t_us_msg, last_us), txt)
    return path


def _chunks(rows, n_cells: int, size: int = 4096):
    """``(rows, n_cells)`` float arrays of ``size`` rows at most; stops at a row cut short (a killed flight)."""
    buf = []
    for row in rows:
        if len(row) != n_cells:
            break
        buf.append(row)
        if len(buf) == size:
            yield np.array(buf, dtype=float)
            buf = []
    if buf:
        yield np.array(buf, dtype=float)


def _monotonic_us(t_s: np.ndarray, last_us: int) -> np.ndarray:
    """Times [s] as ULog timestamps [us]: a non-finite time takes the one before it, and none goes back."""
    finite = np.isfinite(t_s)
    raw = np.where(finite, np.round(np.where(finite, t_s, 0.0) * 1e6), float(last_us))
    idx = np.maximum.accumulate(np.where(finite, np.arange(len(t_s)), 0))
    filled = np.where(finite[idx], raw[idx], float(last_us))
    return np.maximum.accumulate(np.maximum(filled, float(last_us))).astype(np.uint64)


def _row_time(row: Sequence[str] | None, col: int) -> float:
    try:
        return float(row[col])
    except (TypeError, ValueError, IndexError):
        return math.nan


def _chain(first: list, rest):
    yield from first
    yield from rest


def flat_parameters(obj, prefix: str = "") -> dict[str, int | float]:
    """The numbers of a (nested) parameter dataclass as flat ULog parameters: ``cables_0_unstretched_length_m``,
    vectors as ``quad_attachment_m_0`` ...; strings and other values are left out."""
    import dataclasses
    out: dict[str, int | float] = {}

    def add(name: str, v) -> None:
        if isinstance(v, bool) or isinstance(v, int):
            out[name] = int(v)
        elif isinstance(v, float):
            if math.isfinite(v):
                out[name] = v
        elif dataclasses.is_dataclass(v):
            for f in dataclasses.fields(v):
                add(f"{name}_{f.name}" if name else f.name, getattr(v, f.name))
        elif isinstance(v, (tuple, list)):
            for i, x in enumerate(v):
                add(f"{name}_{i}", x)

    add(prefix, obj)
    return out

