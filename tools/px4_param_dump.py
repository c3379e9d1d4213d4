"""Dump the parameter set of a running PX4 (name, MAVLink type, value) over MAVLink into a CSV file.

``serve`` ships the dump of the real PX4 SITL binary (``sim_bridge/data/px4_sitl_params.csv``) so that
it lists and stores the same parameters with the same defaults as PX4 (dumped from PX4
SITL, not retyped from the module yaml files). The dump is PX4's answer to PARAM_REQUEST_LIST (the
parameters PX4 marks as used, as every ground station sees them); INT32 values are decoded bytewise
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), REAL32 values are written with float32 round-trip
precision.

Usage (a PX4 SITL instance N booted without a parameter file, on ``slungload px4-sim``)::

    python -m tools.px4_param_dump --connect udpout:127.0.0.1:14580+N --out sim_bridge/data/px4_sitl_params.csv
"""
from __future__ import annotations

import argparse
import struct
import sys
import time

import numpy as np
from pymavlink import mavutil

INT_TYPES = (mavutil.mavlink.MAV_PARAM_TYPE_INT8, mavutil.mavlink.MAV_PARAM_TYPE_INT16,
             mavutil.mavlink.MAV_PARAM_TYPE_INT32, mavutil.mavlink.MAV_PARAM_TYPE_UINT8,
             mavutil.mavlink.MAV_PARAM_TYPE_UINT16, mavutil.mavlink.MAV_PARAM_TYPE_UINT32)


def decode(value: float, ptype: int) -> str:
    """The parameter's value as text (bytewise integers, float32-exact reals)."""
    if ptype in INT_TYPES:
        return str(struct.unpack("<i", struct.pack("<f", value))[0])
    return repr(float(np.float32(value)))


def dump(url: str, timeout_s: float = 60.0) -> list[tuple[str, int, str]]:
    """All parameters of the autopilot at ``url`` as (name, MAVLink type, value text), sorted by name."""
    m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    hb = None
    for _ in range(int(timeout_s)):          # a udpout link: say hello first, so PX4 learns where to answer
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.wait_heartbeat(timeout=1.0)
        if hb is not None:
            break
    if hb is None:
        raise RuntimeError(f"no HEARTBEAT on {url}")
    got: dict[str, tuple[int, str]] = {}
    total = None
    end = time.monotonic() + timeout_s
    m.mav.param_request_list_send(m.target_system, m.target_component)
    last_rx = time.monotonic()
    while time.monotonic() < end:
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is None:
            if total is not None and time.monotonic() - last_rx > 2.0:
                missing = [i for i in range(total) if i not in {v[2] for v in got.values()}]
                if not missing:
                    break
                for i in missing[:50]:
                    m.mav.param_request_read_send(m.target_system, m.target_component, b"", i)
            continue
        last_rx = time.monotonic()
        total = msg.param_count
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        got[name] = (msg.param_type, decode(msg.param_value, msg.param_type), msg.param_index)
        if len(got) >= total:
            break
    m.close()
    if total is None or len(got) < total:
        raise RuntimeError(f"got {len(got)} of {total} parameters")
    return sorted((n, t, v) for n, (t, v, _) in got.items())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", required=True, help="pymavlink URL of the PX4 (e.g. udpin:127.0.0.1:14570)")
    p.add_argument("--out", required=True, help="CSV file to write (name,type,value)")
    p.add_argument("--source", default="PX4 SITL", help="what the dump is of (a comment line)")
    a = p.parse_args(argv)
    rows = dump(a.connect)
    with open(a.out, "w", encoding="ascii") as f:
        f.write(f"# {len(rows)} parameters of {a.source}, PARAM_REQUEST_LIST via tools/px4_param_dump.py\n")
        f.write("name,type,value\n")
        for n, t, v in rows:
            f.write(f"{n},{'INT32' if t in INT_TYPES else 'REAL32'},{v}\n")
    print(f"wrote {len(rows)} parameters to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
