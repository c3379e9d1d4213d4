"""Reading flight logs for analysis: PX4's ULog (pyulog, the reader Flight Review uses), the companion's
``flight.ulg`` (``companion.ulog``) and ``history.csv``, with clear errors naming the file.

Every reader returns plain arrays; times stay in the log's clock (a ULog's ``timestamp`` [us] is
PX4's boot time; the companion's ``vehicle_t_s`` is the same clock, stamped from the vehicle's
telemetry).
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import Iterable

import numpy as np
from companion.errors import SlungloadError


class LogError(SlungloadError, ValueError):
    """A log that cannot be read (missing, not a ULog, cut before its data); the message names the file."""


def open_ulog(path: str | Path, topics: Iterable[str] | None = None):
    """A ``pyulog.ULog`` of ``path`` (only ``topics`` loaded when given).

    Raises :class:`LogError` for a missing file, a file that is not a ULog (wrong header or
    definitions) or one without any data message."""
    from pyulog import ULog
    from pyulog.core import ULogException
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(7)
        if magic != b"ULog\x01\x12\x35":
            raise LogError(f"{path}: not a ULog file (its first bytes are not the ULog magic)")
        ulog = ULog(str(path), list(topics) if topics is not None else None)
    except LogError:
        raise
    except (ULogException, OSError, ValueError, KeyError, IndexError, struct.error) as exc:
        raise LogError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    if not ulog.data_list:
        what = "any data" if topics is None else "data of " + ", ".join(topics)
        raise LogError(f"{path}: a ULog without {what} (cut short, or not a flight log)")
    return ulog


def topic(ulog, name: str, path: str | Path = "", multi_id: int = 0) -> dict[str, np.ndarray]:
    """The fields of topic ``name`` (instance ``multi_id``) as arrays; :class:`LogError` if absent."""
    for d in ulog.data_list:
        if d.name == name and d.multi_id == multi_id:
            return d.data
    raise LogError(f"{path}: no topic {name!r} in the ULog")


def has_topic(ulog, name: str) -> bool:
    return any(d.name == name for d in ulog.data_list)


def read_flight_ulog(path: str | Path) -> dict[str, np.ndarray]:
    """The history columns of a companion ``flight.ulg`` (``companion.ulog.write_flight_ulog``): every field
    of every ``slungload_*`` topic under its own name, in the row order of history.csv."""
    ulog = open_ulog(path)
    out: dict[str, np.ndarray] = {}
    for d in ulog.data_list:
        if not d.name.startswith("slungload_"):
            continue
        for f in d.field_data:
            if f.field_name != "timestamp":
                out[f.field_name] = np.asarray(d.data[f.field_name], dtype=float)
    if not out:
        raise LogError(f"{path}: no slungload_* topics (not a companion flight.ulg)")
    return out


def read_companion_history(folder: str | Path) -> tuple[dict[str, np.ndarray], Path]:
    """The companion's history from ``folder``: ``flight.ulg`` if there, else ``history.csv``."""
    from companion.flightlog import read_history_csv
    folder = Path(folder)
    if not folder.is_dir():
        raise LogError(f"{folder}: no such directory")
    ulg, csv = folder / "flight.ulg", folder / "history.csv"
    if ulg.is_file():
        return read_flight_ulog(ulg), ulg
    if csv.is_file():
        try:
            return read_history_csv(csv), csv
        except (ValueError, OSError) as exc:
            raise LogError(str(exc)) from None
    raise LogError(f"{folder}: neither flight.ulg nor history.csv (a companion log directory of fly/hitl)")
