"""``slungload calibrate propeller|esc``: reports, vehicle-file update, and bad-input contract."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tomllib

import pytest

from companion.cli import main
from companion.config import data_path
from companion.params import VehicleParams
from tools.make_stand_data import make_strobe_csv, make_tyto_csv, true_rpm_from_pwm

FAST = dict(step_s=2.0, rate_hz=40.0)   # 41 steps x 80 samples


@pytest.fixture(scope="module")
def tyto(tmp_path_factory):
    p = tmp_path_factory.mktemp("stand") / "tyto.csv"
    make_tyto_csv(p, seed=11, **FAST)
    return p


def test_propeller_report_and_update(tyto, tmp_path, capsys):
    """End to end: propeller.json holds k_t, k_q (within 1 % of the generator's eq. (5.11)-(5.12)
    truth), R^2 and n_samples; plots and the TOML snippet are written; --update sets the keys,
    keeps every other key and all comments, and VehicleParams.from_toml still loads the file."""
    vehicle = tmp_path / "vehicle.toml"
    shutil.copy(data_path("pelican.toml"), vehicle)
    before = vehicle.read_text()
    out = tmp_path / "out"
    assert main(["calibrate", "propeller", str(tyto), "--out", str(out), "--update", str(vehicle)]) == 0
    rep = json.loads((out / "propeller.json").read_text())
    for key in ("k_t_N_per_rpm2", "k_q_Nm_per_rpm2", "r2_thrust", "r2_torque", "n_samples",
                "k_t_N_per_rad_s2", "moment_constant_m", "torque_sign", "k_t_se_N_per_rpm2"):
        assert key in rep
    assert abs(rep["k_t_N_per_rpm2"] / 1.993e-7 - 1) < 0.01
    assert abs(rep["k_q_Nm_per_rpm2"] / 3.3e-9 - 1) < 0.01
    assert rep["torque_sign"] == -1 and rep["n_samples"] == 41 * 80
    assert rep["warnings"] == []
    assert (out / "propeller_thrust.png").stat().st_size > 1000
    assert (out / "propeller_torque.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    snippet = tomllib.loads((out / "propeller.toml").read_text())
    assert snippet["propeller"]["k_t_N_per_rpm2"] == pytest.approx(rep["k_t_N_per_rpm2"], rel=1e-5)
    after = vehicle.read_text()
    comments_before = [ln[ln.index("#"):] for ln in before.splitlines() if "#" in ln]
    comments_after = [ln[ln.index("#"):] for ln in after.splitlines() if "#" in ln]
    assert comments_after == comments_before
    vp = VehicleParams.from_toml(vehicle)
    assert vp.k_t_N_per_rpm2 == pytest.approx(rep["k_t_N_per_rpm2"], rel=1e-5)
    ref = VehicleParams.from_toml()
    assert vp.replace(k_t_N_per_rpm2=ref.k_t_N_per_rpm2, k_q_Nm_per_rpm2=ref.k_q_Nm_per_rpm2) == ref
    assert "updated" in capsys.readouterr().out


def test_esc_strobe_report_and_update(tmp_path):
    """ESC from a strobe table (sec. 5.4.2): esc.json has [a, b, c], r2, rpm_min, rpm_max,
    thr_mdl_fac, the per-row spread; --update writes [motor] and [esc] and the file still loads."""
    src = tmp_path / "strobe.csv"
    _, truth = make_strobe_csv(src, seed=3)
    vehicle = tmp_path / "v.toml"
    shutil.copy(data_path("pelican.toml"), vehicle)
    out = tmp_path / "esc"
    assert main(["calibrate", "esc", str(src), "--out", str(out), "--update", str(vehicle), "--no-plots"]) == 0
    rep = json.loads((out / "esc.json").read_text())
    assert rep["input_format"] == "strobe" and len(rep["pwm_coefficients"]) == 3
    assert rep["r2"] > 0.99 and 0 <= rep["thr_mdl_fac"] <= 1
    assert rep["rpm_max"] == pytest.approx(true_rpm_from_pwm(2000.0, truth["pwm_coefficients"]), rel=0.01)
    assert len(rep["rows"]) == truth["pwm_us"].size
    assert all(300 < r["spread_rpm"] < 500 for r in rep["rows"])
    assert rep["voltage"]["mean_V"] == pytest.approx(12.2)
    assert sorted(p.name for p in out.iterdir()) == ["esc.json", "esc.toml"]
    vp = VehicleParams.from_toml(vehicle)
    assert vp.pwm_coefficients == pytest.approx(tuple(rep["pwm_coefficients"]), rel=1e-6)
    assert vp.rpm_min == pytest.approx(rep["rpm_min"], rel=1e-5) and vp.rpm_max == pytest.approx(rep["rpm_max"], rel=1e-5)


def test_esc_step_test_and_voltage_warning(tmp_path, capsys):
    """ESC from a Tyto step test; a supply that sags by 0.5 V (> 0.3 V) is recorded and warned about,
    since eq. (5.13) is only valid at one supply voltage (sec. 5.4.2)."""
    src = tmp_path / "sag.csv"
    make_tyto_csv(src, seed=5, voltage_drop_V=0.5, **FAST)
    out = tmp_path / "o"
    assert main(["calibrate", "esc", str(src), "--out", str(out), "--no-plots"]) == 0
    rep = json.loads((out / "esc.json").read_text())
    assert rep["input_format"] == "tyto"
    assert rep["voltage"]["variation_V"] > 0.45
    assert any("supply voltage varied" in w for w in rep["warnings"])
    assert "supply voltage varied" in capsys.readouterr().err
    assert rep["rpm_max"] == pytest.approx(true_rpm_from_pwm(2000.0, (-1.661e-6, 0.149847, 931.336)), rel=0.01)


def _rows(n, rpm="5000"):
    return "".join(f"{0.025 * i:.3f},1500,-0.05,0.4,{rpm},\n" for i in range(n))


HEADER = "\ufeffTime (s),ESC signal (µs),Torque (N·m),Thrust (kgf),Motor Optical Speed (RPM),\n"


@pytest.mark.parametrize("case,content,expect", [
    ("missing column", "\ufeffTime (s),ESC signal (µs),Torque (N·m),Motor Optical Speed (RPM),\n"
     + "".join(f"{i},1500,-0.05,5000,\n" for i in range(200)), r"bad\.csv:1: missing thrust column"),
    ("non-numeric cell", HEADER + _rows(150) + "3.750,1500,-0.05,0.4x,5000,\n" + _rows(50),
     r"bad\.csv:152:4: column 'Thrust \(kgf\)': non-numeric cell '0.4x'"),
    ("empty file", "", r"bad\.csv:1: empty file"),
    ("too few rows", HEADER + _rows(60),
     r"bad\.csv:61: column 'Torque \(N·m\)': only 60 data rows, fewer than the Savitzky-Golay frame of 101"),
    ("all-zero RPM", HEADER + _rows(200, rpm="0"),
     r"bad\.csv:2:5: column 'Motor Optical Speed \(RPM\)': every RPM reading is zero"),
])
def test_bad_input_one_line_error_exit_2_nothing_written(tmp_path, capsys, case, content, expect):
    """Bad input: exit status 2, a single stderr line naming file, line and column, and neither the
    --out directory nor the --update vehicle file is written (bad input: nothing half-written)."""
    bad = tmp_path / "bad.csv"
    bad.write_text(content, encoding="utf-8")
    vehicle = tmp_path / "v.toml"
    shutil.copy(data_path("pelican.toml"), vehicle)
    before = vehicle.read_bytes()
    out = tmp_path / "out"
    rc = main(["calibrate", "propeller", str(bad), "--out", str(out), "--update", str(vehicle)])
    err = capsys.readouterr().err
    assert rc == 2, case
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert re.search(expect, lines[0]), lines[0]
    assert not out.exists()
    assert vehicle.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "v.toml"]   # no temp files left


def test_esc_bad_input_exit_2(tmp_path, capsys):
    """The esc command follows the same contract (strobe row with a non-numeric reading)."""
    bad = tmp_path / "s.csv"
    bad.write_text("PWM (µs),Motor 1 (RPM),Motor 2 (RPM)\n1100,900,950\n1200,1500,fast\n1300,1800,1900\n")
    out = tmp_path / "out"
    rc = main(["calibrate", "esc", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "s.csv:3:3: column 'Motor 2 (RPM)': non-numeric cell 'fast'" in err[0]
    assert not out.exists()


def test_existing_out_dir_untouched_on_error(tyto, tmp_path):
    """A failing run leaves an existing report directory exactly as it was; a good run replaces files."""
    out = tmp_path / "out"
    assert main(["calibrate", "propeller", str(tyto), "--out", str(out), "--no-plots"]) == 0
    good = (out / "propeller.json").read_bytes()
    bad = tmp_path / "bad.csv"
    bad.write_text(HEADER + _rows(40))
    assert main(["calibrate", "propeller", str(bad), "--out", str(out)]) == 2
    assert (out / "propeller.json").read_bytes() == good
    assert sorted(p.name for p in out.iterdir()) == ["propeller.json", "propeller.toml"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temp dirs left


def test_plain_csv_through_cli(tmp_path, capsys):
    """Plain CSV with user-named columns and unit flags through the command. Its PWM steps are only
    20 samples long, so the thesis's 101-sample torque frame straddles five steps and biases k_q
    (the mean of RPM^2 over a frame exceeds the squared mean RPM): the command warns, and a
    shorter --frame-torque brings k_q within 1 %."""
    import numpy as np

    rpm = np.repeat(np.linspace(1000, 8000, 15), 20)
    rng = np.random.default_rng(0)
    p = tmp_path / "plain.csv"
    lines = ["w,F,Q"] + [f"{r + rng.normal(0, 20):.1f},{2e-7 * r * r * 1000 / 9.80665 + rng.normal(0, 2):.3f},"
                         f"{3e-9 * r * r * 1000 + rng.normal(0, 1):.4f}" for r in rpm]
    p.write_text("\n".join(lines) + "\n")
    args = ["calibrate", "propeller", str(p), "--rpm-col", "w", "--rpm-unit", "RPM", "--thrust-col", "F", "--thrust-unit", "gf",
            "--torque-col", "Q", "--torque-unit", "N.mm", "--no-plots"]
    assert main(args + ["--out", str(tmp_path / "o1")]) == 0
    rep1 = json.loads((tmp_path / "o1" / "propeller.json").read_text())
    assert rep1["filter_bias"]["k_q"] > 0.005
    assert "use a shorter --frame-torque" in capsys.readouterr().err
    assert abs(rep1["k_q_unfiltered_Nm_per_rpm2"] / 3e-9 - 1) < 0.01
    out = tmp_path / "o"
    assert main(args + ["--frame-torque", "21", "--out", str(out)]) == 0
    rep = json.loads((out / "propeller.json").read_text())
    assert rep["warnings"] == []
    assert abs(rep["k_t_N_per_rpm2"] / 2e-7 - 1) < 0.01 and abs(rep["k_q_Nm_per_rpm2"] / 3e-9 - 1) < 0.01
    assert rep["torque_sign"] == 1


def test_cli_import_is_light():
    """``calibration.cli`` imports no numpy/scipy/matplotlib at top level (fast ``slungload --help``)."""
    code = ("import sys, calibration.cli as c; "
            "assert c.HELP and callable(c.add_arguments) and callable(c.run); "
            "bad = [m for m in ('numpy', 'scipy', 'matplotlib') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_esc_continuous_sweep_within_one_percent(tmp_path):
    """A continuous up-and-down PWM sweep is binned by PWM (the legs' rotor lag cancels) and the
    eq. (5.13) fit reproduces the true RPM within 1 % over the fitted range."""
    import numpy as np

    from calibration.fits import rpm_from_pwm

    up = np.linspace(1000, 2000, 1200)
    src = tmp_path / "sweep.csv"
    make_tyto_csv(src, pwm_levels=np.concatenate([up, up[::-1]]), step_s=1 / 40, rate_hz=40, seed=2)
    out = tmp_path / "o"
    assert main(["calibrate", "esc", str(src), "--out", str(out), "--no-plots"]) == 0
    rep = json.loads((out / "esc.json").read_text())
    assert any("continuous sweep" in n for n in rep["notes"])
    grid = np.linspace(*rep["fitted_pwm_range_us"], 100)
    truth = true_rpm_from_pwm(grid, (-1.661e-6, 0.149847, 931.336))
    assert np.max(np.abs(rpm_from_pwm(grid, rep["pwm_coefficients"]) / truth - 1)) < 0.01


def test_generator_command_line(tmp_path):
    """``python -m tools.make_stand_data --out FILE`` writes a seeded Tyto file (same seed, same bytes)."""
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for p in (a, b):
        subprocess.run([sys.executable, "-m", "tools.make_stand_data", "--out", str(p), "--seed", "4",
                        "--thrust-unit", "gf"], check=True, capture_output=True)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes().startswith(b"\xef\xbb\xbfTime (s),ESC signal (\xc2\xb5s)")
    assert b"Thrust (gf)" in a.read_bytes()


def test_step_averaged_export(tmp_path, capsys):
    """An export with one averaged row per PWM step (21 rows): the thesis's frames do not fit (exit 2,
    frame named), frames of 1 sample (no smoothing) give k_t, k_q within 1 %, and the ESC command
    uses each row as an operating point."""
    import numpy as np

    src = tmp_path / "steps.csv"
    make_tyto_csv(src, pwm_levels=np.arange(1000.0, 2001.0, 50.0), step_s=1 / 40, rate_hz=40, motor_tau_s=0.0,
                  rpm_noise=10.0, thrust_noise_N=0.005, torque_noise_Nm=0.0003, seed=8)
    assert main(["calibrate", "propeller", str(src)]) == 2
    assert "frame of 101" in capsys.readouterr().err
    out = tmp_path / "o"
    assert main(["calibrate", "propeller", str(src), "--frame-rpm", "1", "--frame-thrust", "1",
                 "--frame-torque", "1", "--out", str(out), "--no-plots"]) == 0
    rep = json.loads((out / "propeller.json").read_text())
    assert rep["n_samples"] == 21
    assert abs(rep["k_t_N_per_rpm2"] / 1.993e-7 - 1) < 0.01 and abs(rep["k_q_Nm_per_rpm2"] / 3.3e-9 - 1) < 0.01
    assert main(["calibrate", "esc", str(src), "--out", str(out)]) == 0
    esc = json.loads((out / "esc.json").read_text())
    assert esc["n_points"] == 20          # 1000 us: motor not turning
    assert esc["rpm_max"] == pytest.approx(true_rpm_from_pwm(2000.0, (-1.661e-6, 0.149847, 931.336)), rel=0.01)
    assert (out / "esc_pwm.png").exists()


def test_update_target_missing_exit_2(tyto, tmp_path, capsys):
    """--update naming a missing vehicle file fails before anything is written."""
    out = tmp_path / "o"
    assert main(["calibrate", "propeller", str(tyto), "--out", str(out), "--update", str(tmp_path / "no.toml")]) == 2
    assert "vehicle file not found" in capsys.readouterr().err
    assert not out.exists()


def test_update_that_would_break_the_vehicle_file_is_refused(tyto, tmp_path, capsys):
    """The merged vehicle file is validated with VehicleParams before anything is written: a vehicle
    file that does not load (here: no [[cable]]) gives one error line, exit 2, no report, no change."""
    vehicle = tmp_path / "v.toml"
    text = data_path("pelican.toml").read_text()
    broken = text.replace("[[cable]]", "[cable_removed]")
    vehicle.write_text(broken)
    out = tmp_path / "o"
    assert main(["calibrate", "propeller", str(tyto), "--out", str(out), "--update", str(vehicle)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "cable" in err[0] and "v.toml" in err[0]
    assert not out.exists() and vehicle.read_text() == broken
