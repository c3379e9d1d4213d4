"""``slungload calibrate``: propeller and ESC constants from test-stand CSV files (thesis sec. 5.4).

Top-level imports are light (the standard library only); numpy, scipy and matplotlib are
imported when a command runs.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Shipped sample files (synthetic; ``calibration/data/README.md`` gives their true constants).
DATA_DIR = Path(__file__).resolve().parent / "data"
SAMPLE_FILES = ("stand_export.csv", "strobe.csv")

HELP = "fit propeller (k_t, k_q) and ESC (PWM-RPM, eq. 5.13) constants from test-stand CSV files"
DESCRIPTION = """\
Characterise a propeller and an ESC/motor from thrust-stand logs (thesis sec. 5.4).

  slungload calibrate propeller FILE.csv [--out DIR] [--update VEHICLE.toml]
      Savitzky-Golay smoothing (order 1; frames 21 RPM/thrust, 101 torque, RPM twice),
      then zero-intercept fits F = k_t RPM^2 (eq. 5.11) and M = +-k_q RPM^2 (eq. 5.12).

  slungload calibrate esc FILE.csv [--out DIR] [--update VEHICLE.toml]
      Quadratic PWM = a RPM^2 + b RPM + c (eq. 5.13), Omega_min, Omega_max at --pwm-max,
      and PX4's THR_MDL_FAC. FILE is a Tyto/RCbenchmark step test or a strobe table
      (one row per PWM, one RPM column per motor).

Inputs: Tyto Robotics / RCbenchmark exports (units from the headers) or plain CSV with
--rpm-col/--thrust-col/--torque-col/--pwm-col; a column without a unit in its header needs
--thrust-unit/--torque-unit/--rpm-unit/--pwm-unit. UTF-8, UTF-16 and cp1252 files, ',' or ';'
separators (decimal commas) and quoted cells are read; large files are streamed.

Refused (exit status 2, one line FILE:LINE:COLUMN: message, nothing written, the --update
file untouched): missing, ambiguous or unit-less columns; empty, non-numeric, non-finite or
implausible cells in a used column; fewer than --min-operating-points distinct operating
points; R^2 below --min-r2.

Sample files (synthetic, with known true constants; see calibration/data/README.md):
  {data}/stand_export.csv   Tyto/RCbenchmark step test (k_t 1.993e-7 N/RPM^2, k_q 3.3e-9 N m/RPM^2)
  {data}/strobe.csv         strobe table (eq. 5.13 with a = -1.661e-6, b = 0.149847, c = 931.336)
The bare names stand_export.csv and strobe.csv find these when no such file exists here.
Make more with: python -m tools.make_stand_data --out FILE.csv [--format tyto|strobe] [--seed N]
""".replace("{data}", str(DATA_DIR))

EXIT_BAD_INPUT = 2


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.csv", help="test-stand CSV file")
    p.add_argument("--out", metavar="DIR", help="write the JSON report, TOML snippet and plots here")
    p.add_argument("--update", metavar="VEHICLE.toml",
                   help="set the fitted keys in this vehicle file, keeping everything else and its comments")
    p.add_argument("--no-plots", action="store_true", help="do not draw the PNG plots")
    p.add_argument("--rpm-col", metavar="NAME", help="RPM column header (default: Tyto optical, else electrical)")
    p.add_argument("--rpm-unit", metavar="UNIT", help="RPM column unit (RPM, rad/s, Hz); default from header")
    p.add_argument("--rpm-source", choices=("auto", "optical", "electrical"), default="auto",
                   help="Tyto speed column: optical (preferred by auto when it holds readings) or electrical")
    p.add_argument("--pwm-col", metavar="NAME", help="PWM column header (default 'ESC signal (µs)')")
    p.add_argument("--pwm-unit", metavar="UNIT", help="PWM column unit (us, ms); default from header")
    p.add_argument("--voltage-col", metavar="NAME", help="supply-voltage column (default 'Voltage (V)')")
    p.add_argument("--voltage-tolerance", type=float, default=0.3, metavar="V",
                   help="warn when the supply voltage varies by more than this [V] (default 0.3)")
    p.add_argument("--min-r2", type=float, default=None, metavar="R2",
                   help="refuse a fit whose R^2 is below this (default 0.95)")
    p.add_argument("--min-operating-points", type=int, default=None, metavar="N",
                   help="refuse data with fewer distinct operating points (default 3 propeller, 4 esc)")
    p.add_argument("--frame-rpm", type=int, default=21, metavar="N", help="Savitzky-Golay frame for RPM (21)")
    p.add_argument("--rpm-passes", type=int, default=2, metavar="N", help="times RPM is smoothed (2)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``propeller`` and ``esc`` sub-subcommands."""
    sub = parser.add_subparsers(dest="calibrate_kind", metavar="{propeller,esc}")
    p = sub.add_parser("propeller", help="k_t and k_q from thrust/torque vs RPM (sec. 5.4.1)",
                       description="Propeller constants k_t [N/RPM^2] and k_q [N m/RPM^2], eqs. (5.11)-(5.12). "
                                   f"Sample: {DATA_DIR / 'stand_export.csv'}; more with "
                                   "python -m tools.make_stand_data.")
    _common(p)
    p.add_argument("--thrust-col", metavar="NAME", help="thrust column header (default: first 'Thrust (...)')")
    p.add_argument("--thrust-unit", metavar="UNIT", help="thrust unit (N, kgf, gf, lbf); default from header")
    p.add_argument("--torque-col", metavar="NAME", help="torque column header (default: first 'Torque (...)')")
    p.add_argument("--torque-unit", metavar="UNIT", help="torque unit (N·m, N·mm, ozf·in...); default from header")
    p.add_argument("--frame-thrust", type=int, default=21, metavar="N", help="Savitzky-Golay frame for thrust (21)")
    p.add_argument("--frame-torque", type=int, default=101, metavar="N", help="Savitzky-Golay frame for torque (101)")
    p.add_argument("--filter-bias-tolerance", type=float, default=0.005, metavar="F",
                   help="warn when a filtered slope differs from the raw-data slope by more than this fraction (0.005)")

    e = sub.add_parser("esc", help="PWM-RPM law (eq. 5.13), Omega_min/max and THR_MDL_FAC (sec. 5.4.2)",
                       description="ESC/motor law PWM = a RPM^2 + b RPM + c (eq. 5.13) from a Tyto step "
                                   f"test or a strobe table. Samples: {DATA_DIR / 'strobe.csv'}, "
                                   f"{DATA_DIR / 'stand_export.csv'}; more with python -m tools.make_stand_data.")
    _common(e)
    e.add_argument("--format", choices=("auto", "tyto", "strobe"), default="auto",
                   help="input layout (auto: strobe when there are per-motor RPM columns)")
    e.add_argument("--motor-cols", metavar="NAMES",
                   help="strobe table: comma-separated motor RPM column headers (default 'Motor N (...)')")
    e.add_argument("--pwm-min", type=float, metavar="US",
                   help="PWM at zero command for THR_MDL_FAC [us] (default: --update file's pwm_min_us, else 1000)")
    e.add_argument("--pwm-max", type=float, metavar="US",
                   help="maximum PWM, gives Omega_max [us] (default: --update file's pwm_max_us, else 2000)")
    e.add_argument("--settle-fraction", type=float, default=0.5, metavar="F",
                   help="step test: fraction of each PWM step dropped as spin-up before averaging (0.5)")
    e.add_argument("--bin-width", type=float, default=10.0, metavar="US",
                   help="continuous sweep: PWM bin width for averaging [us] (10)")
    e.add_argument("--supply-voltage", type=float, metavar="V",
                   help="nominal supply voltage to record when the file has no voltage column")
    from calibration.camera import add_camera_parser   # `calibrate camera`: calibration/camera.py
    add_camera_parser(sub)
    parser.set_defaults(_calibrate_parser=parser)


def run(args: argparse.Namespace) -> int:
    """Run ``calibrate propeller`` or ``calibrate esc``; 2 on bad input (one-line message)."""
    kind = getattr(args, "calibrate_kind", None)
    if kind == "camera":
        from calibration.camera import run as run_camera
        return run_camera(args)
    if kind is None:
        args._calibrate_parser.print_help()
        return EXIT_BAD_INPUT
    _use_sample(args)
    try:
        if kind == "propeller":
            return _run_propeller(args)
        return _run_esc(args)
    except ValueError as exc:   # CalibrationInputError is a ValueError
        msg = " ".join(str(exc).split())
        if not msg.startswith(str(args.file)) and not msg.startswith(str(getattr(args, "update", None) or "\0")):
            msg = f"{args.file}: {msg}"
        print(f"slungload calibrate {kind}: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:      # writing --out / --update failed (permissions, disk full)
        print(f"slungload calibrate {kind}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1


# ---------------------------------------------------------------------------
def _use_sample(args) -> None:
    """A bare shipped sample name (``stand_export.csv``, ``strobe.csv``) that does not exist in
    the working directory means the shipped sample; say so."""
    f = Path(str(args.file))
    if str(f) in SAMPLE_FILES and not f.exists() and (DATA_DIR / f.name).is_file():
        args.file = str(DATA_DIR / f.name)
        print(f"note: using the shipped sample {args.file} (synthetic; true constants in "
              f"{DATA_DIR / 'README.md'})")


def _check_quality(path: str, what: str, column: str | None, r2: float, min_r2: float, eq: str) -> None:
    from calibration.readers import CalibrationInputError

    if not (r2 >= min_r2):         # NaN fails too
        raise CalibrationInputError(
            path, None, f"R^2 of the {what} fit is {r2:.3f}, below --min-r2 {min_r2:g}: the data do not follow "
            f"{eq}; check the columns, units and the test, or lower --min-r2", column)


def _check_points(path: str, n: int, minimum: int, column: str | None, what: str) -> None:
    from calibration.readers import CalibrationInputError

    if n < minimum:
        raise CalibrationInputError(
            path, None, f"only {n} distinct operating point{'s' if n != 1 else ''} ({what}); the fit needs at least "
            f"{minimum} (--min-operating-points): record a test that steps through the speed range", column)


def _check_finite(path: str, values: dict) -> None:
    import math

    from calibration.readers import CalibrationInputError

    for k, v in values.items():
        for x in (v if isinstance(v, (list, tuple)) else [v]):
            if not math.isfinite(float(x)):
                raise CalibrationInputError(path, None, f"the fit gave a non-finite {k} ({x}); nothing written")


def _warn(msgs) -> None:
    for m in msgs:
        print(f"warning: {m}", file=sys.stderr)


def _frames_check(path: str, lines, n: int, frames: dict[str, tuple[str, int]]) -> None:
    from calibration.readers import CalibrationInputError

    for _key, (column, frame) in sorted(frames.items(), key=lambda kv: -kv[1][1]):
        if frame % 2 == 0 or frame < 1:
            raise ValueError(f"Savitzky-Golay frame must be an odd positive number, got {frame}")
        if n < frame:
            raise CalibrationInputError(path, int(lines[-1]) if len(lines) else None,
                                        f"only {n} data rows, fewer than the Savitzky-Golay frame of {frame}; "
                                        "record a longer run or pass a smaller --frame-* value", column)


def _finish(args, files: dict, snippet: str, warnings, notes, emit) -> None:
    """Validate the vehicle update, print the warnings, notes and results (``emit``), then write --out
    and --update."""
    from calibration.report import atomic_write_text, merged_vehicle_text, write_output_dir

    merged = merged_vehicle_text(args.update, snippet) if args.update else None
    _warn(warnings)
    for n in notes:
        print(f"note: {n}")
    emit()
    if args.out:
        paths = write_output_dir(args.out, files)
        print(f"wrote {', '.join(str(p) for p in paths)}")
    if merged is not None:
        atomic_write_text(args.update, merged)
        print(f"updated {args.update}")


def _column_spec(args):
    """The ``--*-col`` / ``--*-unit`` / ``--rpm-source`` choices (thrust and torque: ``propeller`` only)."""
    from calibration.readers import ColumnSpec

    return ColumnSpec(rpm_col=args.rpm_col, thrust_col=getattr(args, "thrust_col", None),
                      torque_col=getattr(args, "torque_col", None), pwm_col=args.pwm_col,
                      voltage_col=args.voltage_col, rpm_unit=args.rpm_unit,
                      thrust_unit=getattr(args, "thrust_unit", None), torque_unit=getattr(args, "torque_unit", None),
                      pwm_unit=args.pwm_unit, rpm_source=args.rpm_source)


def _quality_gates(args, default_min_points: int) -> tuple[float, int]:
    """``(min_r2, min_operating_points)``: the flags, else the defaults (``calibration.fits``)."""
    from calibration import fits

    min_r2 = fits.DEFAULT_MIN_R2 if args.min_r2 is None else args.min_r2
    return min_r2, default_min_points if args.min_operating_points is None else args.min_operating_points


# ---------------------------------------------------------------------------
# propeller, sec. 5.4.1
# ---------------------------------------------------------------------------
def _run_propeller(args) -> int:
    import numpy as np

    from calibration import fits, readers, report

    s = readers.read_stand(args.file, _column_spec(args), need=("thrust", "torque"))
    frames = fits.SmoothingFrames(rpm=args.frame_rpm, thrust=args.frame_thrust, torque=args.frame_torque,
                                  rpm_passes=args.rpm_passes)
    _frames_check(s.path, s.lines, s.rpm.size, {"rpm": (s.rpm_column, frames.rpm),
                                                 "thrust": (s.thrust_column, frames.thrust),
                                                 "torque": (s.torque_column, frames.torque)})
    min_r2, min_pts = _quality_gates(args, fits.DEFAULT_MIN_POINTS_PROPELLER)
    n_pts = fits.operating_points(s.rpm)
    _check_points(s.path, n_pts, min_pts, s.rpm_column,
                  f"RPM {float(np.min(s.rpm)):.0f}-{float(np.max(s.rpm)):.0f}")
    fit = fits.fit_propeller(s.rpm, s.thrust_N, s.torque_Nm, frames)
    _check_quality(s.path, "thrust", s.thrust_column, fit.thrust.r2, min_r2, "F = k_t RPM^2 (eq. 5.11)")
    _check_quality(s.path, "torque", s.torque_column, fit.torque.r2, min_r2, "M = k_q RPM^2 (eq. 5.12)")
    _check_finite(s.path, {"k_t": fit.k_t_N_per_rpm2, "k_q": fit.k_q_Nm_per_rpm2})
    volt, vwarn = report.voltage_summary(s.voltage_V, args.voltage_tolerance)
    vwarn = [w for w in vwarn if not w.startswith("no supply voltage")]  # k_t, k_q do not depend on it
    warnings = list(s.warnings) + vwarn + _filter_bias_warnings(fit, args.filter_bias_tolerance)
    data = _propeller_report(s, fit, frames, n_pts, (min_r2, min_pts), volt, warnings)
    header = (f"Vehicle-file keys from 'slungload calibrate propeller {Path(s.path).name}' (thesis sec. 5.4.1)\n"
              f"R^2 thrust {fit.thrust.r2:.5f}, torque {fit.torque.r2:.5f}, {s.rpm.size} samples")
    snippet = report.snippet_toml(
        {"propeller": {"k_t_N_per_rpm2": _sig(fit.k_t_N_per_rpm2), "k_q_Nm_per_rpm2": _sig(fit.k_q_Nm_per_rpm2)}},
        header, {("propeller", "k_t_N_per_rpm2"): "eq. (5.11)", ("propeller", "k_q_Nm_per_rpm2"): "eq. (5.12)"})
    files = {"propeller.json": report.json_text(data), "propeller.toml": snippet,
             **({} if args.no_plots else _propeller_plots(fit))}

    def emit():
        print(f"{s.path}: {s.rpm.size} samples, {n_pts} operating points, RPM from '{s.rpm_column}' "
              f"({s.rpm_source})")
        print(f"k_t = {fit.k_t_N_per_rpm2:.5g} N/RPM^2 (+- {fit.thrust.slope_se:.2g}), R^2 {fit.thrust.r2:.5f}; "
              f"= {fit.k_t_N_per_rad_s2:.5g} N/(rad/s)^2")
        print(f"k_q = {fit.k_q_Nm_per_rpm2:.5g} N m/RPM^2 (+- {fit.torque.slope_se:.2g}), R^2 {fit.torque.r2:.5f}; "
              f"torque sign {fit.torque_sign:+d}; k_q/k_t = {fit.moment_constant_m:.5g} m")

    _finish(args, files, snippet, warnings, s.notes, emit)
    return 0


def _filter_bias_warnings(fit, tolerance: float) -> list[str]:
    """A warning per constant whose filtered-data fit differs from the raw-sample fit by more than ``tolerance``."""
    bias_t, bias_q = fit.filter_bias
    return [f"{label} from the filtered data differs by {100 * bias:+.2f} % from the fit to the "
            f"raw samples: the Savitzky-Golay frame spans a large RPM change (short PWM steps "
            f"or a fast sweep); use a shorter {flag}"
            for label, bias, flag in (("k_t", bias_t, "--frame-thrust/--frame-rpm"), ("k_q", bias_q, "--frame-torque"))
            if abs(bias) > tolerance]


def _propeller_report(s, fit, frames, n_pts: int, gates: tuple[float, int], volt: dict, warnings: list) -> dict:
    """propeller.json: the constants of eqs. (5.11)-(5.12), their quality, the filter's bias, the input."""
    import numpy as np

    bias_t, bias_q = fit.filter_bias
    return {
        "command": "propeller", "source": s.path, "equations": "F = k_t RPM^2 (5.11), M = +-k_q RPM^2 (5.12)",
        "k_t_N_per_rpm2": fit.k_t_N_per_rpm2, "k_q_Nm_per_rpm2": fit.k_q_Nm_per_rpm2,
        "r2_thrust": fit.thrust.r2, "r2_torque": fit.torque.r2, "n_samples": int(s.rpm.size),
        "k_t_se_N_per_rpm2": fit.thrust.slope_se, "k_q_se_Nm_per_rpm2": fit.torque.slope_se,
        "standard_error_note": "assumes independent residuals; filtered samples are correlated, so a lower bound",
        "torque_sign": fit.torque_sign,
        "k_t_unfiltered_N_per_rpm2": fit.thrust_unfiltered.slope,
        "k_q_unfiltered_Nm_per_rpm2": abs(fit.torque_unfiltered.slope),
        "filter_bias": {"k_t": bias_t, "k_q": bias_q},
        "k_t_N_per_rad_s2": fit.k_t_N_per_rad_s2, "k_q_Nm_per_rad_s2": fit.k_q_Nm_per_rad_s2,
        "moment_constant_m": fit.moment_constant_m,
        "rms_residual_thrust_N": fit.thrust.rms_residual, "rms_residual_torque_Nm": fit.torque.rms_residual,
        "rpm_range": [float(np.min(fit.rpm_s)), float(np.max(fit.rpm_s))],
        "columns": {"rpm": s.rpm_column, "thrust": s.thrust_column, "torque": s.torque_column},
        "rpm_source": s.rpm_source, "operating_points": n_pts,
        "quality_gates": {"min_r2": gates[0], "min_operating_points": gates[1]},
        "units_in_file": s.units,
        "savgol": {"order": frames.order, "frame_rpm": frames.rpm, "frame_thrust": frames.thrust,
                   "frame_torque": frames.torque, "rpm_passes": frames.rpm_passes, "mode": "interp"},
        "voltage": volt, "notes": s.notes, "warnings": warnings,
    }


def _propeller_plots(fit) -> dict:
    """The thrust and torque line fits against RPM^2 (eqs. (5.11), (5.12)), drawn when written."""
    from calibration import report

    x = fit.rpm_s ** 2
    return {
        "propeller_thrust.png": lambda p: report.plot_line_fit(
            p, x, fit.thrust_s_N, fit.k_t_N_per_rpm2, title="Thrust versus RPM$^2$ (eq. 5.11)",
            xlabel="RPM$^2$", ylabel="thrust [N]", r2=fit.thrust.r2),
        "propeller_torque.png": lambda p: report.plot_line_fit(
            p, x, fit.torque_s_Nm, fit.torque_sign * fit.k_q_Nm_per_rpm2, title="Moment versus RPM$^2$ (eq. 5.12)",
            xlabel="RPM$^2$", ylabel="torque [N m]", r2=fit.torque.r2),
    }


def _sig(v: float, digits: int = 6) -> float:
    return float(f"{v:.{digits}g}")


# ---------------------------------------------------------------------------
# ESC, sec. 5.4.2
# ---------------------------------------------------------------------------
def _vehicle_pwm_range(args) -> tuple[float, float]:
    lo, hi = 1000.0, 2000.0
    if args.update:
        from companion.params import VehicleParams

        vp = VehicleParams.from_toml(args.update)
        lo, hi = vp.pwm_min_us, vp.pwm_max_us
    return (args.pwm_min if args.pwm_min is not None else lo, args.pwm_max if args.pwm_max is not None else hi)


@dataclass(frozen=True)
class _EscPoints:
    """The operating points an ESC fit is made from, and what the input said about them.

    ``pwm_us``, ``rpm`` (the mean RPM per point), ``rpm_low`` (the reading Omega_min is taken
    from), ``spread_rpm`` (error bars, or None), ``rows`` (esc.json's per-point table),
    ``voltage_V`` (samples or None), ``columns`` (esc.json's ``columns``), ``n_samples``,
    ``rpm_min_basis`` (how Omega_min was read), ``warnings`` and ``notes`` of the reader.
    """

    pwm_us: Any
    rpm: Any
    rpm_low: Any
    spread_rpm: Any
    rows: list
    voltage_V: Any
    columns: dict
    n_samples: int
    rpm_min_basis: str
    warnings: tuple[str, ...]
    notes: tuple[str, ...]


def _strobe_points(args, table) -> _EscPoints:
    """A strobe table: one row per PWM, one RPM column per motor (their mean is the point)."""
    import numpy as np

    from calibration import readers

    st = readers.read_strobe(args.file, pwm_col=args.pwm_col,
                             motor_cols=[c.strip() for c in args.motor_cols.split(",")] if args.motor_cols else None,
                             pwm_unit=args.pwm_unit, rpm_unit=args.rpm_unit, table=table)
    rows = [{"line": int(ln), "pwm_us": float(p), "rpm_mean": float(m), "rpm_min": float(np.nanmin(r)),
             "rpm_max": float(np.nanmax(r)), "spread_rpm": float(np.nanmax(r) - np.nanmin(r)),
             "n_readings": int(np.count_nonzero(np.isfinite(r)))}
            for ln, p, m, r in zip(st.lines, st.pwm_us, st.rpm_mean, st.rpm)]
    return _EscPoints(st.pwm_us, st.rpm_mean, np.nanmin(st.rpm, axis=1), st.rpm_spread, rows, st.voltage_V,
                      {"pwm": None, "motors": st.motor_columns}, int(st.pwm_us.size),
                      "lowest single motor reading at the lowest PWM that spun the motors (sec. 5.4.2)",
                      tuple(st.warnings), tuple(st.notes))


def _stand_points(args, table) -> _EscPoints:
    """A Tyto/RCbenchmark log: a step test averaged per PWM step, or a continuous sweep binned by PWM."""
    import numpy as np

    from calibration import fits, readers

    s = readers.read_stand(args.file, _column_spec(args), need=("pwm",), table=table)
    columns = {"pwm": s.pwm_column, "rpm": s.rpm_column, "rpm_source": s.rpm_source}
    if fits.is_stepped(s.pwm_us):
        lv = fits.steady_levels(s.pwm_us, s.rpm, settle_fraction=args.settle_fraction)
        if lv["pwm_us"].size < 3:
            raise readers.CalibrationInputError(s.path, int(s.lines[-1]), "fewer than three PWM steps with "
                                                "enough samples to average", s.pwm_column)
        rows = [{"line": int(s.lines[st0]), "pwm_us": float(p), "rpm_mean": float(m), "rpm_std": float(sd),
                 "n_samples": int(n)}
                for st0, p, m, sd, n in zip(lv["start"], lv["pwm_us"], lv["rpm_mean"], lv["rpm_std"], lv["n"])]
        spread = 2.0 * lv["rpm_std"]
        basis = "mean steady RPM of the lowest PWM step that spun the motor"
        note = f"step test: {len(rows)} PWM steps, first {args.settle_fraction:.0%} of each dropped"
    else:
        lv = fits.bin_by_pwm(s.pwm_us, s.rpm, args.bin_width)
        if np.count_nonzero(lv["rpm_mean"] > 0) < 3:
            raise readers.CalibrationInputError(s.path, int(s.lines[-1]), "fewer than three PWM bins with the "
                                                "motor turning; widen --bin-width", s.pwm_column)
        rows = [{"pwm_us": float(p), "rpm_mean": float(m), "rpm_std": float(sd), "n_samples": int(n)}
                for p, m, sd, n in zip(lv["pwm_us"], lv["rpm_mean"], lv["rpm_std"], lv["n"])]
        spread = np.nan_to_num(2.0 * lv["rpm_std"])
        basis = "mean RPM of the lowest PWM bin in which the motor always turned"
        note = (f"continuous sweep: samples averaged in {args.bin_width:g} us PWM bins "
                "(up and down legs together, cancelling the rotor lag); "
                f"{lv['n_dropped']} bins with spin-up/down transients dropped")
    return _EscPoints(lv["pwm_us"], lv["rpm_mean"], lv["rpm_mean"], spread, rows, s.voltage_V, columns,
                      int(s.rpm.size), basis, tuple(s.warnings), (*s.notes, note))


def _run_esc(args) -> int:
    import numpy as np

    from calibration import fits, readers, report

    table = readers.read_table(args.file)
    fmt = args.format
    if fmt == "auto":
        fmt = "strobe" if (args.motor_cols or readers.looks_like_strobe(table)) else "tyto"
    pwm_min, pwm_max = _vehicle_pwm_range(args)
    pts = _strobe_points(args, table) if fmt == "strobe" else _stand_points(args, table)
    min_r2, min_pts = _quality_gates(args, fits.DEFAULT_MIN_POINTS_ESC)
    n_pts = int(np.unique(np.asarray(pts.pwm_us)[np.asarray(pts.rpm) > 0]).size)
    rpm_col = pts.columns.get("rpm") or (pts.columns.get("motors") or [None])[0]
    _check_points(str(args.file), n_pts, min_pts, rpm_col, "distinct PWM values with the motor turning")
    fit = fits.fit_esc(pts.pwm_us, pts.rpm, rpm_min_readings=pts.rpm_low, pwm_min_us=pwm_min, pwm_max_us=pwm_max)
    _check_quality(str(args.file), "PWM(RPM)", rpm_col, fit.r2, min_r2, "PWM = a RPM^2 + b RPM + c (eq. 5.13)")
    _check_finite(str(args.file), {"pwm_coefficients": fit.pwm_coefficients, "rpm_min": fit.rpm_min,
                                   "rpm_max": fit.rpm_max, "thr_mdl_fac": fit.thr_mdl_fac})
    volt, vwarn = report.voltage_summary(pts.voltage_V, args.voltage_tolerance, args.supply_voltage)
    warnings = [*pts.warnings, *fit.warnings, *vwarn]
    notes = list(pts.notes)
    fit_lo, fit_hi = float(fit.fit_rpm.min()), float(fit.fit_rpm.max())
    data = {
        "command": "esc", "source": str(args.file), "input_format": fmt,
        "equation": "PWM = a RPM^2 + b RPM + c (5.13)",
        "pwm_coefficients": list(fit.pwm_coefficients), "r2": fit.r2,
        "rpm_min": fit.rpm_min, "rpm_max": fit.rpm_max, "thr_mdl_fac": fit.thr_mdl_fac,
        "thr_mdl_fac_unclipped": fit.thr_mdl_fac_unclipped, "thr_mdl_fac_rms": fit.thr_mdl_fac_rms,
        "thr_mdl_fac_model": "T/T(pwm_max) = (1 - f) u + f u^2, u = (PWM - pwm_min_us)/(pwm_max_us - pwm_min_us)",
        "rpm_min_pwm_us": fit.rpm_min_pwm_us, "rpm_min_basis": pts.rpm_min_basis,
        "pwm_min_us": pwm_min, "pwm_max_us": pwm_max,
        "rms_residual_us": fit.rms_residual_us, "n_points": int(fit.fit_rpm.size), "n_samples": pts.n_samples,
        "fitted_rpm_range": [fit_lo, fit_hi],
        "fitted_pwm_range_us": [float(fit.fit_pwm_us.min()), float(fit.fit_pwm_us.max())],
        "columns": pts.columns, "operating_points": n_pts,
        "quality_gates": {"min_r2": min_r2, "min_operating_points": min_pts}, "rows": pts.rows, "voltage": volt,
        "notes": notes, "warnings": warnings,
    }
    snippet = _esc_snippet(fit, Path(args.file).name, volt, pwm_min, pwm_max)
    files = {"esc.json": report.json_text(data), "esc.toml": snippet,
             **({} if args.no_plots else _esc_plots(fit, pts, pwm_min, pwm_max))}

    def emit():
        cols = pts.columns
        src = f", RPM from '{cols['rpm']}' ({cols['rpm_source']})" if "rpm" in cols else ""
        print(f"{args.file}: {fmt} input, {fit.fit_rpm.size} operating points, {fit_lo:.0f}-{fit_hi:.0f} RPM{src}")
        print(f"PWM = {fit.pwm_coefficients[0]:.5g} RPM^2 + {fit.pwm_coefficients[1]:.6g} RPM + "
              f"{fit.pwm_coefficients[2]:.6g}  (R^2 {fit.r2:.5f}, rms {fit.rms_residual_us:.2f} us)")
        print(f"Omega_min = {fit.rpm_min:.0f} RPM at PWM {fit.rpm_min_pwm_us:.0f}; "
              f"Omega_max = {fit.rpm_max:.0f} RPM at PWM {pwm_max:.0f}; THR_MDL_FAC = {fit.thr_mdl_fac:.3f}")

    _finish(args, files, snippet, warnings, notes, emit)
    return 0


def _esc_snippet(fit, file_name: str, volt: dict, pwm_min: float, pwm_max: float) -> str:
    """esc.toml: the vehicle-file keys of eq. (5.13), Omega_min and Omega_max, with where they come from."""
    from calibration import report

    a, b, c = (_sig(v, 7) for v in fit.pwm_coefficients)
    vtxt = (f"{volt['mean_V']:.2f} V" if volt["mean_V"] is not None
            else (f"{volt['nominal_V']:.2f} V (nominal)" if volt["nominal_V"] is not None else "an unrecorded voltage"))
    header = (f"Vehicle-file keys from 'slungload calibrate esc {file_name}' (thesis sec. 5.4.2)\n"
              f"PWM = a RPM^2 + b RPM + c, eq. (5.13), R^2 {fit.r2:.5f}, measured at {vtxt};\n"
              f"fitted over {float(fit.fit_rpm.min()):.0f}-{float(fit.fit_rpm.max()):.0f} RPM. "
              f"PX4 THR_MDL_FAC = {fit.thr_mdl_fac:.3f}")
    return report.snippet_toml(
        {"motor": {"rpm_min": _sig(fit.rpm_min), "rpm_max": _sig(fit.rpm_max)},
         "esc": {"pwm_coefficients": [a, b, c], "pwm_min_us": float(pwm_min), "pwm_max_us": float(pwm_max)}},
        header, {("motor", "rpm_min"): f"Omega_min, read at PWM {fit.rpm_min_pwm_us:.0f}",
                 ("motor", "rpm_max"): f"Omega_max, eq. (5.13) inverted at PWM {pwm_max:.0f}",
                 ("esc", "pwm_coefficients"): "[a, b, c] of eq. (5.13)"})


def _esc_plots(fit, pts: _EscPoints, pwm_min: float, pwm_max: float) -> dict:
    """PWM against RPM with the eq. (5.13) fit, and the thrust curve with THR_MDL_FAC, drawn when written."""
    import numpy as np

    from calibration import report

    turning = np.asarray(pts.rpm) > 0
    tn = (np.where(turning, pts.rpm, 0.0) / fit.rpm_max) ** 2
    return {
        "esc_pwm.png": lambda p: report.plot_esc(
            p, fit.fit_rpm, fit.fit_pwm_us, fit.pwm_coefficients, r2=fit.r2,
            spread=None if pts.spread_rpm is None else np.asarray(pts.spread_rpm)[turning],
            title="PWM versus RPM (eq. 5.13)"),
        "esc_thrust_curve.png": lambda p: report.plot_thrust_curve(p, pts.pwm_us, tn, pwm_min, pwm_max,
                                                                   fit.thr_mdl_fac),
    }
