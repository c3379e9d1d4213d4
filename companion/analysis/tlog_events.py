"""What a companion's tlog says in the vehicle's clock: the vehicle's STATUSTEXT and the UTC of its boot.

A tlog record is the companion's stamp (UTC [us]) and a MAVLink frame. The vehicle's time is that of
its latest state message in the log (``time_boot_ms`` of ATTITUDE, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED; ``time_usec`` of ODOMETRY, HIGHRES_IMU): PX4's boot time, the time base of its
ULog. A STATUSTEXT is placed at the vehicle time of the state message before it (at most one state
period early); its severity (MAV_SEVERITY 0-7) is the ULog log level of the same number.
"""
from __future__ import annotations

import math
from pathlib import Path

#: vehicle state message id -> (its name, the scale of its first field, the boot time, to seconds)
#: ATTITUDE, LOCAL_POSITION_NED, ATTITUDE_QUATERNION: ``uint32 time_boot_ms``;
#: HIGHRES_IMU, ODOMETRY: ``uint64 time_usec``
STATE_TIME_FIELDS = {30: ("ATTITUDE", 1e-3), 32: ("LOCAL_POSITION_NED", 1e-3), 31: ("ATTITUDE_QUATERNION", 1e-3),
                     105: ("HIGHRES_IMU", 1e-6), 331: ("ODOMETRY", 1e-6)}
STATUSTEXT_ID = 253


def _frames(data: bytes):
    """``(stamp [s], system, msgid, payload)`` of each tlog record (8-byte big-endian UTC [us], then a
    MAVLink 1 or 2 frame); stops at the first record that is not one (a tlog cut short)."""
    i, n = 0, len(data)
    while i + 9 < n:
        stamp = int.from_bytes(data[i:i + 8], "big") * 1e-6
        magic = data[i + 8]
        if magic == 0xFD and i + 18 <= n:
            plen, incompat = data[i + 9], data[i + 10]
            sysid = data[i + 13]
            msgid = int.from_bytes(data[i + 15:i + 18], "little")
            start = i + 18
            end = start + plen + 2 + (13 if incompat & 1 else 0)
        elif magic == 0xFE and i + 14 <= n:
            plen = data[i + 9]
            sysid, msgid = data[i + 11], data[i + 13]
            start = i + 14
            end = start + plen + 2
        else:
            return
        if end > n:
            return
        yield stamp, sysid, msgid, data[start:start + plen]
        i = end


def vehicle_messages(tlog: str | Path, own_system: int) -> tuple[list[tuple[float, int, str]], int | None]:
    """``([(vehicle time [s], severity, text), ...], boot UTC [us] or None)`` of the frames in ``tlog``
    that did not come from ``own_system`` (the companion's own frames are in the tlog too).

    The boot UTC is the first state message's tlog stamp minus its vehicle time. Multi-chunk
    STATUSTEXT (``id`` != 0) is joined. A missing tlog gives ``([], None)``."""
    tlog = Path(tlog)
    if not tlog.is_file():
        return [], None
    data = tlog.read_bytes()
    out: list[tuple[float, int, str]] = []
    t_vehicle = math.nan
    boot_utc_us = None
    chunks: dict[int, list] = {}
    for stamp, sysid, msgid, payload in _frames(data):
        if sysid == own_system:
            continue
        if msgid == STATUSTEXT_ID and payload:
            body = payload.ljust(54, b"\0")           # MAVLink 2 drops trailing zero bytes
            severity = body[0]
            text = body[1:51].split(b"\0", 1)[0].decode(errors="replace")
            sid = int.from_bytes(body[51:53], "little")
            if sid:
                part = chunks.setdefault(sid, [t_vehicle, int(severity), ""])
                part[2] += text
                if len(text) < 50:                     # the last chunk is shorter than the field
                    out.append(tuple(chunks.pop(sid)))
            else:
                out.append((t_vehicle, int(severity), text))
            continue
        spec = STATE_TIME_FIELDS.get(msgid)
        if spec is None:
            continue
        width = 4 if spec[1] == 1e-3 else 8
        t = int.from_bytes(payload[:width].ljust(width, b"\0"), "little") * spec[1]
        if boot_utc_us is None and t > 0:
            boot_utc_us = int(round((stamp - t) * 1e6))
        t_vehicle = t if not math.isfinite(t_vehicle) else max(t_vehicle, t)
    out.extend(tuple(p) for p in chunks.values())
    return out, boot_utc_us
