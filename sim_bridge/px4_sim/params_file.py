"""PX4 parameters matching a vehicle file and the PX4 it goes to, written as a QGroundControl ``.params`` file.

The simulator turns PX4's motor outputs ``u`` in [0, 1] into thrust through the
vehicle file: ``PWM = p_min + u (p_max - p_min)`` (1000-2000 us in SITL, the
``[esc]`` range in HITL: :func:`sim_bridge.px4_sim.simulator.output_pwm_range_us`), rotor
speed from the ESC curve eq. (5.13) inverted, thrust ``k_t Omega^2`` (eq. (3.46)),
with ``Omega`` clipped to ``[rpm_min, rpm_max]``
(:func:`sim_bridge.px4_sim.simulator.rpm_from_controls`). PX4 must use the same numbers.
Only parameters the target has are written (names checked against the real
binaries with ``bin/px4-param --instance N show NAME``, docs/px4_sim.md):

* every target: ``THR_MDL_FAC``, PX4's thrust model ``rel_thrust = f u^2 + (1 - f) u``,
  ``f`` fitted by least squares to the simulated ``T(u) / T(1)`` on [0, 1];
  ``MPC_THR_HOVER``, the model's relative thrust at the true hover output
  ``u_h`` (``4 T(u_h) = (m^q + m^p) g``), so that PX4's inverse model maps the
  hover thrust to exactly ``u_h``.
* PX4 v1.17 (control allocation): ``CA_AIRFRAME`` 0, ``CA_ROTOR_COUNT`` 4 and
  ``CA_ROTORi_PX/PY`` at ``(+-a, +-a)`` in PX4's quad-X order
  (:data:`sim_bridge.px4_sim.simulator.PX4_OUTPUT_OF_MOTOR`: output i is motor i of
  eq. (3.48)), ``CA_ROTORi_KM = +-k_q / k_t`` [m] (positive: counter-clockwise,
  PX4's convention; motors 0 and 1), ``CA_ROTORi_CT`` = the rotor's thrust at
  full output [N]; ``PWM_MAIN_FUNC1..4`` = 101..104 (Motor 1..4).
  HITL only: ``PWM_MAIN_MIN1..4`` / ``PWM_MAIN_MAX1..4`` (the ``[esc]`` range, the
  flight controller's real outputs) and ``HIL_ACT_FUNC1..4`` = 101..104. SITL has
  neither (its simulated PWM is always 1000-2000 us).
* PX4 v1.13 (mixer files, no control allocation: no ``CA_*``, no ``PWM_MAIN_FUNCn``;
  the airframe's ``quad_w`` mixer fixes the geometry): ``COM_RC_IN_MODE`` 4 (no RC
  expected) and ``COM_RCL_EXCEPT`` 7 (no RC-loss failsafe in mission, hold and
  offboard), which a companion-only setup needs on v1.13 (without them: "Arming
  denied! manual control lost", and after takeoff "no RC and no datalink" -> RTL).
  HITL only: ``PWM_MAIN_MIN`` / ``PWM_MAIN_MAX`` (v1.13's global pulse range).

File format (QGroundControl "Save to file"): ``#`` comment lines, then one
parameter a line, tab-separated ``vehicle-id component-id name value type``
with the MAV_PARAM_TYPE (6 INT32, 9 REAL32).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from companion.params import VehicleParams
from sim_bridge.px4_sim.simulator import PX4_OUTPUT_OF_MOTOR, TARGETS, rpm_from_controls

#: PX4 versions whose parameter sets --export-params knows
PX4_VERSIONS = ("1.17", "1.13")
#: companion-only setups on PX4 v1.13 (no RC, no ground station)
COMPANION_ONLY_V113 = (("COM_RC_IN_MODE", 4), ("COM_RCL_EXCEPT", 7))

INT32, REAL32 = 6, 9


def rotor_thrust_N(vehicle: VehicleParams, u, target: str = "sitl") -> np.ndarray:
    """Thrust [N] of one rotor at PX4 output ``u`` (array), eq. (3.46) with the ESC curve eq. (5.13)."""
    u = np.atleast_1d(np.asarray(u, dtype=float))
    rpm = np.array([rpm_from_controls([x, x, x, x], vehicle, target)[0] for x in u])
    rpm = np.clip(rpm, vehicle.rpm_min, vehicle.rpm_max)
    return vehicle.k_t_N_per_rpm2 * rpm ** 2


def hover_output(vehicle: VehicleParams, target: str = "sitl") -> float:
    """PX4 motor output ``u_h`` at which four rotors carry ``(m^q + m^p) g`` (bisection on the monotonic curve)."""
    need = vehicle.total_mass_kg * vehicle.gravity_m_s2 / 4.0
    if rotor_thrust_N(vehicle, 1.0, target)[0] < need:
        raise ValueError("vehicle cannot hover: full-output thrust is below the weight")
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rotor_thrust_N(vehicle, mid, target)[0] < need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def thrust_model_factor(vehicle: VehicleParams, n: int = 201, target: str = "sitl") -> float:
    """THR_MDL_FAC ``f`` in [0, 1] fitting ``T(u)/T(1) = f u^2 + (1 - f) u`` by least squares."""
    u = np.linspace(0.0, 1.0, n)
    rel = rotor_thrust_N(vehicle, u, target) / rotor_thrust_N(vehicle, 1.0, target)[0]
    basis = u * u - u            # rel - u = f (u^2 - u)
    f = float(np.dot(basis, rel - u) / np.dot(basis, basis))
    return min(1.0, max(0.0, f))


def px4_parameters(vehicle: VehicleParams, target: str = "sitl",
                   px4_version: str = "1.17") -> list[tuple[str, float, int]]:
    """``(name, value, MAV_PARAM_TYPE)`` of the PX4 parameters matching ``vehicle`` on ``target``
    (``sitl`` or ``hitl``) running PX4 ``px4_version`` (``1.17`` or ``1.13``; module docstring)."""
    if target not in TARGETS:
        raise ValueError(f"target {target!r}: expected one of {', '.join(TARGETS)}")
    if px4_version not in PX4_VERSIONS:
        raise ValueError(f"PX4 version {px4_version!r}: expected one of {', '.join(PX4_VERSIONS)}")
    f = thrust_model_factor(vehicle, target=target)
    u_h = hover_output(vehicle, target)
    out: list[tuple[str, float, int]] = [("THR_MDL_FAC", f, REAL32),
                                         ("MPC_THR_HOVER", f * u_h * u_h + (1.0 - f) * u_h, REAL32)]
    pwm_min, pwm_max = int(round(vehicle.pwm_min_us)), int(round(vehicle.pwm_max_us))
    if px4_version == "1.13":
        out += [(name, value, INT32) for name, value in COMPANION_ONLY_V113]
        if target == "hitl":
            out += [("PWM_MAIN_MIN", pwm_min, INT32), ("PWM_MAIN_MAX", pwm_max, INT32)]
        return sorted(out)
    a = vehicle.arm_length_m
    km = vehicle.k_q_Nm_per_rpm2 / vehicle.k_t_N_per_rpm2
    # eq. (3.48) columns: motor 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW
    geometry = [(a, a, km), (-a, -a, km), (a, -a, -km), (-a, a, -km)]
    ct = float(rotor_thrust_N(vehicle, 1.0, target)[0])
    out += [("CA_AIRFRAME", 0, INT32), ("CA_ROTOR_COUNT", 4, INT32)]
    for motor, (px, py, k) in enumerate(geometry):
        i = PX4_OUTPUT_OF_MOTOR[motor]
        out += [(f"CA_ROTOR{i}_PX", px, REAL32), (f"CA_ROTOR{i}_PY", py, REAL32), (f"CA_ROTOR{i}_PZ", 0.0, REAL32),
                (f"CA_ROTOR{i}_KM", k, REAL32), (f"CA_ROTOR{i}_CT", ct, REAL32)]
    for i in range(4):
        out.append((f"PWM_MAIN_FUNC{i + 1}", 101 + i, INT32))
        if target == "hitl":
            out += [(f"PWM_MAIN_MIN{i + 1}", pwm_min, INT32), (f"PWM_MAIN_MAX{i + 1}", pwm_max, INT32),
                    (f"HIL_ACT_FUNC{i + 1}", 101 + i, INT32)]
    return sorted(out)


def export_parameters(vehicle_file=None, target: str = "sitl", px4_version: str = "1.17"):
    """:func:`px4_parameters` of a vehicle TOML (None: the shipped Pelican)."""
    return px4_parameters(VehicleParams.from_toml(vehicle_file), target, px4_version)


def format_qgc_params(params, system_id: int = 1, component_id: int = 1, source: str = "") -> str:
    """The text of a QGroundControl ``.params`` file."""
    lines = ["# Onboard parameters for Vehicle 1", "#", "# Stack: PX4 Pro", "# Vehicle: Multi-Rotor",
             f"# Written by slungload px4-sim --export-params{' from ' + source if source else ''}", "#",
             "# Vehicle-Id Component-Id Name Value Type"]
    for name, value, ptype in params:
        text = str(int(value)) if ptype == INT32 else format(float(np.float32(value)), ".9g")
        lines.append(f"{system_id}\t{component_id}\t{name}\t{text}\t{ptype}")
    return "\n".join(lines) + "\n"


def write_qgc_params(path: str | Path, vehicle: VehicleParams, source: str = "", target: str = "sitl",
                     px4_version: str = "1.17") -> list[tuple[str, float, int]]:
    """Write the parameters of ``vehicle`` for ``target`` / ``px4_version`` to ``path`` atomically; returns them."""
    params = px4_parameters(vehicle, target, px4_version)
    text = format_qgc_params(params, source=f"{source} for PX4 {px4_version} {target.upper()}" if source else "")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        from companion.flightlog import new_file_mode
        os.chmod(tmp, new_file_mode())              # mkstemp gives 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return params
