"""The slung-load plant as a PX4 simulator: the simulator side of PX4's ``simulator_mavlink`` protocol.

Written from PX4-Autopilot ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``
(and ``.hpp``), ``src/modules/simulation/pwm_out_sim/PWMSim.cpp`` and
``ROMFS/px4fmu_common/init.d-posix/px4-rc.simulator``. What PX4 does there:

* SITL: ``simulator_mavlink start -c 4560`` (or ``-h HOST 4560`` with
  ``PX4_SIM_HOSTNAME``, ``-t IP 4560`` with ``PX4_SIM_HOST_ADDR``) makes PX4 the
  **TCP client** of port ``4560 + instance``; it retries until the simulator
  accepts. Its first message is a HEARTBEAT (autopilot 12, base_mode bit 128
  when armed), then a COMMAND_LONG SET_MESSAGE_INTERVAL asking for
  HIL_STATE_QUATERNION every 5000 us (ground truth, published to
  ``vehicle_*_groundtruth``). Its startup script does not continue until the
  first HIL_SENSOR arrives.
* On each HIL_SENSOR with ``id == 0`` PX4 sets its clock to ``time_usec``
  (``px4_clock_settime``): **PX4's clock is the simulator's time_usec**; in
  lockstep it runs until its modules waited for that sample, then sends
  HIL_ACTUATOR_CONTROLS stamped with that time (``flags`` bit 0: lockstep).
* HIL_ACTUATOR_CONTROLS ``controls[i]`` is ``actuator_outputs_sim``
  (``src/modules/simulation/pwm_out_sim/PWMSim.cpp``): for a non-reversible motor
  ``(pwm - min_i) / (max_i - min_i)`` in [0, 1]; all zero while disarmed; ``mode`` =
  1 | 128 when armed. In SITL (``CONFIG_ARCH_BOARD_PX4_SITL``) the prefix is PWM_MAIN,
  but PWM_MAIN_MINn/MAXn do not exist in the SITL build (the real v1.17 binary:
  "Parameter PWM_MAIN_MIN1 not found"): the simulated pulse is always 1000-2000 us
  (``PWM_SIM_PWM_MIN/MAX_MAGIC``), whatever ESC the vehicle has. In HITL the
  prefix is HIL_ACT (its own 0-1000 range, also normalised); the flight
  controller's real PWM_MAIN_MIN/MAXn are then the ESC's calibrated range.

This module turns those into physics (:class:`Px4Simulator`, no I/O) and
serves PX4 over TCP in lockstep (:class:`Px4SimServer`) or in real time over a
serial link for HITL (:func:`run_realtime`):

* **Lockstep** (as PX4's Gazebo bridge, ``received_first_actuator_``): before
  PX4's first HIL_ACTUATOR_CONTROLS on a connection the simulator free-runs in
  real time (PX4 cannot produce outputs before its clock runs: waiting would
  deadlock its boot); from then on, physics advances one sensor period only
  after the actuator message for the last HIL_SENSOR (``time_usec`` >= that
  sample's) arrived. ``speed`` paces the lockstep at most X times real time
  (``None``: as fast as PX4 answers).
* **Motors**: control ``u_i`` -> PWM ``p_min + u (p_max - p_min)`` with
  ``(p_min, p_max)`` = (1000, 2000) us in SITL (what PX4 SITL's simulated PWM
  is) and the vehicle file's ``[esc]`` range for HITL (``target="hitl"``, what
  the flight controller's PWM_MAIN_MIN/MAX are set to), clipped to the ESC's
  ``[esc]`` range (an ESC saturates outside its calibration) -> rotor speed
  through the vehicle's ESC curve, eq. (5.13) inverted
  (:func:`companion.control.allocation.rpm_from_pwm`). PX4's quad-X order
  (airframe 4001 / SITL 10016 ``none_iris``: CA_ROTOR0 front-right CCW,
  CA_ROTOR1 rear-left CCW, CA_ROTOR2 front-left CW, CA_ROTOR3 rear-right CW;
  ``CA_ROTORi_KM > 0`` is CCW) is exactly the motor order of eq. (3.48) (motor 0
  front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW), so PX4
  output ``i`` drives motor ``i`` (:data:`PX4_OUTPUT_OF_MOTOR`). Non-finite
  controls are rejected (the previous ones are kept) and counted.
* **Sensors**: :mod:`sim_bridge.px4_sim.hil_sensors` (specific force from the velocity
  change over the period, gyro, magnetometer, barometer, GPS at 10 Hz).
* **Ground**: the plant's ground contact (:class:`~sim_bridge.plant.dynamics.PlantConfig`
  ``ground_z_m = 0``, the ground at home: landing-gear feet and the payload's
  bottom as spring-dampers with friction). The vehicle starts at rest on the
  ground at home with the payload lying below it, cable slack
  (``Plant.reset_on_ground``); the rotors are stopped (0 RPM,
  ``Plant.motors_stopped``) while PX4 reports disarmed. So PX4 boots on the
  ground, arms, takes off (the payload lifts once the cable is taut) and lands.
* **Payload camera**: LANDING_TARGET ``angle_x = atan(tan theta_x)``,
  ``angle_y`` (:mod:`sim_bridge.camera.angles`, sec. 5.3) on a second link to the
  companion, stamped in PX4's clock: the same ``time_usec`` in lockstep, plus
  :attr:`Px4Simulator.px4_clock_offset_us` when PX4 runs without lockstep.

Packed fields: every value px4-sim sends goes through :func:`saturate_fields`, which clamps each
integer field to its MAVLink type's range (HIL_STATE_QUATERNION's int16 ``vz`` in cm/s ends at
327.67 m/s, HIL_GPS's int32 altitude in mm at 2147 km) and each float to float32's finite range,
and counts every clamped value (``counters["saturated_values"]``, per field in
:attr:`Px4Simulator.saturations`): a vehicle out of control is reported, never a ``struct.error``
that ends the connection.

Times: ``time_usec = (k + 1) * period_us`` for sensor step ``k`` (never 0,
which PX4 treats as "no timestamp"); the plant's time is ``k * period``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.control.allocation import rpm_from_pwm
from companion.frames import quat_to_rotation
from companion.params import VehicleParams
from sim_bridge.camera.angles import CameraModel
from sim_bridge.px4_sim.hil_sensors import HilSensorConfig, HilSensorModel, sample_due, specific_force_frd
from sim_bridge.plant.dynamics import Plant, PlantConfig

#: TCP port PX4 SITL connects to (``4560 + px4_instance``)
PX4_SIM_TCP_PORT = 4560
#: Where the camera link goes by default (``slungload fly --payload-link udpin://0.0.0.0:14541``)
DEFAULT_PAYLOAD_LINK = "udpout://127.0.0.1:14541"
#: PX4 output index (0-based ``controls[i]``, PWM_MAIN_FUNC{i+1} = Motor{i+1}) driving each motor of eq. (3.48)
PX4_OUTPUT_OF_MOTOR = (0, 1, 2, 3)
#: HIL_ACTUATOR_CONTROLS mode bits (SimulatorMavlink.cpp: mode_flag_custom, mode_flag_armed)
MODE_FLAG_ARMED = 128
#: PX4's accelerometer range in SITL (ACCEL_FIFO_RANGE = 16 g) [m/s^2]
ACCEL_RANGE_M_S2 = 16.0 * 9.80665
#: HIL_STATE_QUATERNION message id (asked for with MAV_CMD_SET_MESSAGE_INTERVAL)
HIL_STATE_QUATERNION_ID = mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
#: largest finite float32 (MAVLink's ``float`` fields)
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: ranges of MAVLink's integer field types
INT_RANGES = {f"{u}int{b}_t": ((0, 2 ** b - 1) if u else (-2 ** (b - 1), 2 ** (b - 1) - 1))
              for u in ("", "u") for b in (8, 16, 32, 64)}
#: longest SET_MESSAGE_INTERVAL accepted [us] (1000 s; longer or non-finite: MAV_RESULT_DENIED)
MAX_MESSAGE_INTERVAL_US = 1e9
#: what px4-sim can be the simulator of: PX4 SITL (TCP, lockstep) or a flight controller in HITL (serial)
TARGETS = ("sitl", "hitl")
#: PX4 SITL's simulated PWM range [us] (PWMSim's PWM_SIM_PWM_MIN/MAX_MAGIC): SITL has no PWM_MAIN_MIN/MAXn
SITL_PWM_RANGE_US = (1000.0, 2000.0)


@dataclass(frozen=True)
class Px4SimConfig:
    """How the PX4 simulator runs (sensors, ground, camera, identities)."""

    sensors: HilSensorConfig = field(default_factory=HilSensorConfig)
    seed: int = 0
    camera_rate_hz: float = 50.0
    camera_noise_std_tan: float = 0.0
    camera_dropout_probability: float = 0.0
    system_id: int = 1                    # our MAVLink ids (PX4's simulator_mavlink checks none)
    component_id: int = 51
    heartbeat_period_s: float = 1.0
    target: str = "sitl"                  # "sitl" or "hitl": how PX4's outputs map to pulses (output_pwm_range_us)

    def __post_init__(self):
        if self.target not in TARGETS:
            raise ValueError(f"target {self.target!r}: expected one of {', '.join(TARGETS)}")


def _saturate(value, ftype: str):
    """(value clamped to ``ftype``, True if it had to be); NaN in an integer field becomes 0 (counted)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        pairs = [_saturate(v, ftype) for v in value]
        return [v for v, _ in pairs], any(c for _, c in pairs)
    if ftype in INT_RANGES:
        lo, hi = INT_RANGES[ftype]
        v = float(value) if not isinstance(value, (int, np.integer)) else int(value)
        if isinstance(v, float):
            if math.isnan(v):
                return 0, True
            if not lo <= v <= hi:
                return (lo if v < lo else hi), True
            return int(round(v)), False
        return (min(max(v, lo), hi), True) if not lo <= v <= hi else (v, False)
    if ftype in ("float", "double"):
        v = float(value)
        if abs(v) > FLOAT32_MAX:            # +-inf and finite values float32 cannot hold
            return math.copysign(FLOAT32_MAX, v), True
        return v, False
    return value, False


def saturate_fields(name: str, args, saturations: dict | None = None) -> list:
    """The arguments of MAVLink message ``name`` (e.g. ``"hil_gps"``, in ``MAV.<name>_encode`` order), each
    clamped to its field's type (module docstring); clamped values are counted in ``saturations[name.field]``."""
    cls = getattr(mavlink2, f"MAVLink_{name}_message")
    out = []
    for field_name, ftype, value in zip(cls.fieldnames, cls.fieldtypes, args):
        v, clamped = _saturate(value, ftype)
        if clamped and saturations is not None:
            key = f"{name.upper()}.{field_name}"
            saturations[key] = saturations.get(key, 0) + 1
        out.append(v)
    return out


def output_pwm_range_us(vehicle: VehicleParams, target: str = "sitl") -> tuple[float, float]:
    """The pulse range ``(min, max)`` [us] PX4's normalised motor output ``u`` in [0, 1] stands for.

    ``sitl``: PX4 SITL's simulated PWM, always 1000-2000 us (PWMSim's magic values; SITL has no
    PWM_MAIN_MIN/MAXn). ``hitl``: the vehicle file's ``[esc]`` range, which ``--export-params
    --target hitl`` writes as the flight controller's PWM_MAIN_MIN/MAX.
    """
    if target == "sitl":
        return SITL_PWM_RANGE_US
    if target == "hitl":
        return float(vehicle.pwm_min_us), float(vehicle.pwm_max_us)
    raise ValueError(f"target {target!r}: expected one of {', '.join(TARGETS)}")


def rpm_from_controls(controls, vehicle: VehicleParams, target: str = "sitl") -> np.ndarray:
    """Rotor speeds [RPM] of motors 0..3 from PX4's HIL_ACTUATOR_CONTROLS outputs in [0, 1].

    ``PWM = p_min + u (p_max - p_min)`` (PWMSim's scaling inverted, ``(p_min, p_max)``
    from :func:`output_pwm_range_us` for the ``target``), clipped to the ESC's
    ``[esc]`` range, and ``RPM`` from eq. (5.13) on its rising branch; a PWM past
    the parabola's vertex gives ``rpm_max``. The plant clips to ``[rpm_min, rpm_max]``.
    """
    u = np.clip(np.asarray([controls[i] for i in PX4_OUTPUT_OF_MOTOR], dtype=float), 0.0, 1.0)
    p_min, p_max = output_pwm_range_us(vehicle, target)
    pwm = np.clip(p_min + u * (p_max - p_min), vehicle.pwm_min_us, vehicle.pwm_max_us)
    rpm = np.asarray(rpm_from_pwm(pwm, vehicle.pwm_coefficients), dtype=float)
    return np.where(np.isfinite(rpm), rpm, vehicle.rpm_max)


class Px4Simulator:
    """Plant + sensors + camera, stepped one HIL_SENSOR period at a time (no I/O).

    Parameters
    ----------
    vehicle : VehicleParams
    config : Px4SimConfig
    plant_config : PlantConfig, optional
    """

    def __init__(self, vehicle: VehicleParams, config: Px4SimConfig | None = None,
                 plant_config: PlantConfig | None = None):
        self.vehicle = vehicle
        self.config = config or Px4SimConfig()
        plant_config = plant_config or PlantConfig(ground_z_m=0.0)
        if plant_config.ground_z_m is None:
            raise ValueError("plant_config: the PX4 simulator needs a ground (PlantConfig.ground_z_m)")
        self.plant = Plant(vehicle, plant_config)
        # Plant() sizes its RK4 step from a hover linearisation at the origin, which with the ground at
        # z = 0 has the gear deep in the ground (a spuriously stiff state, ~1e-6 s steps). The contact
        # modes (~250 1/s, friction ~500 1/s) are slower than the cable's (~950 1/s), so the airborne
        # step is stable on the ground too (tests/unit/sim_bridge/test_px4_sim.py: at rest on the ground).
        airborne = Plant(vehicle, plant_config.replace(ground_z_m=None))
        if self.plant.physics_step_s < airborne.physics_step_s:
            self.plant.set_physics_step(airborne.physics_step_s)
        self.period_us = self.config.sensors.sensor_period_us
        self.dt = self.period_us * 1e-6
        self.sensors = HilSensorModel(self.config.sensors, seed=self.config.seed)
        self.camera = CameraModel(vehicle, rate_hz=self.config.camera_rate_hz,
                                  noise_std_tan=self.config.camera_noise_std_tan,
                                  dropout_probability=self.config.camera_dropout_probability,
                                  seed=self.config.seed + 1)
        self.counters: dict[str, int] = {
            "steps": 0, "actuator_messages": 0, "nonfinite_controls": 0, "short_controls": 0,
            "hil_state_requests": 0, "plant_errors": 0, "saturated_values": 0, "denied_commands": 0}
        self.saturations: dict[str, int] = {}
        self.armed = False
        self.controls = np.zeros(16)
        self.hil_state_interval_us: int | None = None
        #: PX4's clock minus ours [us]: 0 in lockstep (PX4's clock is our time_usec); estimated by the link
        #: from HIL_ACTUATOR_CONTROLS when PX4 runs without lockstep (sim_bridge.px4_sim.link)
        self.px4_clock_offset_us = 0
        #: the true state for evaluation (``--truth-csv``: a ``sim_bridge.px4_sim.truth.TruthCsv``), or None
        self.truth = None
        self.last_error = ""
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, keep_clock: bool = False) -> None:
        """Ground start at home: the quadrotor at rest, level, the payload lying below it (cable slack).

        ``keep_clock``: keep the sensor step count (PX4's clock never runs backwards).
        """
        t = self.plant.time_s
        self.plant.reset_on_ground(motors_stopped=True)
        if keep_clock:
            self.plant.set_state(time_s=t)
        else:
            self.k = 0
        self.armed = False
        self.rpm_cmd = np.zeros(4)
        self._specific_force = np.array([0.0, 0.0, -self.vehicle.gravity_m_s2])
        self.camera.reset()

    @property
    def time_usec(self) -> int:
        """PX4's clock for the current state: ``(k + 1) * period_us``."""
        return (self.k + 1) * self.period_us

    @property
    def state(self):
        return self.plant.state

    @property
    def specific_force_frd(self) -> np.ndarray:
        """True specific force over the last period [m/s^2], FRD (what the accelerometer measures)."""
        return self._specific_force.copy()

    # ------------------------------------------------------------------ inputs
    def apply_actuators(self, msg) -> bool:
        """Take a HIL_ACTUATOR_CONTROLS; False (and counted) when its controls are not finite."""
        self.counters["actuator_messages"] += 1
        controls = list(msg.controls)
        if len(controls) < 4:
            self.counters["short_controls"] += 1
            return False
        if not all(math.isfinite(float(v)) for v in controls):
            self.counters["nonfinite_controls"] += 1
            return False
        self.controls = np.asarray(controls, dtype=float)
        self.armed = bool(int(msg.mode) & MODE_FLAG_ARMED)
        self.rpm_cmd = rpm_from_controls(self.controls, self.vehicle, self.config.target) if self.armed else np.zeros(4)
        self.plant.motors_stopped = not self.armed
        return True

    def set_message_interval(self, message_id: float, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL from PX4; returns the MAV_RESULT.

        MAVLink's interval: -1 disables the stream, 0 asks for the default rate, > 0 is the interval [us].
        A message id that is not a whole finite number, a non-finite interval, one below -1 or other
        negatives, or one above :data:`MAX_MESSAGE_INTERVAL_US` is MAV_RESULT_DENIED (invalid parameters,
        counted in ``denied_commands``); a message px4-sim does not stream is MAV_RESULT_UNSUPPORTED.
        """
        mid, iv = float(message_id), float(interval_us)
        if not (math.isfinite(mid) and mid == int(mid) and math.isfinite(iv)
                and (iv in (-1.0, 0.0) or 0.0 < iv <= MAX_MESSAGE_INTERVAL_US)):
            self.counters["denied_commands"] += 1
            return mavlink2.MAV_RESULT_DENIED
        if int(mid) != HIL_STATE_QUATERNION_ID:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        self.counters["hil_state_requests"] += 1
        if iv < 0:
            self.hil_state_interval_us = None
        else:
            self.hil_state_interval_us = max(int(iv), self.period_us) if iv > 0 else self.period_us
        return mavlink2.MAV_RESULT_ACCEPTED

    def encode(self, mav, name: str, *args):
        """``mav.<name>_encode(*args)`` with every field saturated to its type (counted)."""
        before = sum(self.saturations.values())
        values = saturate_fields(name, args, self.saturations)
        self.counters["saturated_values"] += sum(self.saturations.values()) - before
        return getattr(mav, f"{name}_encode")(*values)

    # ------------------------------------------------------------------ physics
    def step(self) -> None:
        """Advance the plant by one sensor period with the held motor commands."""
        plant = self.plant
        v_prev = np.array(plant.state.quad_velocity)
        try:
            plant.step(self.dt, self.rpm_cmd)
        except (RuntimeError, ValueError) as exc:
            self.counters["plant_errors"] += 1
            self.last_error = f"plant: {exc}"
            self.reset(keep_clock=True)       # back on the ground at home; time goes on
            self.k += 1
            self.plant.set_state(time_s=self.k * self.dt)
            self.counters["steps"] += 1
            return
        s = plant.state
        a = (np.asarray(s.quad_velocity) - v_prev) / self.dt
        f = specific_force_frd(quat_to_rotation(s.quad_quaternion), a, self.vehicle.gravity_m_s2)
        self._specific_force = np.clip(f, -ACCEL_RANGE_M_S2, ACCEL_RANGE_M_S2)
        self.k += 1
        self.counters["steps"] += 1
        if self.truth is not None:
            self.truth.record(self)

    @property
    def on_ground(self) -> bool:
        """True while a landing-gear foot touches the ground."""
        return self.plant.ground_clearance_m()[0] <= 0.0

    # ------------------------------------------------------------------ outputs
    def sensor_messages(self, mav) -> list:
        """HIL_SENSOR (always), HIL_GPS (when due) and HIL_STATE_QUATERNION (when asked for) for step ``k``."""
        s = self.plant.state
        r_iq = quat_to_rotation(s.quad_quaternion)
        home = self.config.sensors.home
        alt = home.alt_m - float(s.quad_position[2])
        smp = self.sensors.sample(self.k, r_iq, self._specific_force, s.quad_body_rate, alt)
        t = self.time_usec
        a, g, m = smp.accel_m_s2, smp.gyro_rad_s, smp.mag_gauss
        out = [self.encode(mav, "hil_sensor", t, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                           smp.abs_pressure_hpa, 0.0, smp.pressure_alt_m, smp.temperature_c,
                           smp.fields_updated, 0)]
        if self.sensors.gps_due(self.k):
            p = self.sensors.gps(s.quad_position, s.quad_velocity)
            out.append(self.encode(mav, "hil_gps", t, p.fix_type, p.lat_e7, p.lon_e7, p.alt_mm, p.eph_cm, p.epv_cm,
                                   p.vel_cm_s, p.vn_cm_s, p.ve_cm_s, p.vd_cm_s, p.cog_cdeg, p.satellites, 0, 0))
        iv = self.hil_state_interval_us
        if iv is not None and sample_due(self.k, self.period_us, 1e6 / iv):
            out.append(self.ground_truth_message(mav))
        return out

    def ground_truth_message(self, mav):
        """HIL_STATE_QUATERNION of the true state (lat/lon through PX4's projection, cm/s, mG)."""
        s = self.plant.state
        lat, lon, alt = self.config.sensors.home.to_mavlink_int(*s.quad_position)
        v = s.quad_velocity
        w = s.quad_body_rate
        f_mg = self._specific_force / 9.80665 * 1000.0
        q = [float(c) for c in s.quad_quaternion]
        return self.encode(
            mav, "hil_state_quaternion", self.time_usec, q, float(w[0]), float(w[1]), float(w[2]), lat, lon, alt,
            v[0] * 100.0, v[1] * 100.0, v[2] * 100.0, 0, 0, f_mg[0], f_mg[1], f_mg[2])

    def camera_message(self, mav):
        """LANDING_TARGET of the payload camera when a frame is due (and sees the payload), else None."""
        obs = self.camera.observe(self.plant.time_s, self.plant.state)
        if obs is None:
            return None
        return self.encode(mav, "landing_target", self.time_usec + self.px4_clock_offset_us, 0,
                           mavlink2.MAV_FRAME_BODY_FRD,
                           math.atan(obs[0]), math.atan(obs[1]), 0.0, 0.0, 0.0)

    def heartbeat_message(self, mav):
        """The simulator's HEARTBEAT (not an autopilot: MAV_AUTOPILOT_INVALID)."""
        return mav.heartbeat_encode(mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavlink2.MAV_STATE_ACTIVE)
