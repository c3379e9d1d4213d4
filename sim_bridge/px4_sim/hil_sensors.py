"""Sensor models of the PX4 simulator: IMU, magnetometer, barometer and GPS as PX4's SITL simulators make them.

What PX4 receives in ``HIL_SENSOR`` / ``HIL_GPS`` (PX4-Autopilot
``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``):

* accelerometer ``xacc..zacc``: the **specific force** (non-gravitational
  acceleration) in the body FRD frame [m/s^2]; at rest on level ground it reads
  ``(0, 0, -g)``, in free fall ``(0, 0, 0)``: ``f_Q = R_IQ^T (a^q - g e_3)``.
* gyroscope ``xgyro..zgyro``: body rates ``omega^Q`` [rad/s], FRD.
* magnetometer ``xmag..zmag``: the Earth field in the body frame [gauss].
* barometer: ``abs_pressure`` [hPa], ``pressure_alt`` [m], ``temperature`` [degC].
  PX4 only takes the barometer when all three bits of its BARO mask
  (``0b1101000000000``: ABS_PRESSURE, PRESSURE_ALT, TEMPERATURE) are set in
  ``fields_updated``; the accelerometer needs bits 0-2, the gyroscope 3-5, the
  magnetometer 6-8 (``SensorSource`` in ``SimulatorMavlink.hpp``).
* ``HIL_GPS``: fix type, lat/lon [1e-7 deg], alt [mm AMSL], eph/epv [cm],
  velocities [cm/s] NED, course over ground [cdeg, 65535 unknown], satellites.

Models (defaults are those of PX4's Gazebo-classic SITL plugins, which PX4's
EKF is tuned against):

* IMU: white noise of the ADIS16448 densities plus a Gauss-Markov bias with a
  turn-on value (RotorS/PX4 ``gazebo_imu_plugin`` defaults: gyro 3.39e-4 rad/s/sqrt(Hz),
  random walk 3.88e-5, tau 1000 s, turn-on 0.5 deg/s; accel 4e-3 m/s^2/sqrt(Hz),
  random walk 6e-3, tau 300 s, turn-on 0.196 m/s^2). A discrete sample at
  period ``dt`` has white noise ``density / sqrt(dt)``; the bias follows
  ``b <- exp(-dt/tau) b + sqrt(rw^2 tau / 2 (1 - exp(-2 dt / tau))) N(0, 1)``.
* Magnetometer: a constant field at home from declination, inclination and
  strength (default: the World Magnetic Model at PX4's default SITL home,
  Zurich 47.397742 N 8.545594 E, rounded: D = +3.0 deg, I = 63.5 deg,
  0.483 gauss; set your own for another home), white noise 4e-4 gauss/sqrt(Hz)
  (PX4 ``gazebo_magnetometer_plugin``).
* Barometer: the International Standard Atmosphere troposphere
  (``p = 101325 (T / 288.15)^5.25588``, ``T = 288.15 - 0.0065 h``), the same
  model PX4 uses to turn pressure into altitude (``SENS_BARO_QNH`` 1013.25 hPa),
  with 1 Pa RMS white noise (PX4 ``gazebo_barometer_plugin``); ``pressure_alt``
  is the ISA altitude of the noisy pressure.
* GPS: the true position projected to lat/lon with PX4's map projection
  (:mod:`companion.geo`) plus a first-order Gauss-Markov error (0.3 m
  horizontal, 0.5 m vertical std, tau 60 s) and 0.05 m/s white velocity noise;
  eph/epv 100 cm as PX4's Gazebo GPS reports, 10 satellites, 3-D fix.

Without noise (``noise=False``, ``px4-sim --no-noise``) the magnetometer and barometer carry a
minimal deterministic dither instead: each sample alternates ``+-dither`` (1e-5 gauss on every
mag axis, 0.05 Pa on the pressure, i.e. about 4 mm of altitude). PX4's data validator
(``src/lib/sensor/data_validator/DataValidator.hpp``) counts a sample "equal" when
``|value - previous| < 1e-6`` and declares the sensor STALE after a run of equal samples ("MAG #0
failed: STALE!", "BARO #0 failed: STALE!" on the real v1.17 binary with perfectly constant values);
the dither changes every sample by twice its amplitude, far above that threshold and far below
any noise PX4's estimator would notice (docs/px4_sim.md: measured on the binary).

Every random number comes from the one seeded generator given to
:class:`HilSensorModel`. Pure computation, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.geo import GeoReference

# ----------------------------------------------------------------------------- HIL_SENSOR fields_updated
ACCEL_BITS = 0b111                    # HIL_SENSOR_UPDATED_XACC | YACC | ZACC
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
ABS_PRESSURE_BIT = 1 << 9
DIFF_PRESSURE_BIT = 1 << 10
PRESSURE_ALT_BIT = 1 << 11
TEMPERATURE_BIT = 1 << 12
BARO_BITS = ABS_PRESSURE_BIT | PRESSURE_ALT_BIT | TEMPERATURE_BIT   # PX4's SensorSource::BARO

# ----------------------------------------------------------------------------- standard atmosphere
ISA_SEA_LEVEL_PRESSURE_PA = 101325.0
ISA_SEA_LEVEL_TEMPERATURE_K = 288.15
ISA_LAPSE_RATE_K_PER_M = 0.0065
ISA_GAS_CONSTANT_J_KG_K = 287.05287
ISA_GRAVITY_M_S2 = 9.80665
ISA_TROPOPAUSE_M = 11000.0
_ISA_EXPONENT = ISA_GRAVITY_M_S2 / (ISA_GAS_CONSTANT_J_KG_K * ISA_LAPSE_RATE_K_PER_M)   # 5.25588

#: PX4 SITL's default home (PX4_HOME_LAT/LON/ALT): Zurich, 488 m AMSL
PX4_DEFAULT_HOME = GeoReference(47.397742, 8.545594, 488.0)


def isa_temperature_k(altitude_m: float) -> float:
    """ISA troposphere temperature [K] at geopotential altitude ``altitude_m`` AMSL."""
    return ISA_SEA_LEVEL_TEMPERATURE_K - ISA_LAPSE_RATE_K_PER_M * altitude_m


def isa_pressure_pa(altitude_m: float) -> float:
    """ISA troposphere static pressure [Pa]: ``p0 (T / T0)^(g0 / (R L))``."""
    return ISA_SEA_LEVEL_PRESSURE_PA * (isa_temperature_k(altitude_m) / ISA_SEA_LEVEL_TEMPERATURE_K) ** _ISA_EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of :func:`isa_pressure_pa`: pressure altitude [m] of a static pressure [Pa]."""
    ratio = (pressure_pa / ISA_SEA_LEVEL_PRESSURE_PA) ** (1.0 / _ISA_EXPONENT)
    return ISA_SEA_LEVEL_TEMPERATURE_K / ISA_LAPSE_RATE_K_PER_M * (1.0 - ratio)


def earth_field_ned_gauss(declination_deg: float, inclination_deg: float, strength_gauss: float) -> np.ndarray:
    """Earth magnetic field in NED [gauss] from declination (east of north), inclination (down) and strength."""
    d, i = math.radians(declination_deg), math.radians(inclination_deg)
    h = strength_gauss * math.cos(i)
    return np.array([h * math.cos(d), h * math.sin(d), strength_gauss * math.sin(i)])


def specific_force_frd(r_iq: np.ndarray, acceleration_ned: np.ndarray, g: float) -> np.ndarray:
    """What an accelerometer measures: ``f_Q = R_IQ^T (a - g e_3)`` [m/s^2], FRD (NED gravity ``+g e_3``)."""
    a = np.asarray(acceleration_ned, dtype=float)
    return r_iq.T @ np.array([a[0], a[1], a[2] - g])


# ----------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class HilSensorConfig:
    """Rates, noise and environment of the simulated PX4 sensors (units in the names)."""

    home: GeoReference = PX4_DEFAULT_HOME
    sensor_rate_hz: float = 250.0          # HIL_SENSOR (PX4's IMU_INTEG_RATE default for SITL)
    mag_rate_hz: float = 100.0
    baro_rate_hz: float = 50.0
    gps_rate_hz: float = 10.0
    noise: bool = True
    gyro_noise_density_rad_s_rthz: float = 2.0 * 35.0 / 3600.0 / 180.0 * math.pi
    gyro_random_walk_rad_s2_rthz: float = 2.0 * 4.0 / 3600.0 / 180.0 * math.pi
    gyro_bias_correlation_time_s: float = 1000.0
    gyro_turn_on_bias_sigma_rad_s: float = 0.5 / 180.0 * math.pi
    accel_noise_density_m_s2_rthz: float = 2.0 * 2.0e-3
    accel_random_walk_m_s3_rthz: float = 2.0 * 3.0e-3
    accel_bias_correlation_time_s: float = 300.0
    accel_turn_on_bias_sigma_m_s2: float = 20.0e-3 * 9.8
    mag_declination_deg: float = 3.0
    mag_inclination_deg: float = 63.5
    mag_strength_gauss: float = 0.483
    mag_noise_density_gauss_rthz: float = 0.4e-3
    baro_noise_pa: float = 1.0
    gps_horizontal_error_m: float = 0.3
    gps_vertical_error_m: float = 0.5
    gps_error_correlation_time_s: float = 60.0
    gps_velocity_noise_m_s: float = 0.05
    gps_eph_cm: int = 100
    gps_epv_cm: int = 100
    gps_satellites: int = 10
    dither_mag_gauss: float = 1e-5         # with noise=False only: +- per sample, so PX4 never sees STALE
    dither_baro_pa: float = 0.05

    def __post_init__(self):
        for name in ("sensor_rate_hz", "mag_rate_hz", "baro_rate_hz", "gps_rate_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a finite rate > 0 [Hz], got {v!r}")
        for name in ("mag_rate_hz", "baro_rate_hz", "gps_rate_hz"):
            if getattr(self, name) > self.sensor_rate_hz:
                raise ValueError(f"{name}: must not exceed sensor_rate_hz ({self.sensor_rate_hz} Hz)")
        if not 1e-3 < self.mag_strength_gauss < 2.0:
            raise ValueError(f"mag_strength_gauss: expected an Earth field strength, got {self.mag_strength_gauss!r}")

    @property
    def sensor_period_us(self) -> int:
        """HIL_SENSOR period [us] (integer: PX4's clock is in microseconds)."""
        return int(round(1e6 / self.sensor_rate_hz))


def sample_due(k_now: int, period_us: int, rate_hz: float) -> bool:
    """True when a sensor of ``rate_hz`` has a new sample in the sensor period ending at step ``k_now``."""
    t1 = k_now * period_us * 1e-6
    t0 = (k_now - 1) * period_us * 1e-6
    return k_now == 0 or math.floor(t1 * rate_hz + 1e-9) > math.floor(t0 * rate_hz + 1e-9)


@dataclass
class _GaussMarkov:
    """Discrete first-order Gauss-Markov process (RotorS IMU bias model)."""

    value: np.ndarray
    tau_s: float
    walk: float              # random walk [unit / s / sqrt(Hz)] or stationary std when ``stationary``
    stationary: bool = False

    def step(self, dt: float, rng: np.random.Generator) -> np.ndarray:
        phi = math.exp(-dt / self.tau_s)
        if self.stationary:
            sigma = self.walk * math.sqrt(1.0 - phi * phi)
        else:
            sigma = math.sqrt(self.walk ** 2 * self.tau_s / 2.0 * (1.0 - math.exp(-2.0 * dt / self.tau_s)))
        self.value = phi * self.value + sigma * rng.standard_normal(self.value.shape)
        return self.value


@dataclass
class SensorSample:
    """One HIL_SENSOR's worth of readings (SI / MAVLink units as named)."""

    accel_m_s2: np.ndarray
    gyro_rad_s: np.ndarray
    mag_gauss: np.ndarray
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int


@dataclass
class GpsSample:
    """One HIL_GPS's worth of readings, in HIL_GPS's integer units."""

    lat_e7: int
    lon_e7: int
    alt_mm: int
    eph_cm: int
    epv_cm: int
    vel_cm_s: int
    vn_cm_s: int
    ve_cm_s: int
    vd_cm_s: int
    cog_cdeg: int
    satellites: int
    fix_type: int = 3


@dataclass
class HilSensorModel:
    """The sensors of one simulated vehicle (state: biases, GPS error, the step counter)."""

    config: HilSensorConfig = field(default_factory=HilSensorConfig)
    seed: int = 0

    def __post_init__(self):
        c = self.config
        self.rng = np.random.default_rng(self.seed)
        self.field_ned_gauss = earth_field_ned_gauss(c.mag_declination_deg, c.mag_inclination_deg,
                                                     c.mag_strength_gauss)
        z3 = np.zeros(3)
        noisy = c.noise
        self._gyro_bias = _GaussMarkov(
            c.gyro_turn_on_bias_sigma_rad_s * self.rng.standard_normal(3) if noisy else z3.copy(),
            c.gyro_bias_correlation_time_s, c.gyro_random_walk_rad_s2_rthz)
        self._accel_bias = _GaussMarkov(
            c.accel_turn_on_bias_sigma_m_s2 * self.rng.standard_normal(3) if noisy else z3.copy(),
            c.accel_bias_correlation_time_s, c.accel_random_walk_m_s3_rthz)
        self._gps_error = _GaussMarkov(z3.copy(), c.gps_error_correlation_time_s, 1.0, stationary=True)
        self._gps_sigma = np.array([c.gps_horizontal_error_m, c.gps_horizontal_error_m, c.gps_vertical_error_m])
        if noisy:   # start the GPS error from its stationary distribution
            self._gps_error.value = self.rng.standard_normal(3)
        self._last_mag = self.field_ned_gauss.copy()
        self._dither_sign = {"mag": 1.0, "baro": 1.0}
        self._last_baro = (math.nan, math.nan, math.nan)

    # ------------------------------------------------------------------ HIL_SENSOR
    def sample(self, k: int, r_iq: np.ndarray, specific_force_frd_m_s2, body_rate_rad_s,
               altitude_amsl_m: float) -> SensorSample:
        """Readings at sensor step ``k`` (time ``k`` periods) for the true state given.

        Parameters
        ----------
        k : sensor step index (0, 1, ...): decides which of mag/baro are due
        r_iq : body-to-NED rotation of the quadrotor
        specific_force_frd_m_s2 : true specific force (see :func:`specific_force_frd`)
        body_rate_rad_s : true body rates, FRD
        altitude_amsl_m : true altitude of the quadrotor [m AMSL]
        """
        c = self.config
        dt = c.sensor_period_us * 1e-6
        rng = self.rng
        f = np.asarray(specific_force_frd_m_s2, dtype=float)
        w = np.asarray(body_rate_rad_s, dtype=float)
        if c.noise:
            acc = f + self._accel_bias.step(dt, rng) + c.accel_noise_density_m_s2_rthz / math.sqrt(dt) * rng.standard_normal(3)
            gyro = w + self._gyro_bias.step(dt, rng) + c.gyro_noise_density_rad_s_rthz / math.sqrt(dt) * rng.standard_normal(3)
        else:
            acc, gyro = f.copy(), w.copy()
        bits = ACCEL_BITS | GYRO_BITS
        if sample_due(k, c.sensor_period_us, c.mag_rate_hz):
            m = r_iq.T @ self.field_ned_gauss
            if c.noise:
                m = m + c.mag_noise_density_gauss_rthz * math.sqrt(c.mag_rate_hz) * rng.standard_normal(3)
            else:
                m = m + self._dither("mag") * c.dither_mag_gauss
            self._last_mag = m
            bits |= MAG_BITS
        if sample_due(k, c.sensor_period_us, c.baro_rate_hz):
            # the troposphere model holds up to 11 km (ISA_TROPOPAUSE_M); a vehicle above it reads 11 km
            altitude_amsl_m = min(float(altitude_amsl_m), ISA_TROPOPAUSE_M)
            p = isa_pressure_pa(altitude_amsl_m)
            if c.noise:
                p += c.baro_noise_pa * float(rng.standard_normal())
            else:
                p += self._dither("baro") * c.dither_baro_pa
            self._last_baro = (p / 100.0, isa_altitude_m(p), isa_temperature_k(altitude_amsl_m) - 273.15)
            bits |= BARO_BITS
        p_hpa, alt, temp = self._last_baro
        return SensorSample(acc, gyro, self._last_mag, p_hpa, alt, temp, bits)

    def _dither(self, sensor: str) -> float:
        """+1, -1, +1, ... for successive samples of ``sensor`` (the no-noise dither's sign)."""
        sign = self._dither_sign[sensor]
        self._dither_sign[sensor] = -sign
        return sign

    # ------------------------------------------------------------------ HIL_GPS
    def gps_due(self, k: int) -> bool:
        """True when a HIL_GPS is due at sensor step ``k``."""
        return sample_due(k, self.config.sensor_period_us, self.config.gps_rate_hz)

    def gps(self, position_ned_m, velocity_ned_m_s) -> GpsSample:
        """A GPS fix of the true position/velocity (NED from home) with the GPS error model."""
        c = self.config
        pos = np.asarray(position_ned_m, dtype=float)
        vel = np.asarray(velocity_ned_m_s, dtype=float)
        if c.noise:
            err = self._gps_sigma * self._gps_error.step(1.0 / c.gps_rate_hz, self.rng)
            vel = vel + c.gps_velocity_noise_m_s * self.rng.standard_normal(3)
        else:
            err = np.zeros(3)
        lat, lon, alt = c.home.to_mavlink_int(*(pos + err))
        ground = math.hypot(vel[0], vel[1])
        if ground > 0.1:
            cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100.0)) % 36000
        else:
            cog = 65535
        return GpsSample(lat, lon, alt, c.gps_eph_cm, c.gps_epv_cm, int(round(ground * 100.0)),
                         int(round(vel[0] * 100.0)), int(round(vel[1] * 100.0)), int(round(vel[2] * 100.0)),
                         cog, c.gps_satellites)
