"""PX4's failure handling that the emulated autopilot applies in flight, no I/O.

* Ground impact (slungload's rule, PX4 has no crash detector of its own): the lowest
  landing-gear foot reaching the ground plane faster than SLG_CRASH_SPD is a crash.
* Attitude failure detector (PX4 ``src/modules/commander/failure_detector``):
  |roll| > FD_FAIL_R or |pitch| > FD_FAIL_P for FD_FAIL_R_TTRI / FD_FAIL_P_TTRI.
* Geofence (PX4 ``src/modules/navigator/geofence``): beyond GF_MAX_HOR_DIST from home or
  GF_MAX_VER_DIST above it (0 = off), or against the uploaded fence plan (outside every
  inclusion polygon/circle when there is one, or inside an exclusion one), once per breach,
  GF_ACTION (0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land).
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import quat_to_euler, quat_to_rotation

#: lowest foot this close to the ground counts as touching [m]
CONTACT_TOLERANCE_M = 0.003
#: GF_ACTION values and what the vehicle says
GF_ACTIONS = {1: "warning only", 2: "holding", 3: "returning", 4: "terminating", 5: "landing"}


class FailureMonitor:
    """Ground contact and impact, attitude failure, geofence breach (see module docstring).

    Parameters
    ----------
    ground_z_m : float or None
        NED z of the ground plane (None: no ground, no impact).
    gear_height_m, gear_half_width_m : float
        Landing-gear feet at ``(+-w, +-w, h)`` in the body frame (FRD).
    """

    def __init__(self, ground_z_m: float | None, gear_height_m: float, gear_half_width_m: float):
        self.ground_z_m = ground_z_m
        self.gear = (gear_height_m, gear_half_width_m)
        self._in_contact = False
        self._vz_prev = 0.0
        self._fd_since: list[float | None] = [None, None]
        self._fence_breached = False
        self.fence_shapes: list = []

    def reset(self, on_ground: bool) -> None:
        self._in_contact = on_ground
        self._vz_prev = 0.0
        self._fd_since = [None, None]
        self._fence_breached = False

    def touching(self, state) -> bool:
        """True while a landing-gear foot is on the ground."""
        if self.ground_z_m is None:
            return False
        h, w = self.gear
        R = quat_to_rotation(state.quad_quaternion)
        z = float(state.quad_position[2])
        low = max(z + float(R[2] @ np.array([bx, by, h])) for bx in (w, -w) for by in (w, -w))
        return low >= self.ground_z_m - CONTACT_TOLERANCE_M

    def impact_speed(self, state) -> float | None:
        """The vertical speed [m/s] of a touchdown that happens now, else None."""
        vz = float(state.quad_velocity[2])
        touching = self.touching(state)
        speed = max(vz, self._vz_prev) if touching and not self._in_contact else None
        self._in_contact = touching
        self._vz_prev = vz
        return speed

    def attitude_failure(self, t_s: float, state, params) -> str | None:
        """A description of the failure when roll or pitch stayed beyond its limit long enough, else None."""
        roll, pitch, _ = quat_to_euler(state.quad_quaternion)
        for i, (name, angle, lim, ttri) in enumerate(
                (("roll", roll, params["FD_FAIL_R"], params["FD_FAIL_R_TTRI"]),
                 ("pitch", pitch, params["FD_FAIL_P"], params["FD_FAIL_P_TTRI"]))):
            if lim > 0 and abs(math.degrees(angle)) > lim:
                if self._fd_since[i] is None:
                    self._fd_since[i] = t_s
                if t_s - self._fd_since[i] >= ttri - 1e-9:
                    return f"{name} {math.degrees(angle):.0f} deg"
            else:
                self._fd_since[i] = None
        return None

    def set_fence(self, items, home) -> None:
        """The uploaded fence plan as local shapes: (inclusion?, polygon (n, 2) NED m or None, centre, radius)."""
        shapes = []
        k = 0
        items = list(items)
        while k < len(items):
            it = items[k]
            cmd = int(it.command)
            if cmd in (5003, 5004):          # MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION
                c = np.array(home.project(it.x * 1e-7, it.y * 1e-7))
                shapes.append((cmd == 5003, None, c, float(it.param1)))
                k += 1
            elif cmd in (5001, 5002):        # POLYGON_VERTEX_INCLUSION / _EXCLUSION
                n = max(int(round(it.param1)), 1)
                pts = np.array([home.project(g.x * 1e-7, g.y * 1e-7) for g in items[k:k + n]])
                shapes.append((cmd == 5001, pts, None, 0.0))
                k += n
            else:
                k += 1
        self.fence_shapes = shapes

    def outside_fence(self, north_m: float, east_m: float) -> bool:
        """PX4's polygon rule: outside when inclusion shapes exist and none contains the point, or when an
        exclusion shape contains it."""
        shapes = getattr(self, "fence_shapes", [])
        inside_incl, any_incl = False, False
        for incl, poly, centre, radius in shapes:
            inside = (_in_polygon(poly, north_m, east_m) if poly is not None
                      else math.hypot(north_m - centre[0], east_m - centre[1]) <= radius)
            if incl:
                any_incl = True
                inside_incl = inside_incl or inside
            elif inside:
                return True
        return any_incl and not inside_incl

    def geofence_action(self, state, params) -> int | None:
        """GF_ACTION on a new breach (0: none configured), else None."""
        r = state.quad_position
        hor, ver = params["GF_MAX_HOR_DIST"], params["GF_MAX_VER_DIST"]
        out = ((hor > 0 and math.hypot(r[0], r[1]) > hor) or (ver > 0 and -float(r[2]) > ver)
               or self.outside_fence(float(r[0]), float(r[1])))
        if not out:
            self._fence_breached = False
            return None
        if self._fence_breached:
            return None
        self._fence_breached = True
        return int(params["GF_ACTION"])


def _in_polygon(pts: np.ndarray, x: float, y: float) -> bool:
    """Even-odd ray casting (PX4 ``Geofence::insidePolygon``'s rule) in the local plane."""
    inside = False
    n = len(pts)
    for i in range(n):
        (x1, y1), (x2, y2) = pts[i], pts[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1) + x1:
            inside = not inside
    return inside
