"""The thesis's cascade as an emulated autopilot (``serve --autopilot thesis``), no I/O.

Position setpoints run Controller A of thesis ch. 3 (sec. 3.4.2: k^oscil = 0,
the payload is ignored) with the setpoint as reference (jerk, snap zero); its
model scale is Table 3.2's 0.9 (sec. 3.4.3). Attitude setpoints run the
attitude PID of eqs. (3.42)-(3.45) with SET_ATTITUDE_TARGET's thrust mapped by
``companion.mavlink.output_mapping`` and allocation/saturation of eq. (3.48).
This is what ``slungload hitl`` flies, so that the chapter-3 comparisons stay
reproducible.

Speed limits act as in PX4's position loop: the position error handed to
Controller A is clipped so that its steady velocity (``K_p e = K_d v``,
eq. (3.35)) does not exceed MPC_XY_VEL_MAX and MPC_Z_VEL_MAX_UP / _DN (the latter
at most :data:`THESIS_Z_VEL_MAX_M_S`), and the velocity feed-forward is clipped to the limits.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.control.allocation import Allocator
from companion.control.attitude import AttitudePID
from companion.control.gains import ControllerGains
from companion.control.geometric import GeometricController
from companion.control.interface import Reference
from companion.frames import quat_to_rows
from companion.mavlink import output_mapping
from companion.params import VehicleParams


#: Vertical speed limit of the thesis cascade [m/s] (the emulated vehicle's limit before PX4's cascade):
#: with PX4's 3 / 1.5 m/s defaults Table 3.2's loop loses the payload on the shipped example schedule
#: (swing 179 deg, measured), with 1 m/s it tracks it within 0.10 m.
THESIS_Z_VEL_MAX_M_S = 1.0


class ThesisCascade:
    """Controller A + attitude PID + allocation of the thesis (Table 3.2 gains)."""

    def __init__(self, vehicle: VehicleParams, params, gains: ControllerGains, rate_hz: float):
        self.vehicle = vehicle
        self.params = params
        self.gains = gains
        self.position_controller = GeometricController(vehicle, gains, variant="A", model_scale=gains.model_scale,
                                                       rate_hz=rate_hz)
        scale = gains.model_scale
        self.attitude_pid = AttitudePID(gains, tuple(scale * j for j in vehicle.quad_inertia_kg_m2))
        self.allocator = Allocator(vehicle)
        self.thrust = 0.0      # last normalised collective thrust (land detector)

    def reset(self) -> None:
        self.position_controller.reset()
        self.attitude_pid.reset()

    def integrators(self):
        pc = self.position_controller
        return list(pc.position.e_int), list(pc.attitude.e_i)

    def set_integrators(self, saved) -> None:
        pc = self.position_controller
        pc.position.e_int, pc.attitude.e_i = saved

    def limit(self, ref: Reference, state) -> Reference:
        """PX4-like speed limits on a position reference (module docstring)."""
        g = self.gains
        r = np.asarray(state.quad_position, dtype=float)
        vxy = self.params["MPC_XY_VEL_MAX"]
        vup = min(self.params["MPC_Z_VEL_MAX_UP"], THESIS_Z_VEL_MAX_M_S)
        vdn = min(self.params["MPC_Z_VEL_MAX_DN"], THESIS_Z_VEL_MAX_M_S)
        kp, kd = g.pos_kp_N_per_m, g.pos_kd_N_s_per_m
        e = np.asarray(ref.position, dtype=float) - r
        exy_max = vxy * min(kd[0] / kp[0] if kp[0] > 0 else math.inf, kd[1] / kp[1] if kp[1] > 0 else math.inf)
        n = math.hypot(e[0], e[1])
        if n > exy_max:
            e[0:2] *= exy_max / n
        ez_scale = kd[2] / kp[2] if kp[2] > 0 else math.inf
        e[2] = min(max(e[2], -vup * ez_scale), vdn * ez_scale)
        v = np.array(ref.velocity, dtype=float)
        n = math.hypot(v[0], v[1])
        if n > vxy:
            v[0:2] *= vxy / n
        v[2] = min(max(v[2], -vup), vdn)
        return dataclasses.replace(ref, position=r + e, velocity=v)

    def position(self, t_s: float, state, ref: Reference) -> tuple[np.ndarray, dict]:
        """Motor speeds [RPM] and Controller A's output (``ControlOutput``) for a (limited) reference."""
        out = self.position_controller.update(t_s, state, self.limit(ref, state))
        rpm = np.asarray(out.rpm, dtype=float)
        if not np.all(np.isfinite(rpm)):
            rpm = np.asarray(self.position_controller.hover_output().rpm, dtype=float)
        self.thrust = output_mapping.thrust_N_to_normalized(float(out.thrust_N), self.vehicle)
        return rpm, {"rpm": rpm, "output": out}

    def attitude(self, dt: float, state, quaternion, body_rate, thrust: float) -> np.ndarray:
        """Attitude PID (eqs. (3.42)-(3.45)) for SET_ATTITUDE_TARGET; ``quaternion`` None: hold the attitude."""
        q = np.asarray(state.quad_quaternion, dtype=float)
        R = quat_to_rows(*(q / np.linalg.norm(q)))
        Rd = R if quaternion is None else quat_to_rows(*quaternion)
        w = np.asarray(state.quad_body_rate, dtype=float).tolist()
        m, _ = self.attitude_pid.update_rows(dt, R, w, Rd, list(body_rate), (0.0, 0.0, 0.0))
        thrust_N = output_mapping.normalized_to_thrust_N(thrust, self.vehicle)
        self.thrust = float(thrust)
        rpm, _, _, _ = self.allocator.allocate(thrust_N, m[0], m[1], m[2])
        return np.asarray(rpm, dtype=float)
