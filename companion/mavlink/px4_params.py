"""Read a few PX4 parameters at connect (MAVLink parameter protocol: PARAM_REQUEST_READ -> PARAM_VALUE).

Used for the envelope's PX4 limits (``companion.envelope.PX4_PARAMS``: MPC_XY_VEL_MAX,
MPC_Z_VEL_MAX_UP/DN, MPC_TILTMAX_AIR, MC_ROLLRATE_MAX, MC_PITCHRATE_MAX). All requests go out at
once and are repeated once for the names not answered; a parameter the vehicle does not have
(PX4 does not answer an unknown name) is simply absent from the result, and the envelope uses
PX4's default for it. These are REAL32 parameters, whose PARAM_VALUE.param_value is the value.
"""
from __future__ import annotations

import asyncio
import math
import time


async def read_params(vlink, names, timeout_s: float = 0.6) -> dict[str, float]:
    """``{name: value}`` for the ``names`` the vehicle answered within ``timeout_s`` (wall clock)."""
    wanted = {str(n) for n in names}
    got: dict[str, float] = {}
    state = {"active": True}

    def listener(msg):
        if not state["active"] or msg.get_type() != "PARAM_VALUE":
            return
        if vlink.target_system is not None and msg.get_srcSystem() != vlink.target_system:
            return
        pid = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        pid = pid.rstrip("\x00")
        if pid in wanted and math.isfinite(msg.param_value):
            got[pid] = float(msg.param_value)

    vlink.link.add_listener(listener)
    try:
        sysid, compid = vlink.target_system or 1, vlink.target_component or 1
        t0 = time.monotonic()
        for attempt in range(2):
            for name in sorted(wanted - set(got)):
                vlink.send(vlink.mav.param_request_read_encode(sysid, compid, name.encode(), -1))
            deadline = t0 + timeout_s * (attempt + 1) / 2
            while time.monotonic() < deadline and not wanted <= set(got):
                await asyncio.sleep(0.01)
            if wanted <= set(got):
                break
    finally:
        state["active"] = False
    return got
