"""Synthetic test-stand data for ``slungload calibrate`` (thesis sec. 5.4).

Two formats, both with a known truth so that the fits can be checked:

* :func:`make_tyto_csv` -- a Tyto Robotics / RCbenchmark export of a PWM step
  test: UTF-8 byte-order mark, ``µ`` (U+00B5) and ``·`` (U+00B7) in the
  headers, a trailing comma on every line (an empty last column), an
  ``App message`` text column, negative torque, electrical and optical RPM.
  The rotor follows the PWM law of eq. (5.13) through a first-order lag, and
  thrust and torque follow eqs. (5.11)-(5.12) plus Gaussian noise.
* :func:`make_strobe_csv` -- the thesis's manual strobe-light table (sec. 5.4.2):
  one row per PWM value, one RPM reading per motor.

Usable from tests (the functions return the text and the truth) and as
``python -m tools.make_stand_data --out FILE [--format tyto|strobe] ...``.
All noise is drawn from ``numpy.random.default_rng(seed)``.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

#: thesis constants: eq. (5.11)/(5.12) (sec. 5.4.1) and eq. (5.13) with the sign of ``a``
#: corrected (the thesis prints +1.661e-6; only -1.661e-6 gives its 7800 RPM at 2000 us).
THESIS_K_T_N_PER_RPM2 = 1.993e-7
THESIS_K_Q_NM_PER_RPM2 = 3.3e-9
THESIS_PWM_COEFFICIENTS = (-1.661e-6, 0.149847, 931.336)

STANDARD_GRAVITY = 9.80665  # kgf and gf are defined with standard gravity

_THRUST_UNITS = {"N": 1.0, "kgf": STANDARD_GRAVITY, "gf": STANDARD_GRAVITY * 1e-3}
_TORQUE_UNITS = {"N·m": 1.0, "N·mm": 1e-3}

TYTO_COLUMNS = (
    "Time (s)", "ESC signal (µs)", "Servo 1 (µs)", "Servo 2 (µs)", "Servo 3 (µs)",
    "AccX (g)", "AccY (g)", "AccZ (g)", "Torque ({tq})", "Thrust ({th})", "Voltage (V)",
    "Current (A)", "Motor Electrical Speed (RPM)", "Motor Optical Speed (RPM)",
    "Electrical Power (W)", "Mechanical Power (W)", "Motor Efficiency (%)",
    "Propeller Mech. Efficiency (gf/W)", "Overall Efficiency (gf/W)", "Vibration (g)",
    "App message",
)


def true_rpm_from_pwm(pwm_us: np.ndarray, coefficients: Sequence[float]) -> np.ndarray:
    """RPM on the rising branch of ``PWM = a RPM^2 + b RPM + c`` (eq. (5.13)).

    Parameters
    ----------
    pwm_us : array
        ESC command [µs].
    coefficients : (a, b, c)
        eq. (5.13) coefficients [µs/RPM^2, µs/RPM, µs].

    Returns
    -------
    array
        Rotor speed [RPM]; negative where the command is below ``c``.
    """
    a, b, c = (float(v) for v in coefficients)
    pwm = np.asarray(pwm_us, dtype=float)
    if a == 0.0:
        return (pwm - c) / b
    disc = np.maximum(b * b + 4.0 * a * (pwm - c), 0.0)
    # numerically stable root with dPWM/dRPM = 2 a RPM + b > 0
    return 2.0 * (pwm - c) / (b + np.sqrt(disc))


def default_pwm_levels() -> np.ndarray:
    """A stepped sweep 1000 -> 2000 -> 1000 µs in 50 µs steps (the stand "cycles through" PWM)."""
    up = np.arange(1000.0, 2000.0 + 1e-9, 50.0)
    return np.concatenate([up, up[-2::-1]])


def simulate_step_test(*, k_t: float = THESIS_K_T_N_PER_RPM2, k_q: float = THESIS_K_Q_NM_PER_RPM2,
                       pwm_coefficients: Sequence[float] = THESIS_PWM_COEFFICIENTS,
                       pwm_levels: Sequence[float] | None = None, step_s: float = 4.0,
                       rate_hz: float = 40.0, motor_tau_s: float = 0.08,
                       spin_min_pwm_us: float = 1050.0, rpm_noise: float = 60.0,
                       thrust_noise_N: float = 0.03, torque_noise_Nm: float = 0.002,
                       torque_sign: float = -1.0, pole_ratio: float = 1.0,
                       voltage_V: float = 12.2, voltage_drop_V: float = 0.0,
                       seed: int = 0) -> dict[str, np.ndarray]:
    """Time series of a PWM step test, in SI units and RPM.

    The rotor speed approaches ``RPM(PWM)`` of eq. (5.13) with a first-order
    lag ``motor_tau_s``; thrust is ``k_t RPM^2`` (eq. (5.11)) and torque
    ``torque_sign k_q RPM^2`` (eq. (5.12)), each with white Gaussian noise.
    Below ``spin_min_pwm_us`` the motor does not turn (RPM 0).

    Returns
    -------
    dict
        ``t_s, pwm_us, rpm_true, rpm_optical, rpm_electrical, thrust_N, torque_Nm,
        voltage_V, current_A``.
    """
    rng = np.random.default_rng(seed)
    levels = default_pwm_levels() if pwm_levels is None else np.asarray(pwm_levels, dtype=float)
    n_step = max(1, int(round(step_s * rate_hz)))
    pwm = np.repeat(levels, n_step)
    n = pwm.size
    t = np.arange(n) / rate_hz
    target = np.where(pwm >= spin_min_pwm_us, np.maximum(true_rpm_from_pwm(pwm, pwm_coefficients), 0.0), 0.0)
    alpha = 1.0 - math.exp(-1.0 / (rate_hz * motor_tau_s)) if motor_tau_s > 0 else 1.0
    rpm = np.empty(n)
    r = 0.0
    for i in range(n):
        r += alpha * (target[i] - r)
        rpm[i] = r
    spinning = rpm > 1.0
    rpm_opt = np.where(spinning, rpm + rng.normal(0.0, rpm_noise, n), 0.0)
    rpm_opt = np.maximum(rpm_opt, 0.0)
    rpm_el = np.where(spinning, pole_ratio * rpm + rng.normal(0.0, rpm_noise, n), 0.0)
    rpm_el = np.maximum(rpm_el, 0.0)
    thrust = k_t * rpm ** 2 + rng.normal(0.0, thrust_noise_N, n)
    torque = torque_sign * k_q * rpm ** 2 + rng.normal(0.0, torque_noise_Nm, n)
    mech_power = np.abs(k_q * rpm ** 2) * rpm * 2.0 * math.pi / 60.0
    volt = voltage_V - voltage_drop_V * (t / max(t[-1], 1e-9)) + rng.normal(0.0, 0.005, n)
    current = mech_power / (0.75 * volt) + 0.1
    return {"t_s": t, "pwm_us": pwm, "rpm_true": rpm, "rpm_optical": rpm_opt,
            "rpm_electrical": rpm_el, "thrust_N": thrust, "torque_Nm": torque,
            "voltage_V": volt, "current_A": current}


def make_tyto_csv(path: str | Path | None = None, *, thrust_unit: str = "kgf", torque_unit: str = "N·m",
                  optical: bool = True, bom: bool = True, trailing_comma: bool = True,
                  **kwargs) -> tuple[str, dict]:
    """Write (or return) a Tyto/RCbenchmark-format CSV of a simulated step test.

    Parameters
    ----------
    path : path or None
        Where to write (UTF-8, BOM if ``bom``); ``None`` only returns the text.
    thrust_unit : {"kgf", "gf", "N"}
        Unit of the ``Thrust (...)`` column.
    torque_unit : {"N·m", "N·mm"}
        Unit of the ``Torque (...)`` column.
    optical : bool
        Include a working optical RPM probe; ``False`` writes zeros there, as the
        software does when no probe is connected.
    **kwargs
        Passed to :func:`simulate_step_test` (``k_t``, ``k_q``, ``pwm_coefficients``,
        noise levels, ``pole_ratio``, ``seed``...).

    Returns
    -------
    (text, truth)
        The file text (without BOM) and the simulated series plus the true constants.
    """
    if thrust_unit not in _THRUST_UNITS:
        raise ValueError(f"thrust_unit must be one of {sorted(_THRUST_UNITS)}, got {thrust_unit!r}")
    if torque_unit not in _TORQUE_UNITS:
        raise ValueError(f"torque_unit must be one of {sorted(_TORQUE_UNITS)}, got {torque_unit!r}")
    s = simulate_step_test(**kwargs)
    header = [c.format(tq=torque_unit, th=thrust_unit) for c in TYTO_COLUMNS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header + ([""] if trailing_comma else []))
    n = s["t_s"].size
    thrust_out = s["thrust_N"] / _THRUST_UNITS[thrust_unit]
    torque_out = s["torque_Nm"] / _TORQUE_UNITS[torque_unit]
    rpm_opt = s["rpm_optical"] if optical else np.zeros(n)
    prev_pwm = None
    rng = np.random.default_rng(kwargs.get("seed", 0) + 1)
    for i in range(n):
        pwm = s["pwm_us"][i]
        if i == 0:
            msg = "Tare complete"
        elif pwm != prev_pwm:
            msg = f"Step: ESC {pwm:.0f} us, hold {kwargs.get('step_s', 4.0):g} s"
        else:
            msg = ""
        prev_pwm = pwm
        e_pow = s["voltage_V"][i] * s["current_A"][i]
        m_pow = abs(s["torque_Nm"][i]) * s["rpm_true"][i] * 2.0 * math.pi / 60.0
        thrust_gf = s["thrust_N"][i] / STANDARD_GRAVITY * 1e3
        row = [
            f"{s['t_s'][i]:.3f}", f"{pwm:.0f}", "0", "0", "0",
            f"{rng.normal(0, 0.05):.4f}", f"{rng.normal(0, 0.05):.4f}", f"{rng.normal(-1, 0.05):.4f}",
            f"{torque_out[i]:.6g}", f"{thrust_out[i]:.6g}", f"{s['voltage_V'][i]:.3f}",
            f"{s['current_A'][i]:.3f}", f"{s['rpm_electrical'][i]:.0f}", f"{rpm_opt[i]:.0f}",
            f"{e_pow:.2f}", f"{m_pow:.2f}", f"{100 * m_pow / e_pow:.1f}" if e_pow > 0 else "",
            f"{thrust_gf / m_pow:.3f}" if m_pow > 0.5 else "",
            f"{thrust_gf / e_pow:.3f}" if e_pow > 0.5 else "",
            f"{abs(rng.normal(0, 0.2)):.3f}", msg,
        ]
        w.writerow(row + ([""] if trailing_comma else []))
    text = buf.getvalue()
    if path is not None:
        Path(path).write_text(("\ufeff" if bom else "") + text, encoding="utf-8")
    truth = dict(s)
    truth.update(k_t=kwargs.get("k_t", THESIS_K_T_N_PER_RPM2), k_q=kwargs.get("k_q", THESIS_K_Q_NM_PER_RPM2),
                 pwm_coefficients=tuple(kwargs.get("pwm_coefficients", THESIS_PWM_COEFFICIENTS)))
    return text, truth


def make_strobe_csv(path: str | Path | None = None, *,
                    pwm_coefficients: Sequence[float] = THESIS_PWM_COEFFICIENTS,
                    pwm_levels: Sequence[float] | None = None,
                    motor_offsets_rpm: Sequence[float] = (-200.0, -190.0, 190.0, 200.0),
                    rpm_noise: float = 25.0, voltage_V: float | None = 12.2,
                    seed: int = 0) -> tuple[str, dict]:
    """Write (or return) a strobe-light table: one row per PWM, one RPM column per motor.

    Each motor reads ``RPM(PWM) + offset + noise`` with ``RPM(PWM)`` from eq. (5.13);
    the offsets model the thesis's observation (sec. 5.4.2) that two motors ran
    about 400 RPM faster than the other two. With offsets averaging zero, the
    per-row mean follows eq. (5.13).

    Returns
    -------
    (text, truth)
        ``truth`` has ``pwm_us``, ``rpm_mean_true`` and ``pwm_coefficients``.
    """
    rng = np.random.default_rng(seed)
    levels = (np.arange(1100.0, 2000.0 + 1e-9, 50.0) if pwm_levels is None
              else np.asarray(pwm_levels, dtype=float))
    base = true_rpm_from_pwm(levels, pwm_coefficients)
    offs = np.asarray(motor_offsets_rpm, dtype=float)
    readings = base[:, None] + offs[None, :] + rng.normal(0.0, rpm_noise, (levels.size, offs.size))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    header = ["PWM (µs)"] + [f"Motor {k + 1} (RPM)" for k in range(offs.size)]
    if voltage_V is not None:
        header.append("Voltage (V)")
    w.writerow(header)
    for i, p in enumerate(levels):
        row = [f"{p:.0f}"] + [f"{v:.0f}" for v in readings[i]]
        if voltage_V is not None:
            row.append(f"{voltage_V:.2f}")
        w.writerow(row)
    text = buf.getvalue()
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text, {"pwm_us": levels, "rpm_mean_true": base + offs.mean(), "readings": readings,
                  "pwm_coefficients": tuple(pwm_coefficients)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.make_stand_data", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--format", choices=("tyto", "strobe"), default="tyto")
    p.add_argument("--k-t", type=float, default=THESIS_K_T_N_PER_RPM2, help="true k_t [N/RPM^2]")
    p.add_argument("--k-q", type=float, default=THESIS_K_Q_NM_PER_RPM2, help="true k_q [N m/RPM^2]")
    p.add_argument("--pwm-coefficients", type=float, nargs=3, default=THESIS_PWM_COEFFICIENTS,
                   metavar=("A", "B", "C"), help="true eq. (5.13) law PWM = A RPM^2 + B RPM + C")
    p.add_argument("--thrust-unit", choices=sorted(_THRUST_UNITS), default="kgf")
    p.add_argument("--torque-unit", choices=sorted(_TORQUE_UNITS), default="N·m")
    p.add_argument("--rpm-noise", type=float, default=60.0, help="RPM noise sigma [RPM]")
    p.add_argument("--thrust-noise", type=float, default=0.03, help="thrust noise sigma [N]")
    p.add_argument("--torque-noise", type=float, default=0.002, help="torque noise sigma [N m]")
    p.add_argument("--pole-ratio", type=float, default=1.0,
                   help="electrical/optical RPM ratio (not 1 = wrong pole count in the software)")
    p.add_argument("--voltage-drop", type=float, default=0.0, help="supply sag over the run [V]")
    p.add_argument("--step-s", type=float, default=4.0, help="tyto: seconds each PWM step is held (4)")
    p.add_argument("--rate-hz", type=float, default=40.0, help="tyto: samples per second (40)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    if a.format == "tyto":
        make_tyto_csv(a.out, k_t=a.k_t, k_q=a.k_q, pwm_coefficients=a.pwm_coefficients,
                      thrust_unit=a.thrust_unit, torque_unit=a.torque_unit, rpm_noise=a.rpm_noise,
                      thrust_noise_N=a.thrust_noise, torque_noise_Nm=a.torque_noise,
                      pole_ratio=a.pole_ratio, voltage_drop_V=a.voltage_drop, step_s=a.step_s,
                      rate_hz=a.rate_hz, seed=a.seed)
    else:
        make_strobe_csv(a.out, pwm_coefficients=a.pwm_coefficients, seed=a.seed)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
