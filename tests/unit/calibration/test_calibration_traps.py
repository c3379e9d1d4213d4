"""Calibration that cannot poison a vehicle file: every trap exits 2 with one line
``FILE:LINE:COLUMN: message`` (or ``FILE: ...`` for whole-file problems), writes nothing, and
leaves the ``--update`` vehicle file byte-identical; exports in other encodings, separators
and quoting read the same numbers as the plain export (thesis sec. 5.4 data)."""
from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from calibration import fits
from calibration.cli import DATA_DIR
from calibration.readers import read_stand
from companion.cli import main
from companion.config import data_path
from tools.make_stand_data import (THESIS_K_T_N_PER_RPM2, THESIS_PWM_COEFFICIENTS, make_tyto_csv,
                                   true_rpm_from_pwm)

FAST = dict(step_s=2.0, rate_hz=40.0, seed=21)


@pytest.fixture(scope="module")
def export_text():
    text, _ = make_tyto_csv(None, **FAST)
    return text


def _run_trap(tmp_path, capsys, content: bytes | str, args=(), kind="propeller"):
    bad = tmp_path / "bad.csv"
    bad.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    vehicle = tmp_path / "v.toml"
    shutil.copy(data_path("pelican.toml"), vehicle)
    before = vehicle.read_bytes()
    out = tmp_path / "out"
    rc = main(["calibrate", kind, str(bad), "--out", str(out), "--update", str(vehicle), *args])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2
    assert len(err) == 1, err
    assert vehicle.read_bytes() == before
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "v.toml"]
    return err[0]


def _replace_header(text: str, old: str, new: str) -> str:
    head, rest = text.split("\n", 1)
    return head.replace(old, new) + "\n" + rest


def test_unitless_thrust_column_refused_unless_unit_given(tmp_path, capsys, export_text):
    """'Thrustx' (no unit) was taken as newtons (k_t 9.8x too small); now it is refused, and
    accepted with --thrust-unit kgf giving the true k_t."""
    text = _replace_header(export_text, "Thrust (kgf)", "Thrustx")
    msg = _run_trap(tmp_path, capsys, text)
    assert re.search(r"bad\.csv:1:10: column 'Thrustx': no unit in the header.*--thrust-unit", msg), msg
    p = tmp_path / "bad.csv"
    out = tmp_path / "ok"
    assert main(["calibrate", "propeller", str(p), "--thrust-unit", "kgf", "--out", str(out), "--no-plots"]) == 0
    rep = json.loads((out / "propeller.json").read_text())
    assert abs(rep["k_t_N_per_rpm2"] / THESIS_K_T_N_PER_RPM2 - 1) < 0.01


def test_identical_rows_refused_as_too_few_operating_points(tmp_path, capsys):
    """3000 identical rows (one operating point; R^2 was -0.53 and written) are refused."""
    head = "\ufeffTime (s),ESC signal (µs),Torque (N·m),Thrust (kgf),Motor Optical Speed (RPM),\n"
    rows = "".join(f"{i * 0.025:.3f},1500,-0.05,0.4,5000,\n" for i in range(3000))
    msg = _run_trap(tmp_path, capsys, head + rows)
    assert "bad.csv: column 'Motor Optical Speed (RPM)': only 1 distinct operating point" in msg, msg


def test_low_r2_refused_and_threshold_overridable(tmp_path, capsys):
    """Thrust that does not follow eq. (5.11) (pure noise over a real RPM sweep) is refused by
    --min-r2 (default 0.95); an explicit --min-r2 lets it through."""
    rng = np.random.default_rng(3)
    rpm = np.repeat(np.linspace(1000, 8000, 12), 30)
    head = "RPM,Thrust (N),Torque (N·m)\n"
    rows = "".join(f"{r:.0f},{rng.uniform(0, 10):.4f},{3e-9 * r * r:.6f}\n" for r in rpm)
    msg = _run_trap(tmp_path, capsys, head + rows)
    assert re.search(r"bad\.csv: column 'Thrust \(N\)': R\^2 of the thrust fit is -?\d+\.\d+, below --min-r2 0\.95",
                     msg), msg
    assert main(["calibrate", "propeller", str(tmp_path / "bad.csv"), "--min-r2", "-1000", "--no-plots"]) == 0


def test_inf_in_optical_rpm_is_an_error_not_a_silent_switch(tmp_path, capsys, export_text):
    """One 'inf' in the optical column used to switch the fit to the electrical speed silently."""
    lines = export_text.split("\n")
    cells = lines[500].split(",")
    cells[13] = "inf"
    lines[500] = ",".join(cells)
    msg = _run_trap(tmp_path, capsys, "\n".join(lines))
    assert "bad.csv:501:14: column 'Motor Optical Speed (RPM)': non-finite value 'inf'" in msg, msg


def test_rpm_source_is_reported(tmp_path, capsys, export_text):
    p = tmp_path / "e.csv"
    p.write_text(export_text)
    out = tmp_path / "o"
    assert main(["calibrate", "propeller", str(p), "--out", str(out), "--no-plots"]) == 0
    assert "RPM from 'Motor Optical Speed (RPM)' (optical)" in capsys.readouterr().out
    assert json.loads((out / "propeller.json").read_text())["rpm_source"] == "optical"


@pytest.mark.parametrize("dup", ["Thrust (kgf)", "Thrust (N)"])
def test_duplicated_column_refused(tmp_path, capsys, export_text, dup):
    """A second thrust column (same or other unit) makes the thrust column ambiguous."""
    text = _replace_header(export_text, "Voltage (V)", dup)
    msg = _run_trap(tmp_path, capsys, text)
    assert re.search(r"bad\.csv:1:11: column '.*': ambiguous thrust column: columns 10 'Thrust \(kgf\)', "
                     r"11 'Thrust \(.*\)' all match", msg), msg


@pytest.mark.parametrize("case", ["overlong line", "1e308", "nan"])
def test_absurd_cells_one_line_file_line_column(tmp_path, capsys, export_text, case):
    """A 10 MB line, a 1e308 thrust (ended in a TOML error) and a NaN give FILE:LINE:COLUMN: errors."""
    lines = export_text.split("\n")
    cells = lines[300].split(",")
    if case == "overlong line":
        cells[20] = "x" * 10_000_000
        expect = r"bad\.csv:301:21: column 'App message': line longer than 65536 characters"
    elif case == "1e308":
        cells[9] = "1e308"
        expect = r"bad\.csv:301:10: column 'Thrust \(kgf\)': value 1e\+308 kgf is not a plausible thrust"
    else:
        cells[8] = "NaN"
        expect = r"bad\.csv:301:9: column 'Torque \(N·m\)': non-finite value 'NaN'"
    lines[300] = ",".join(cells)
    msg = _run_trap(tmp_path, capsys, "\n".join(lines))
    assert re.search(expect, msg), msg


def _same_series(a, b):
    np.testing.assert_array_equal(a.rpm, b.rpm)
    np.testing.assert_allclose(a.thrust_N, b.thrust_N, rtol=1e-12)
    np.testing.assert_allclose(a.torque_Nm, b.torque_Nm, rtol=1e-12)
    np.testing.assert_array_equal(a.lines, b.lines)


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_utf16_with_and_without_bom(tmp_path, export_text, encoding):
    """Windows 'Unicode' exports: UTF-16 with a BOM ('utf-16') or without one (LE/BE)."""
    ref = tmp_path / "ref.csv"
    ref.write_text(export_text, encoding="utf-8")
    p = tmp_path / "u16.csv"
    p.write_bytes(export_text.encode(encoding))
    _same_series(read_stand(p), read_stand(ref))


def test_semicolon_separator_and_decimal_comma(tmp_path, export_text):
    """European exports: ';' between cells and ',' as the decimal mark."""
    ref = tmp_path / "ref.csv"
    ref.write_text(export_text)
    eu = "\n".join(";".join(c.replace(".", ",") for c in ln.split(",")) for ln in export_text.split("\n"))
    p = tmp_path / "eu.csv"
    p.write_text(eu)
    s = read_stand(p)
    _same_series(s, read_stand(ref))
    assert any("separator ';'" in n for n in s.notes)
    p.write_text("sep=;\n" + eu)             # Excel's separator line first: lines shift by one
    s2 = read_stand(p)
    np.testing.assert_array_equal(s2.thrust_N, s.thrust_N)
    assert s2.lines[0] == s.lines[0] + 1


def test_rfc4180_quoted_cells(tmp_path, export_text):
    """Quoted cells: numbers in quotes, an App message with commas, doubled quotes and a line
    break; line numbers stay those of the file."""
    lines = export_text.split("\n")
    out = [lines[0]]
    for k, ln in enumerate(lines[1:], start=1):
        if not ln:
            continue
        cells = ln.split(",")
        cells[9] = f'"{cells[9]}"'
        if k == 3:
            cells[20] = '"He said ""hold"", then\nstepped, twice"'
        out.append(",".join(cells))
    p = tmp_path / "q.csv"
    p.write_text("\n".join(out) + "\n")
    ref = tmp_path / "ref.csv"
    ref.write_text(export_text)
    s, r = read_stand(p), read_stand(ref)
    np.testing.assert_array_equal(s.thrust_N, r.thrust_N)
    assert s.lines[3] == r.lines[3] + 1        # the quoted line break is one more physical line


def test_thr_mdl_fac_matches_the_known_true_curve():
    """THR_MDL_FAC from eq. (5.13) data equals the least-squares f of the true normalised thrust
    (RPM/Omega_max)^2 against u: computed here independently from the true law, so using RPM
    instead of RPM^2 (thrust ~ RPM^2, eq. 5.11) fails by far more than the tolerance."""
    pwm = np.arange(1100.0, 2000.0 + 1e-9, 25.0)
    rpm = true_rpm_from_pwm(pwm, THESIS_PWM_COEFFICIENTS)
    fit = fits.fit_esc(pwm, rpm, pwm_min_us=1000.0, pwm_max_us=2000.0)
    rpm_max = float(true_rpm_from_pwm(np.array([2000.0]), THESIS_PWM_COEFFICIENTS)[0])
    u = (pwm - 1000.0) / 1000.0
    t = (rpm / rpm_max) ** 2                       # true normalised thrust, eq. (5.11)
    g = u * u - u
    f_true = float(np.dot(g, t - u) / np.dot(g, g))   # PX4 model (1-f) u + f u^2, least squares
    assert 0.9 < f_true < 1.0
    assert fit.thr_mdl_fac == pytest.approx(f_true, abs=2e-3)
    t_lin = rpm / rpm_max
    assert abs(float(np.dot(g, t_lin - u) / np.dot(g, g)) - f_true) > 0.5   # the mutation's value


def test_shipped_samples_run_as_in_the_readme(tmp_path, monkeypatch, capsys):
    """README: 'slungload calibrate propeller stand_export.csv --out cal/' and 'calibrate esc
    strobe.csv' run as written, on the shipped synthetic samples, and recover their true constants."""
    assert (DATA_DIR / "stand_export.csv").is_file() and (DATA_DIR / "strobe.csv").is_file()
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "propeller", "stand_export.csv", "--out", "cal/", "--no-plots"]) == 0
    rep = json.loads((tmp_path / "cal" / "propeller.json").read_text())
    assert abs(rep["k_t_N_per_rpm2"] / 1.993e-7 - 1) < 0.01 and abs(rep["k_q_Nm_per_rpm2"] / 3.3e-9 - 1) < 0.01
    vehicle = tmp_path / "my_vehicle.toml"
    shutil.copy(data_path("pelican.toml"), vehicle)
    assert main(["calibrate", "esc", "strobe.csv", "--out", "cal/", "--update", "my_vehicle.toml", "--no-plots"]) == 0
    esc = json.loads((tmp_path / "cal" / "esc.json").read_text())
    assert esc["rpm_max"] == pytest.approx(true_rpm_from_pwm(np.array([2000.0]), THESIS_PWM_COEFFICIENTS)[0],
                                           rel=0.005)
    assert "using the shipped sample" in capsys.readouterr().out
