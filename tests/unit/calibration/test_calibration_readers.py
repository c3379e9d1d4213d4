"""Readers of test-stand CSV files (thesis sec. 5.4): Tyto/RCbenchmark, plain CSV, strobe tables."""
from __future__ import annotations

import numpy as np
import pytest

from calibration import readers
from calibration.readers import CalibrationInputError, ColumnSpec, read_stand, read_strobe, read_table
from tools.make_stand_data import STANDARD_GRAVITY, make_strobe_csv, make_tyto_csv

SMALL = dict(step_s=1.0, rate_hz=20.0)  # 41 steps x 20 samples: enough for the readers


def test_tyto_export_quirks_are_parsed(tmp_path):
    """A real-looking export (BOM, µ/· in headers, trailing comma, App message with commas,
    negative torque) is read; kgf is converted with standard gravity to N (sec. 5.4.1 data)."""
    p = tmp_path / "tyto.csv"
    _, truth = make_tyto_csv(p, seed=1, **SMALL)
    raw = p.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf")
    assert "ESC signal (\u00b5s)" in raw.decode("utf-8-sig") and "Torque (N\u00b7m)" in raw.decode("utf-8-sig")
    first = raw.decode("utf-8-sig").splitlines()[0]
    assert first.endswith(",")
    t = read_table(p)
    assert t.header[0] == "Time (s)" and t.header[-1] == "App message"
    assert t.header_line == 1 and t.separator == ","
    s = read_stand(p, need=("thrust", "torque", "pwm"))
    assert s.lines[0] == 2
    assert s.rpm_column == "Motor Optical Speed (RPM)" and s.rpm_source == "optical"
    assert s.thrust_column == "Thrust (kgf)" and s.torque_column == "Torque (N\u00b7m)"
    assert s.units["thrust"] == "kgf" and s.units["pwm"] == "\u00b5s"
    # 6 significant digits written: conversion exact to that precision
    np.testing.assert_allclose(s.thrust_N, truth["thrust_N"], rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(s.torque_Nm, truth["torque_Nm"], rtol=1e-5, atol=1e-8)
    assert np.mean(s.torque_Nm) < 0            # reaction torque is negative in this export
    np.testing.assert_array_equal(s.pwm_us, truth["pwm_us"])
    assert s.voltage_V is not None and abs(np.mean(s.voltage_V) - 12.2) < 0.01
    assert s.warnings == []


@pytest.mark.parametrize("thrust_unit,torque_unit", [("N", "N·m"), ("gf", "N·mm"), ("kgf", "N·mm")])
def test_units_from_header(tmp_path, thrust_unit, torque_unit):
    """Thrust in N, gf or kgf and torque in N·m or N·mm all come out in SI (N, N m)."""
    p = tmp_path / "u.csv"
    _, truth = make_tyto_csv(p, thrust_unit=thrust_unit, torque_unit=torque_unit, seed=2, **SMALL)
    s = read_stand(p)
    np.testing.assert_allclose(s.thrust_N, truth["thrust_N"], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(s.torque_Nm, truth["torque_Nm"], rtol=1e-5, atol=1e-7)


def test_unit_spellings():
    """Micro sign U+00B5 and Greek mu U+03BC, middle dot U+00B7, '.', '*' all name the same unit."""
    for u in ("N·m", "N.m", "N*m", "Nm", "N m", "N⋅m"):
        assert readers.unit_factor("torque", u) == 1.0
    assert readers.unit_factor("torque", "N·mm") == pytest.approx(1e-3)
    assert readers.unit_factor("pwm", "\u00b5s") == readers.unit_factor("pwm", "\u03bcs") == 1.0
    assert readers.unit_factor("thrust", "kgf") == STANDARD_GRAVITY
    assert readers.unit_factor("thrust", "gf") == pytest.approx(STANDARD_GRAVITY / 1000)
    assert readers.unit_factor("rpm", "rad/s") == pytest.approx(60 / (2 * np.pi))
    with pytest.raises(ValueError, match="unknown thrust unit"):
        readers.unit_factor("thrust", "furlong")
    assert readers.split_header("Thrust (kgf)") == ("Thrust", "kgf")
    assert readers.split_header("App message") == ("App message", None)


def test_optical_preferred_electrical_fallback(tmp_path):
    """RPM: optical probe preferred; with no optical readings (all zero) the electrical speed is used."""
    p = tmp_path / "noopt.csv"
    make_tyto_csv(p, optical=False, seed=3, **SMALL)
    s = read_stand(p)
    assert s.rpm_column == "Motor Electrical Speed (RPM)"
    assert any("optical" in n for n in s.notes)
    with pytest.raises(CalibrationInputError, match="every RPM reading is zero"):
        read_stand(p, ColumnSpec(rpm_source="optical"))


def test_wrong_pole_count_warns(tmp_path):
    """A constant electrical/optical ratio != 1 means a wrong pole count: a warning names the ratio."""
    p = tmp_path / "poles.csv"
    make_tyto_csv(p, pole_ratio=14 / 12, seed=4, **SMALL)
    s = read_stand(p)
    assert s.rpm_column == "Motor Optical Speed (RPM)"
    assert len(s.warnings) == 1 and "pole count" in s.warnings[0] and "1.167" in s.warnings[0]
    p2 = tmp_path / "ok.csv"
    make_tyto_csv(p2, pole_ratio=1.0, seed=4, **SMALL)
    assert read_stand(p2).warnings == []
    e = read_stand(p, ColumnSpec(rpm_source="electrical"))
    assert e.rpm_column == "Motor Electrical Speed (RPM)"


def test_plain_csv_user_columns_and_units(tmp_path):
    """Plain CSV: columns named by the user, units from explicit flags or the header suffix."""
    p = tmp_path / "plain.csv"
    rpm = np.linspace(1000, 8000, 50)
    thrust_lbf = 2e-7 * rpm ** 2 / 4.4482216152605
    torque_ozin = 3e-9 * rpm ** 2 / 0.0070615518333333
    lines = ["speed,force [lbf],moment"] + [f"{r / 60:.6f},{t:.9g},{q:.9g}"
                                           for r, t, q in zip(rpm, thrust_lbf, torque_ozin)]
    p.write_text("\n".join(lines) + "\n")
    s = read_stand(p, ColumnSpec(rpm_col="speed", rpm_unit="Hz", thrust_col="force [lbf]",
                                 torque_col="moment", torque_unit="ozf·in"))
    np.testing.assert_allclose(s.rpm, rpm, rtol=1e-6)
    np.testing.assert_allclose(s.thrust_N, 2e-7 * rpm ** 2, rtol=1e-7)
    np.testing.assert_allclose(s.torque_Nm, 3e-9 * rpm ** 2, rtol=1e-7)
    with pytest.raises(CalibrationInputError, match=r"plain.csv:1: column 'nope'"):
        read_stand(p, ColumnSpec(rpm_col="nope"))


def test_strobe_table_mean_and_spread(tmp_path):
    """Strobe table (sec. 5.4.2): one row per PWM; per-row mean over motors and max-min spread."""
    p = tmp_path / "strobe.csv"
    _, truth = make_strobe_csv(p, seed=5)
    t = read_table(p)
    assert readers.looks_like_strobe(t)
    st = read_strobe(p)
    assert st.motor_columns == ["Motor 1 (RPM)", "Motor 2 (RPM)", "Motor 3 (RPM)", "Motor 4 (RPM)"]
    np.testing.assert_allclose(st.rpm_mean, np.round(truth["readings"]).mean(axis=1), atol=1e-9)
    np.testing.assert_allclose(st.rpm_spread, np.ptp(np.round(truth["readings"]), axis=1), atol=1e-9)
    assert 300 < np.median(st.rpm_spread) < 500       # thesis: "on the order of 400 RPM"
    # a missing reading is allowed and left out of the row's mean
    text = p.read_text().splitlines()
    cells = text[3].split(",")
    cells[2] = ""
    text[3] = ",".join(cells)
    p.write_text("\n".join(text) + "\n")
    st2 = read_strobe(p)
    row = np.round(truth["readings"][2])
    assert st2.rpm_mean[2] == pytest.approx(np.mean(np.delete(row, 1)))


def test_table_errors_name_line_and_column(tmp_path):
    """Empty file, header only, non-numeric and empty cells: one-line errors with file:line and column."""
    p = tmp_path / "e.csv"
    p.write_text("")
    with pytest.raises(CalibrationInputError, match=r"e.csv:1: empty file"):
        read_table(p)
    p.write_text("\ufeffRPM,Thrust (N),Torque (N·m),\n")
    with pytest.raises(CalibrationInputError, match=r"e.csv:2: no data rows"):
        read_table(p)
    p.write_text("RPM,Thrust (N),Torque (N·m),\n1000,0.2,0.003,\n2000,abc,0.01,\n")
    with pytest.raises(CalibrationInputError, match=r"e.csv:3:2: column 'Thrust \(N\)': non-numeric cell 'abc'"):
        read_stand(p)
    p.write_text("RPM,Thrust (N),Torque (N·m),\n1000,0.2,0.003,\n2000,0.8,,\n")
    with pytest.raises(CalibrationInputError, match=r"e.csv:3:3: column 'Torque \(N·m\)': empty cell"):
        read_stand(p)


def test_cp1252_export_is_read(tmp_path):
    """Older Windows exports are cp1252: µ is byte 0xB5 and · is 0xB7; they read the same."""
    p = tmp_path / "w.csv"
    p.write_bytes("ESC signal (µs),Thrust (gf),Torque (N·m),RPM\n1500,500,-0.05,5000\n1600,700,-0.07,5800\n"
                  .encode("cp1252"))
    s = read_stand(p, need=("thrust", "torque", "pwm"))
    assert s.pwm_column == "ESC signal (µs)"
    assert s.thrust_N[0] == pytest.approx(0.5 * STANDARD_GRAVITY)


def test_message_only_rows_are_skipped(tmp_path):
    """Rows carrying only a time stamp and an App message (no readings) are skipped with a note,
    and line numbers of the remaining rows still point into the file."""
    p = tmp_path / "m.csv"
    p.write_text("\ufeffTime (s),RPM,Thrust (N),Torque (N·m),App message,\n"
                 "0.0,1000,0.2,-0.003,,\n0.1,,,,\"Step 2, hold 4 s\",\n0.2,2000,0.8,oops,,\n")
    with pytest.raises(CalibrationInputError, match=r"m.csv:4:4: column 'Torque"):
        read_stand(p)
    p.write_text("\ufeffTime (s),RPM,Thrust (N),Torque (N·m),App message,\n"
                 "0.0,1000,0.2,-0.003,,\n0.1,,,,\"Step 2, hold 4 s\",\n0.2,2000,0.8,-0.013,,\n")
    s = read_stand(p)
    assert s.rpm.tolist() == [1000.0, 2000.0] and s.lines.tolist() == [2, 4]
    assert any("app message" in n for n in s.notes)
