"""Reports of ``slungload calibrate``: JSON, vehicle-file TOML snippets, plots, ``--update``.

Everything is assembled and validated in memory (or in a temporary directory
beside the target) before anything reaches ``--out`` or the vehicle file, so a
bad input never leaves a half-written report: a new output directory appears
by one rename, files in an existing one are each replaced atomically.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import tomllib
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

#: vehicle-file keys written by each command: table -> keys
PROPELLER_KEYS = {"propeller": ("k_t_N_per_rpm2", "k_q_Nm_per_rpm2")}
ESC_KEYS = {"motor": ("rpm_min", "rpm_max"), "esc": ("pwm_coefficients", "pwm_min_us", "pwm_max_us")}


def _clean(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def json_text(data: Mapping) -> str:
    """JSON text of a report (NaN/inf -> null, numpy scalars/arrays -> Python)."""
    return json.dumps(_clean(dict(data)), indent=2) + "\n"


def voltage_summary(voltage_V: np.ndarray | None, tolerance_V: float = 0.3,
                    nominal_V: float | None = None) -> tuple[dict, list[str]]:
    """Supply-voltage record and the warning of sec. 5.4.2 (eq. (5.13) holds at one voltage).

    Returns
    -------
    (record, warnings)
        ``record`` has ``mean_V, min_V, max_V, variation_V, nominal_V``; a warning
        when the readings vary by more than ``tolerance_V``.
    """
    rec = {"nominal_V": nominal_V, "mean_V": None, "min_V": None, "max_V": None, "variation_V": None,
           "tolerance_V": tolerance_V}
    warns = []
    if voltage_V is not None:
        v = np.asarray(voltage_V, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            rec.update(mean_V=float(v.mean()), min_V=float(v.min()), max_V=float(v.max()),
                       variation_V=float(v.max() - v.min()))
            if rec["variation_V"] > tolerance_V:
                warns.append(f"supply voltage varied by {rec['variation_V']:.2f} V ({rec['min_V']:.2f} to "
                             f"{rec['max_V']:.2f} V), more than {tolerance_V:g} V: the PWM-RPM law depends on "
                             "the voltage (thesis sec. 5.4.2); use a regulated supply")
    if rec["mean_V"] is None and nominal_V is None:
        warns.append("no supply voltage recorded: eq. (5.13) is only valid at the voltage it was measured at")
    return rec, warns


# ---------------------------------------------------------------------------
# TOML snippet and vehicle-file update
# ---------------------------------------------------------------------------
def snippet_toml(values: Mapping[str, Mapping[str, object]], header: str,
                 comments: Mapping[tuple[str, str], str] | None = None) -> str:
    """Vehicle-file TOML snippet ``[table] key = value`` with a header comment."""
    import tomlkit

    doc = tomlkit.document()
    for line in header.splitlines():
        doc.add(tomlkit.comment(line))
    for table, keys in values.items():
        t = tomlkit.table()
        for k, v in keys.items():
            item = tomlkit.item(_clean(v))
            c = (comments or {}).get((table, k))
            if c:
                item.comment(c)
            t.add(k, item)
        doc.add(table, t)
    return tomlkit.dumps(doc)


def merged_vehicle_text(vehicle_path: str | Path, snippet: str) -> str:
    """The vehicle file with the snippet's keys set, everything else (and comments) kept.

    The result is checked with :meth:`VehicleParams.from_dict` before it is returned.

    Raises
    ------
    ValueError
        Vehicle file missing, invalid TOML, or invalid after the merge.
    """
    import tomlkit

    from companion.params import VehicleParams

    path = Path(vehicle_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path}: vehicle file not found") from None
    try:
        doc = tomlkit.parse(text)
    except Exception as exc:  # tomlkit raises its own ParseError subclasses
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    new = tomllib.loads(snippet)
    for table, keys in new.items():
        if table not in doc:
            doc.add(table, tomlkit.table())
        for k, v in keys.items():
            doc[table][k] = v
    out = tomlkit.dumps(doc)
    VehicleParams.from_dict(tomllib.loads(out), source=f"{path} (after update)")
    return out


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        try:
            os.chmod(tmp, os.stat(path).st_mode & 0o777)
        except FileNotFoundError:
            from companion.flightlog import new_file_mode
            os.chmod(tmp, new_file_mode())          # mkstemp gives 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_output_dir(out_dir: str | Path, files: Mapping[str, str | Callable[[Path], None]]) -> list[Path]:
    """Write report files into ``out_dir`` all-or-nothing.

    Parameters
    ----------
    files : mapping
        File name -> text, or a callable writing the file at the path it is given
        (used for plots).

    Files are first written into a temporary directory beside ``out_dir``; a new
    ``out_dir`` is then created by renaming that directory, an existing one gets
    each file by an atomic rename. On any error the temporary directory is removed.
    """
    out = Path(out_dir)
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a directory")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)       # mkdtemp makes it 0700; the report dir is an ordinary one
    try:
        for name, content in files.items():
            target = tmp / name
            if callable(content):
                content(target)
            else:
                target.write_text(content, encoding="utf-8")
        if not out.exists():
            os.rename(tmp, out)
        else:
            for name in files:
                os.replace(tmp / name, out / name)
            tmp.rmdir()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / name for name in files]


# ---------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------
def _figure():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    return plt, fig, ax, axr


def _label_and_save(plt, fig, ax, axr, path: Path, *, title: str, ylabel: str, xlabel: str,
                    residual_ylabel: str, **legend) -> None:
    """Label the data panel ``ax`` and the residual panel ``axr`` (zero line, grid), write the PNG, close it."""
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(**legend)
    ax.grid(True, alpha=0.3)
    axr.axhline(0.0, color="r", lw=1)
    axr.set_xlabel(xlabel)
    axr.set_ylabel(residual_ylabel)
    axr.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_line_fit(path: Path, x, y, slope: float, *, title: str, xlabel: str, ylabel: str,
                  r2: float) -> None:
    """Smoothed data against RPM^2 with the zero-intercept line and its residuals (Figs. 5.5/5.6)."""
    plt, fig, ax, axr = _figure()
    x = np.asarray(x)
    y = np.asarray(y)
    step = max(1, x.size // 4000)
    ax.plot(x[::step], y[::step], ".", ms=2, alpha=0.5, label="filtered data")
    xx = np.array([0.0, float(x.max())])
    ax.plot(xx, slope * xx, "r-", lw=1.5, label=f"fit: slope {slope:.4g}, $R^2$ = {r2:.4f}")
    axr.plot(x[::step], (y - slope * x)[::step], ".", ms=2, alpha=0.5)
    unit = ylabel[ylabel.rfind("[") + 1:ylabel.rfind("]")] if ylabel.endswith("]") and "[" in ylabel else "-"
    _label_and_save(plt, fig, ax, axr, path, title=title, ylabel=ylabel, xlabel=xlabel,
                    residual_ylabel=f"residual [{unit}]", loc="upper left")


def plot_esc(path: Path, rpm, pwm, coeffs, *, r2: float, spread=None, title: str) -> None:
    """PWM against RPM with the eq. (5.13) quadratic and its residuals (Fig. 5.8)."""
    from calibration.fits import pwm_from_rpm

    plt, fig, ax, axr = _figure()
    rpm = np.asarray(rpm)
    pwm = np.asarray(pwm)
    if spread is not None:
        ax.errorbar(rpm, pwm, xerr=np.asarray(spread) / 2.0, fmt="o", ms=4, capsize=2,
                    label="mean (bars: spread across motors / samples)")
    else:
        ax.plot(rpm, pwm, "o", ms=4, label="measured")
    rr = np.linspace(float(rpm.min()), float(rpm.max()), 200)
    a, b, c = coeffs
    ax.plot(rr, pwm_from_rpm(rr, coeffs), "r-",
            label=f"PWM = {a:.4g} RPM$^2$ + {b:.5g} RPM + {c:.5g}, $R^2$ = {r2:.4f}")
    axr.plot(rpm, pwm - pwm_from_rpm(rpm, coeffs), "o", ms=4)
    _label_and_save(plt, fig, ax, axr, path, title=title, ylabel="PWM [µs]", xlabel="RPM",
                    residual_ylabel="residual [µs]", loc="upper left", fontsize=8)


def plot_thrust_curve(path: Path, pwm, thrust_norm, pwm_min: float, pwm_max: float, fac: float) -> None:
    """Normalised static thrust against normalised command with PX4's THR_MDL_FAC model."""
    plt, fig, ax, axr = _figure()
    u = (np.asarray(pwm) - pwm_min) / (pwm_max - pwm_min)
    y = np.asarray(thrust_norm)
    keep = (u >= 0) & (u <= 1)
    ax.plot(u[keep], y[keep], "o", ms=4, label="(RPM / $\\Omega_{max}$)$^2$")
    uu = np.linspace(0, 1, 101)
    ax.plot(uu, (1 - fac) * uu + fac * uu ** 2, "r-", label=f"PX4: (1 - f) u + f u$^2$, f = {fac:.3f}")
    ax.plot(uu, uu, "k:", lw=0.8, label="linear (f = 0)")
    axr.plot(u[keep], y[keep] - ((1 - fac) * u[keep] + fac * u[keep] ** 2), "o", ms=4)
    _label_and_save(plt, fig, ax, axr, path,
                    title=f"THR_MDL_FAC fit, u = (PWM - {pwm_min:g}) / ({pwm_max:g} - {pwm_min:g})",
                    ylabel="normalised thrust [-]", xlabel="normalised command u [-]", residual_ylabel="residual [-]",
                    loc="upper left")
