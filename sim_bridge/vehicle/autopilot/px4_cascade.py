"""PX4's multicopter control chain: position -> attitude -> rate -> allocation -> motors. No I/O.

Stages: :mod:`px4_position` (mc_pos_control), :mod:`px4_attitude`
(mc_att_control), :mod:`px4_rate` (mc_rate_control, control allocation).
Gains are read from the vehicle's :class:`~sim_bridge.vehicle.params.ParamStore`
every tick, so PARAM_SET acts at once. The chain estimates what PX4's
estimator hands it: the acceleration (velocity derivative, low-passed at
MPC_VELD_LP) and the angular acceleration (body-rate derivative, low-passed
at 30 Hz, PX4's IMU_DGYRO_CUTOFF default). It knows nothing of the payload:
like PX4, it treats the cable force as a disturbance.
"""
from __future__ import annotations

import math

import numpy as np

from companion.frames import quat_to_euler
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot.px4_attitude import AttitudeGains, attitude_rate_setpoint
from sim_bridge.vehicle.autopilot.px4_position import PositionControl, PositionGains, bodyz_to_quaternion
from sim_bridge.vehicle.autopilot.px4_rate import Allocation, RateControl, RateGains

#: IMU_DGYRO_CUTOFF default [Hz]
DGYRO_CUTOFF_HZ = 30.0


def _lowpass(prev: np.ndarray, new: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    if cutoff_hz <= 0.0:
        return new
    a = dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
    return prev + a * (new - prev)


class Px4Cascade:
    """One vehicle's PX4 controllers and their state (integrators, derivative filters)."""

    def __init__(self, vehicle: VehicleParams, params):
        self.vehicle = vehicle
        self.params = params
        self.position_control = PositionControl()
        self.rate_control = RateControl()
        self.allocation = Allocation(vehicle)
        self.thrust = 0.0                 # last normalised collective thrust command
        self.q_sp = np.array([1.0, 0.0, 0.0, 0.0])
        self.rate_sp = np.zeros(3)
        self._v_prev: np.ndarray | None = None
        self._w_prev: np.ndarray | None = None
        self.acceleration = np.zeros(3)
        self.angular_acceleration = np.zeros(3)

    def reset(self) -> None:
        """Integrators and filters to zero (PX4 resets them on the ground)."""
        self.position_control.reset()
        self.rate_control.reset()
        self._v_prev = self._w_prev = None
        self.acceleration = np.zeros(3)
        self.angular_acceleration = np.zeros(3)

    def estimate(self, dt: float, state) -> None:
        """Update the filtered acceleration and angular acceleration from the state."""
        v = np.asarray(state.quad_velocity, dtype=float)
        w = np.asarray(state.quad_body_rate, dtype=float)
        if self._v_prev is not None and dt > 0:
            self.acceleration = _lowpass(self.acceleration, (v - self._v_prev) / dt, dt, self.params["MPC_VELD_LP"])
            self.angular_acceleration = _lowpass(self.angular_acceleration, (w - self._w_prev) / dt, dt,
                                                 DGYRO_CUTOFF_HZ)
        self._v_prev, self._w_prev = v.copy(), w.copy()

    def position(self, dt: float, state, pos_sp, vel_sp, acc_sp, yaw_sp: float, yawspeed: float,
                 landed: bool = False, tilt_max_deg: float | None = None, speed_up_max: float | None = None):
        """Motor speeds [RPM] for a trajectory setpoint (NaN components uncontrolled, PX4 semantics)."""
        gains = PositionGains.from_params(self.params)
        if tilt_max_deg is not None or speed_up_max is not None:
            from dataclasses import replace
            gains = replace(gains, tilt_max_rad=math.radians(tilt_max_deg) if tilt_max_deg is not None
                            else gains.tilt_max_rad,
                            vel_max_up_m_s=min(gains.vel_max_up_m_s, speed_up_max) if speed_up_max is not None
                            else gains.vel_max_up_m_s)
        thr = self.position_control.update(dt, gains, state.quad_position, state.quad_velocity, self.acceleration,
                                           pos_sp, vel_sp, acc_sp)
        yaw = yaw_sp if math.isfinite(yaw_sp) else float(quat_to_euler(state.quad_quaternion)[2])
        q_d = bodyz_to_quaternion(-thr, yaw)
        return self.attitude(dt, state, q_d, float(np.linalg.norm(thr)), yawspeed if math.isfinite(yawspeed) else 0.0,
                             landed=landed)

    def attitude(self, dt: float, state, q_d, thrust: float, yawspeed: float = 0.0, landed: bool = False):
        """Motor speeds for an attitude setpoint (quaternion w-x-y-z) and normalised thrust."""
        self.q_sp = np.asarray(q_d, dtype=float)
        rate_sp = attitude_rate_setpoint(state.quad_quaternion, q_d, AttitudeGains.from_params(self.params), yawspeed)
        return self.rates(dt, state, rate_sp, thrust, landed)

    def rates(self, dt: float, state, rate_sp, thrust: float, landed: bool = False):
        """Motor speeds for a body-rate setpoint [rad/s] and normalised thrust."""
        self.rate_sp = np.asarray(rate_sp, dtype=float)
        torque = self.rate_control.update(RateGains.from_params(self.params), state.quad_body_rate, rate_sp,
                                          self.angular_acceleration, dt, landed)
        self.thrust = float(min(max(thrust, 0.0), 1.0))
        u, sat_pos, sat_neg = self.allocation.allocate(torque, self.thrust)
        self.rate_control.sat_pos, self.rate_control.sat_neg = sat_pos, sat_neg
        return self.allocation.rpm(u)

    def idle(self) -> np.ndarray:
        """Armed on the ground: every motor at idle (thrust 0), integrators reset."""
        self.thrust = 0.0
        self.reset()
        return self.allocation.rpm(np.zeros(4))
