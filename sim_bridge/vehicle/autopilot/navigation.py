"""The setpoints of the emulated PX4's modes, for either cascade (a mixin of ``EmulatedAutopilot``). No I/O.

PX4's flight_mode_manager / navigator side: the trajectory setpoint each mode
flies (TAKEOFF, HOLD, LAND, MISSION, RTL, orbit: a jerk-limited virtual setpoint,
:mod:`smoothing`; OFFBOARD: the client's setpoint raw, as PX4), the heading
(MPC_YAWRAUTO_MAX), the speed limits of the autonomous modes, and the references
the thesis cascade flies for HOLD / TAKEOFF / LAND / OFFBOARD. The state these
methods read and write is the autopilot's (``mode``, ``_task``, ``_target``, ...).
"""
from __future__ import annotations

import math

import numpy as np

from companion.control.interface import Reference
from companion.mavlink.px4_modes import Px4Mode
from sim_bridge.vehicle.autopilot.setpoints import SEV_INFO, Event, PositionSetpoint
from sim_bridge.vehicle.autopilot.smoothing import SmoothingLimits
from sim_bridge.vehicle.autopilot.tasks import NavigatorTask

#: takeoff ramp of the vertical speed limit [s] (PX4's MPC_TKO_RAMP_T default)
TAKEOFF_RAMP_S = 3.0
#: PX4 navigator's braking-distance delay [s]: the acceleration ramp's ``accel_delay_max / jerk`` with
#: ``accel_delay_max = 0.6 MPC_JERK_AUTO`` (Navigator::calculate_breaking_stop)
BRAKING_DELAY_S = 0.6


def braking_stop_position(position, velocity, params) -> np.ndarray:
    """Where a multicopter's HOLD (AUTO.LOITER) holds when entered while moving, NED [m].

    PX4's navigator does not hold where the mode was entered ("otherwise the vehicle will overshoot
    and go back"): it places the loiter point the braking distance ahead along the horizontal
    velocity, ``d = v (v / (2 MPC_ACC_HOR) + 0.6 s)`` (TrajMath's computeBrakingDistanceFromVelocity
    with PX4's arguments), at the current altitude. Measured on PX4 v1.17 SITL (differential scenarios
    ``hold_from_3m_s``, ``hold_from_6m_s``): from 3.2 m/s it comes to rest 3.73 m ahead (formula
    3.63 m), from 6.3 m/s 10.7 m ahead (10.4 m).
    """
    r = np.asarray(position, dtype=float).copy()
    v_h = np.asarray(velocity, dtype=float)[:2]
    speed = float(np.hypot(v_h[0], v_h[1]))
    if speed > 1e-3:
        d = speed * (speed / (2.0 * float(params["MPC_ACC_HOR"])) + BRAKING_DELAY_S)
        r[:2] += v_h / speed * d
    return r


class Navigation:
    """Mode setpoints (mixed into :class:`sim_bridge.vehicle.autopilot.core.EmulatedAutopilot`)."""

    def _limits(self) -> SmoothingLimits:
        p = self.params
        cruise = self._speed_override or self.mission.speed_m_s if self.mode == "MISSION" else self._speed_override
        # speeds capped by the absolute limits MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_*, acceleration by MPC_ACC_HOR_MAX
        return SmoothingLimits(min(cruise or p["MPC_XY_CRUISE"], p["MPC_XY_VEL_MAX"]),
                               min(p["MPC_Z_V_AUTO_UP"], p["MPC_Z_VEL_MAX_UP"]),
                               min(p["MPC_Z_V_AUTO_DN"], p["MPC_Z_VEL_MAX_DN"]),
                               min(p["MPC_ACC_HOR"], p["MPC_ACC_HOR_MAX"]), p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"],
                               p["MPC_JERK_AUTO"])

    def _auto_yaw(self, dt: float, state, target_yaw: float, towards: np.ndarray | None) -> tuple[float, float]:
        """Heading setpoint moved towards ``target_yaw`` (NaN: face ``towards``) at most MPC_YAWRAUTO_MAX."""
        r = np.asarray(state.quad_position, dtype=float)
        if not math.isfinite(target_yaw) and towards is not None and math.hypot(*(towards[0:2] - r[0:2])) > 2.0:
            target_yaw = math.atan2(towards[1] - r[1], towards[0] - r[0])
        if not math.isfinite(target_yaw):
            return self._yaw_sp, 0.0
        rate = math.radians(self.params["MPC_YAWRAUTO_MAX"])
        err = math.remainder(target_yaw - self._yaw_sp, 2 * math.pi)
        step = max(-rate * dt, min(rate * dt, err))
        self._yaw_sp = math.remainder(self._yaw_sp + step, 2 * math.pi)
        return self._yaw_sp, (step / dt if dt > 0 else 0.0) if abs(err) > rate * dt else 0.0

    def _auto_setpoint(self, t_s: float, dt: float, state, events: list):
        """(pos, vel, acc, yaw, yawspeed) of the autonomous task; NaN where uncontrolled."""
        r = np.asarray(state.quad_position, dtype=float)
        lim = self._limits()
        task = self._task
        yaw_target = self._hold_yaw
        if task == NavigatorTask.TAKEOFF:
            lim = SmoothingLimits(lim.speed_xy_m_s, self.params["MPC_TKO_SPEED"], lim.speed_down_m_s,
                                  lim.acc_xy_m_s2, lim.acc_up_m_s2, lim.acc_down_m_s2, lim.jerk_m_s3)
            if (abs(self.smoother.position[2] - self._takeoff_target_z) < 0.05
                    and abs(r[2] - self._takeoff_target_z) < self.params["NAV_MC_ALT_RAD"]):
                # the virtual setpoint arrived and the vehicle is close: HOLD there (the trajectory goes on smoothly)
                self.mode, self._task, task = Px4Mode.HOLD, NavigatorTask.HOLD, NavigatorTask.HOLD
                self.mode_entered_s = t_s
                # (PX4 says nothing here: its "Takeoff detected" came at lift-off)
        nav = None
        if task == NavigatorTask.MISSION:
            nav = self.mission.step(t_s, r, self.home, self.params)
            if nav.kind == "rtl":
                self._enter("RTL", t_s, state)
                task = NavigatorTask.RTL
            else:
                self._target = nav.target
                yaw_target = nav.yaw_rad
                if math.isfinite(nav.climb_speed_m_s):
                    lim = SmoothingLimits(lim.speed_xy_m_s, nav.climb_speed_m_s, lim.speed_down_m_s,
                                          lim.acc_xy_m_s2, lim.acc_up_m_s2, lim.acc_down_m_s2, lim.jerk_m_s3)
        if task == NavigatorTask.RTL:
            nav = self.rtl.step(t_s, r, self.params)
            self._target = nav.target
            yaw_target = math.nan
        if task == "land" or (nav is not None and nav.kind == "land"):
            return self._land_setpoint(state)
        if task == NavigatorTask.ORBIT and self._orbit is not None:
            pos, vel, acc, yaw = self._orbit.setpoint(dt)
            if float(np.linalg.norm(self.smoother.position - pos)) > 0.5:     # get onto the circle first
                p, v, a = self.smoother.update(dt, pos, lim)
                y, ys = self._auto_yaw(dt, state, yaw, None)
                return p, v, a, y, ys
            self.smoother.reset(pos, vel)
            y, ys = self._auto_yaw(dt, state, yaw, None)
            return pos, vel, acc, y, ys
        if self._liftoff_s > -math.inf and t_s - self._liftoff_s < TAKEOFF_RAMP_S:
            k = max((t_s - self._liftoff_s) / TAKEOFF_RAMP_S, 0.1)
            lim = SmoothingLimits(lim.speed_xy_m_s, lim.speed_up_m_s * k, lim.speed_down_m_s,
                                  lim.acc_xy_m_s2, lim.acc_up_m_s2, lim.acc_down_m_s2, lim.jerk_m_s3)
        br = self._braking
        if br is not None:
            if task == NavigatorTask.HOLD and np.array_equal(self._target, br.target):
                p, v, a = br.update(dt)                  # HOLD entered while moving: PX4's brake onto the point
                if not br.done:
                    y, ys = self._auto_yaw(dt, state, yaw_target, None)
                    return p, v, a, y, ys
                self.smoother.reset(p)
            else:                                        # a new target (reposition, sticks): smoothly from here
                self.smoother.reset(br.position, br.velocity)
            self._braking = None
        p, v, a = self.smoother.update(dt, self._target, lim)
        towards = self._target if task in (NavigatorTask.MISSION, NavigatorTask.RTL) else None
        y, ys = self._auto_yaw(dt, state, yaw_target, towards)
        return p, v, a, y, ys

    def _land_setpoint(self, state):
        """AUTO.LAND: hold the horizontal position, descend at the altitude-dependent landing speed."""
        self._landing = True
        p = self.params
        alt = -float(state.quad_position[2])
        a1, a2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        v_fast, v_slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
        if alt <= a2:
            vz = v_slow
        elif alt >= a1 or a1 <= a2:
            vz = v_fast
        else:
            vz = v_slow + (v_fast - v_slow) * (alt - a2) / (a1 - a2)
        pos = np.array([self._target[0], self._target[1], np.nan])
        vel = np.array([np.nan, np.nan, vz])
        return pos, vel, np.full(3, np.nan), self._hold_yaw, 0.0

    def _offboard_setpoint(self, dt: float, state):
        sp = self.setpoint
        yaw, yawspeed = math.nan, 0.0
        if math.isfinite(sp.yaw_rad):
            yaw = sp.yaw_rad
            yawspeed = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
        elif math.isfinite(sp.yaw_rate_rad_s):
            yawspeed = sp.yaw_rate_rad_s
        else:
            yaw = self._hold_yaw
        return sp.position, sp.velocity, sp.acceleration, yaw, yawspeed

    # the thesis cascade's references for HOLD / TAKEOFF / LAND / OFFBOARD (as before the PX4 cascade)
    def _thesis_reference(self, t_s: float, state) -> Reference:
        zero = np.zeros(3)
        if self.mode == "OFFBOARD" and isinstance(self.setpoint, PositionSetpoint):
            sp = self.setpoint
            r = np.asarray(state.quad_position, dtype=float)
            pos = np.where(np.isnan(sp.position), r, sp.position)
            vel = np.where(np.isnan(sp.velocity), 0.0, sp.velocity)
            acc = np.where(np.isnan(sp.acceleration), 0.0, sp.acceleration)
            if math.isfinite(sp.yaw_rad):
                self._yaw_ref = sp.yaw_rad
                yaw_rate = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
            elif math.isfinite(sp.yaw_rate_rad_s):
                self._yaw_ref = math.remainder(self._yaw_ref + sp.yaw_rate_rad_s / self.rate_hz, 2 * math.pi)
                yaw_rate = sp.yaw_rate_rad_s
            else:
                yaw_rate = 0.0
            return Reference(position=pos, velocity=vel, acceleration=acc, jerk=zero, snap=zero,
                             yaw_rad=self._yaw_ref, yaw_rate_rad_s=yaw_rate, maneuvering=False)
        pos = self._target.copy() if self._task == NavigatorTask.HOLD else self._hold.copy()
        vel = zero.copy()
        if self._task == NavigatorTask.LAND:
            speed = self.params["MPC_LAND_SPEED"]
            pos[2] = self._land_start_z + speed * (t_s - self.mode_entered_s)
            vel[2] = speed
        elif self._task == NavigatorTask.TAKEOFF:
            speed = self.params["MPC_TKO_SPEED"]
            z = self._hold[2] - speed * (t_s - self.mode_entered_s)
            if z > self._takeoff_target_z:
                pos[2], vel[2] = z, -speed
            else:
                pos[2] = self._takeoff_target_z
        return Reference(position=pos, velocity=vel, acceleration=zero, jerk=zero, snap=zero,
                         yaw_rad=self._hold_yaw, maneuvering=False)

    def _thesis_transitions(self, t_s: float, state, events: list) -> None:
        if self._task == NavigatorTask.TAKEOFF and float(state.quad_position[2]) <= self._takeoff_target_z + 0.1:
            self._enter("HOLD", t_s, state)
            self._target[2] = self._hold[2] = self._takeoff_target_z
            # (PX4 says nothing here: its "Takeoff detected" came at lift-off)
