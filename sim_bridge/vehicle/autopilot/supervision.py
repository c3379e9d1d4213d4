"""The emulated PX4's supervision of a flight (a mixin of ``EmulatedAutopilot``). No I/O.

Ground and failures as PX4 handles them: the takeoff trigger on the ground, the land
detector's verdict and auto-disarm (COM_DISARM_LAND / COM_DISARM_PRFLT), a crash on
ground impact (SLG_CRASH_SPD), the attitude failure detector (FD_FAIL_R / FD_FAIL_P)
the geofence actions (GF_ACTION), the ground-station and manual-control losses (NAV_DLL_ACT,
NAV_RCL_ACT, COM_FAIL_ACT_T; :mod:`sim_bridge.vehicle.autopilot.datalink`) and the battery warnings
(COM_LOW_BAT_ACT; :mod:`sim_bridge.vehicle.autopilot.battery_checks`). The geometry and thresholds are
:class:`sim_bridge.vehicle.autopilot.failsafes.FailureMonitor`'s and
:class:`sim_bridge.vehicle.autopilot.land_detector.LandDetector`'s; this is the mode logic.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import quat_to_rotation
from sim_bridge.vehicle.autopilot import battery_checks
from sim_bridge.vehicle.autopilot.datalink import PendingFailsafe, failsafe_delay_s, failsafe_for, rc_loss_ignored
from sim_bridge.vehicle.autopilot.failsafes import GF_ACTIONS
from sim_bridge.vehicle.autopilot.land_detector import DESCENT_VZ_THRESHOLD_M_S
from sim_bridge.vehicle.autopilot.setpoints import (
    SEV_CRITICAL, SEV_INFO, SEV_WARNING, AttitudeSetpoint, Event, PositionSetpoint,
)
from sim_bridge.vehicle.autopilot.tasks import NavigatorTask


class Supervision:
    """Ground, landing and failsafe logic (mixed into :class:`sim_bridge.vehicle.autopilot.core.EmulatedAutopilot`)."""

    def _touching(self, state) -> bool:
        return self.failures.touching(state)

    def _check_ground_impact(self, state, events: list) -> None:
        speed = self.failures.impact_speed(state)
        if speed is not None and speed > self.params["SLG_CRASH_SPD"] and not self.crashed:
            self.crashed = True
            self.armed = False
            self.landed = True
            events.append(Event(SEV_CRITICAL, f"Crash detected: ground impact at {speed:.1f} m/s, disarmed"))

    def _check_attitude_failure(self, t_s: float, state, events: list) -> None:
        what = self.failures.attitude_failure(t_s, state, self.params)
        if what is not None:
            self._terminate(events, f"Attitude failure ({what}): flight terminated")

    def _terminate(self, events: list, text: str) -> None:
        self.terminated = True
        self.armed = False
        self.counters["failsafes"] += 1
        events.append(Event(SEV_CRITICAL, text))

    def _check_geofence(self, t_s: float, state, events: list) -> None:
        action = self.failures.geofence_action(state, self.params)
        if not action:
            return
        self.counters["failsafes"] += 1
        events.append(Event(SEV_CRITICAL, f"Geofence breached: {GF_ACTIONS[action]}"))
        if action == 2:
            self._enter("HOLD", t_s, state)
        elif action == 3:
            self._enter("RTL", t_s, state)
        elif action == 4:
            self._terminate(events, "Geofence: flight terminated")
        elif action == 5:
            self._enter("LAND", t_s, state)

    def _check_link_and_battery_failsafes(self, t_s: float, state, events: list) -> None:
        """PX4's ground-station and manual-control losses and their failsafes (NAV_DLL_ACT, NAV_RCL_ACT;
        module docstring of ``datalink``)."""
        text = self.gcs.update(t_s, self.params["COM_DL_LOSS_T"])
        nav_dll_act = int(self.params["NAV_DLL_ACT"])
        if text:
            events.append(Event(SEV_INFO, text))
            if nav_dll_act > 0:
                events.append(Event(SEV_WARNING, "Preflight Fail: No connection to the GCS"))
                if self.armed and self.mode != "LAND":
                    self._start_link_failsafe(nav_dll_act, t_s, state, events)
        text = self.manual_link.update(t_s, self.params["COM_RC_LOSS_T"])
        if text:
            events.append(Event(SEV_CRITICAL, text))
            if self.armed and not rc_loss_ignored(self.mode, self.params["COM_RCL_EXCEPT"]):
                self._start_link_failsafe(int(self.params["NAV_RCL_ACT"]), t_s, state, events)
        self._check_battery(t_s, state, events)
        fs = self._link_failsafe
        if fs is None:
            return
        if not self.armed:
            self._link_failsafe = None
            return
        if fs.done or t_s < fs.due_s - 1e-9:
            return
        fs.done = True                   # latched: until the user changes mode or the vehicle disarms
        events.append(Event(SEV_CRITICAL, "Failsafe activated"))
        if fs.action == "TERMINATE":
            self._terminate(events, "Flight terminated: link lost")
        elif fs.action == "DISARM":
            self.armed = False
        else:
            self._enter_failsafe(fs.action, t_s, state)

    def _check_battery(self, t_s: float, state, events: list) -> None:
        """PX4's battery warnings and COM_LOW_BAT_ACT (:mod:`sim_bridge.vehicle.autopilot.battery_checks`)."""
        level = battery_checks.warning_level(self.battery_remaining, self.params)
        if not self.armed:
            self._battery_warning = level         # what arming starts from
            self._battery_warning_at_arming = level
            return
        if level <= self._battery_warning:
            return
        self._battery_warning = level
        events.append(Event(SEV_CRITICAL, battery_checks.WARNING_TEXTS[level]))
        action = battery_checks.low_battery_action(self.params["COM_LOW_BAT_ACT"], level)
        if action is None or level <= self._battery_warning_at_arming:
            return
        delay = failsafe_delay_s(action, self.params["COM_FAIL_ACT_T"])
        self._start_failsafe(PendingFailsafe(action, t_s + delay), t_s, state, events)

    def _start_link_failsafe(self, act_param: int, t_s: float, state, events: list) -> None:
        pending = failsafe_for(act_param, t_s, self.params["COM_FAIL_ACT_T"])
        if pending is not None:
            self._start_failsafe(pending, t_s, state, events)

    def _start_failsafe(self, pending, t_s: float, state, events: list) -> None:
        """A failsafe starts: its action now, or PX4's Hold until ``pending.due_s``."""
        self._link_failsafe = pending
        self.counters["failsafes"] += 1
        if pending.due_s > t_s:
            events.append(Event(SEV_CRITICAL, f"Failsafe activated: entering Hold for {pending.due_s - t_s:.0f} seconds"))
            self._enter_failsafe("HOLD", t_s, state)

    def _enter_failsafe(self, mode: str, t_s: float, state) -> None:
        """A failsafe's mode, as PX4 flies it from the air or (armed, not yet taken off) on the ground."""
        if mode == self.mode:
            return
        self._enter(mode, t_s, state)
        if self.landed:
            self._task = NavigatorTask.LAND if mode == "LAND" else NavigatorTask.HOLD

    def _wants_climb(self, state) -> bool:
        """On the ground: does the active mode ask to lift off (PX4's takeoff trigger)?"""
        z = float(state.quad_position[2])
        if self._task == NavigatorTask.TAKEOFF:
            return True
        if self._task == NavigatorTask.MISSION and self.mode == "MISSION":
            return self.mission.current < len(self.mission.items)
        if self.mode == "OFFBOARD" and self.setpoint is not None:
            sp = self.setpoint
            if isinstance(sp, PositionSetpoint):
                return ((math.isfinite(sp.position[2]) and sp.position[2] < z - 0.2)
                        or (math.isfinite(sp.velocity[2]) and sp.velocity[2] < -0.3)
                        or (math.isfinite(sp.acceleration[2]) and sp.acceleration[2] < -0.5))
            if isinstance(sp, AttitudeSetpoint):
                return sp.thrust > self.params["MPC_THR_HOVER"] * 0.5
            return True
        return False

    def _revert_after_disarm(self, t_s: float) -> None:
        """PX4's user mode intention on disarm: out of an automatic LAND / TAKEOFF / RTL / MISSION the
        mode returns to the last one the user chose otherwise (HOLD after a takeoff, OFFBOARD if the flight
        was offboard; measured on the binary)."""
        if self.mode in ("LAND", "TAKEOFF", "RTL", "MISSION") and self._user_mode != self.mode:
            self.mode = self._user_mode
            self._task = NavigatorTask.HOLD
            self.mode_entered_s = t_s

    def _auto_disarm(self, t_s: float, events: list) -> None:
        """COM_DISARM_LAND after a landing; COM_DISARM_PRFLT when armed on the ground and never taken off."""
        delay = self.params["COM_DISARM_LAND" if self._flew else "COM_DISARM_PRFLT"]
        if delay <= 0 or self._landed_since is None:
            return
        if t_s - self._landed_since >= delay - 1e-9:
            self.armed = False
            self._revert_after_disarm(t_s)
            events.append(Event(SEV_INFO, "Disarmed by landing" if self._flew else "Disarmed by auto preflight disarming"))

    def _detect_landing(self, t_s: float, state, events: list) -> None:
        descending = self._task == NavigatorTask.LAND or self._landing or (
            self.mode == "OFFBOARD" and isinstance(self.setpoint, PositionSetpoint)
            and ((math.isfinite(self.setpoint.velocity[2]) and self.setpoint.velocity[2] > DESCENT_VZ_THRESHOLD_M_S)
                 or (math.isfinite(self.setpoint.position[2]) and self.setpoint.position[2] > state.quad_position[2])))
        R = quat_to_rotation(state.quad_quaternion)
        f_spec = R.T @ (self.px4.acceleration - np.array([0.0, 0.0, self.vehicle.gravity_m_s2]))
        thrust = self.px4.thrust if self.cascade == "px4" else self.thesis.thrust
        landed = self.land_detector.update(t_s, self.params, True, thrust, state.quad_velocity, state.quad_body_rate,
                                           f_spec, descending)
        if landed and self._touching(state) or (landed and self.ground_z_m is None):
            self.landed = True
            self._landed_since = t_s
            self.thesis.reset()
            self.px4.reset()
            events.append(Event(SEV_INFO, "Landing detected"))
