"""Propeller and ESC fits of thesis sec. 5.4 (eqs. (5.11)-(5.13)) and their acceptance figures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from calibration import fits
from calibration.readers import read_stand, read_strobe
from companion.params import VehicleParams
from tools.make_stand_data import (THESIS_K_Q_NM_PER_RPM2, THESIS_K_T_N_PER_RPM2, THESIS_PWM_COEFFICIENTS,
                                   make_strobe_csv, make_tyto_csv, true_rpm_from_pwm)


def test_zero_intercept_fit_is_exact_on_clean_data():
    """Least squares through the origin recovers k of y = k x exactly, R^2 = 1 (eq. (5.11) form)."""
    x = np.linspace(0, 6e7, 200)
    f = fits.fit_through_origin(x, 1.993e-7 * x)
    assert f.slope == pytest.approx(1.993e-7, rel=1e-12)
    assert f.r2 == pytest.approx(1.0, abs=1e-12)
    assert f.slope_se == pytest.approx(0.0, abs=1e-18)
    with pytest.raises(ValueError):
        fits.fit_through_origin(np.zeros(5), np.ones(5))


def test_savgol_order1_preserves_lines_and_checks_frame():
    """An order-1 Savitzky-Golay filter (sec. 5.4.1) leaves a straight line unchanged, also at the
    edges (mode 'interp', as MATLAB's sgolayfilt), however many passes."""
    x = 3.0 + 0.25 * np.arange(300)
    np.testing.assert_allclose(fits.savgol(x, 101, passes=2), x, atol=1e-9)
    noisy = x + np.random.default_rng(0).normal(0, 1, x.size)
    assert np.std(fits.savgol(noisy, 21) - x) < 0.5 * np.std(noisy - x)
    with pytest.raises(ValueError, match="fewer than the Savitzky-Golay frame of 101"):
        fits.savgol(x[:100], 101)
    with pytest.raises(ValueError, match="odd"):
        fits.savgol(x, 20)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_acceptance_propeller_within_one_percent(tmp_path, seed):
    """Acceptance (thesis sec. 5.4 calibration): on noisy Tyto-format files, k_t and k_q are recovered within 1 %
    (eqs. (5.11)-(5.12) with the thesis's filter settings); R^2 is reported."""
    k_t, k_q = 2.4e-7, 4.1e-9
    p = tmp_path / "t.csv"
    make_tyto_csv(p, k_t=k_t, k_q=k_q, seed=seed, thrust_unit=("kgf", "N", "gf")[seed])
    s = read_stand(p)
    f = fits.fit_propeller(s.rpm, s.thrust_N, s.torque_Nm)
    assert abs(f.k_t_N_per_rpm2 / k_t - 1) < 0.01
    assert abs(f.k_q_Nm_per_rpm2 / k_q - 1) < 0.01
    assert f.torque_sign == -1
    assert 0.99 < f.thrust.r2 <= 1 and 0.99 < f.torque.r2 <= 1
    # the formal standard error is far below the 1 % tolerance
    assert f.thrust.slope_se < 1e-3 * k_t


def test_gazebo_constants():
    """k_t in N/(rad/s)^2 = k_t[N/RPM^2] (60/2pi)^2, and k_q/k_t is a length in metres."""
    rpm = np.linspace(0, 8000, 400)
    no_smoothing = fits.SmoothingFrames(rpm=1, thrust=1, torque=1)
    f = fits.fit_propeller(rpm, THESIS_K_T_N_PER_RPM2 * rpm ** 2, -THESIS_K_Q_NM_PER_RPM2 * rpm ** 2, no_smoothing)
    assert f.k_t_N_per_rpm2 == pytest.approx(1.993e-7, rel=1e-12)
    assert f.k_t_N_per_rad_s2 == pytest.approx(f.k_t_N_per_rpm2 * (60 / (2 * math.pi)) ** 2, rel=1e-12)
    assert f.moment_constant_m == pytest.approx(f.k_q_Nm_per_rpm2 / f.k_t_N_per_rpm2, rel=1e-12)
    assert f.moment_constant_m == pytest.approx(3.3e-9 / 1.993e-7, rel=1e-12)
    omega = 5000 * 2 * math.pi / 60
    assert f.k_t_N_per_rad_s2 * omega ** 2 == pytest.approx(f.k_t_N_per_rpm2 * 5000 ** 2, rel=1e-12)


def test_thesis_constants_go_through_the_chain():
    """Thesis sec. 5.4.2 with k_t = 1.993e-7 and eq. (5.13) (sign of a corrected to -1.661e-6):
    PWM 2000 maps to 7807.4 RPM, "about 7800" (Omega_max of Table 3.1; PWM(7800) = 1999.1 us), and the per-motor hover thrust of Table
    3.1's vehicle, (1.35 + 0.4) kg * 9.81 / 4 = 4.292 N, maps to 4640.6 RPM and PWM 1590.9 us.

    The thesis prints a = +1.661e-6; with that sign PWM 2000 would give only 6643 RPM and
    7800 RPM would need 2201 us, contradicting its own Omega_max: an evident sign typo."""
    coeffs = THESIS_PWM_COEFFICIENTS
    assert coeffs[0] == -1.661e-6
    assert fits.rpm_from_pwm(2000.0, coeffs) == pytest.approx(7807.4, abs=0.05)
    assert fits.pwm_from_rpm(7800.0, coeffs) == pytest.approx(1999.1, abs=0.05)
    printed = (+1.661e-6, coeffs[1], coeffs[2])
    assert fits.rpm_from_pwm(2000.0, printed) == pytest.approx(6643.0, abs=1.0)
    assert fits.pwm_from_rpm(7800.0, printed) == pytest.approx(2201.0, abs=1.0)
    vp = VehicleParams.from_toml()
    assert vp.pwm_coefficients == coeffs and vp.k_t_N_per_rpm2 == THESIS_K_T_N_PER_RPM2
    hover = (vp.quad_mass_kg + vp.payload_mass_kg) * 9.81 / 4
    assert hover == pytest.approx(4.292, abs=5e-4)
    rpm = math.sqrt(hover / vp.k_t_N_per_rpm2)
    assert rpm == pytest.approx(4640.6, abs=0.1)
    assert fits.pwm_from_thrust(hover, vp.k_t_N_per_rpm2, coeffs) == pytest.approx(1590.9, abs=0.05)
    # Omega_min of Table 3.1 lies inside the command range
    assert vp.pwm_min_us < fits.pwm_from_rpm(vp.rpm_min, coeffs) < 1107.0 + 1e-9


def test_pwm_rpm_inverse_round_trip():
    """rpm_from_pwm inverts eq. (5.13) on its rising branch to 1e-9 RPM."""
    rpm = np.linspace(0, 9000, 91)
    for coeffs in (THESIS_PWM_COEFFICIENTS, (1.661e-6, 0.149847, 931.336), (0.0, 0.12, 1000.0)):
        np.testing.assert_allclose(fits.rpm_from_pwm(fits.pwm_from_rpm(rpm, coeffs), coeffs), rpm, atol=1e-9)
    assert math.isnan(fits.rpm_from_pwm(5000.0, (-1e-5, 0.15, 931.0)))   # beyond the vertex


def test_thr_mdl_fac_recovers_px4_model():
    """PX4: normalised thrust = (1 - f) u + f u^2; the linear least squares recovers f exactly;
    an RPM-controlling ESC (RPM proportional to u, thrust ~ RPM^2) gives f = 1."""
    pwm = np.linspace(1000, 2000, 41)
    u = (pwm - 1000) / 1000
    for f_true in (0.0, 0.3, 0.75, 1.0):
        f, f_raw, rms = fits.thr_mdl_fac(pwm, (1 - f_true) * u + f_true * u * u, 1000, 2000)
        assert f == pytest.approx(f_true, abs=1e-12) and rms < 1e-12
    f, f_raw, _ = fits.thr_mdl_fac(pwm, u ** 2.3, 1000, 2000)
    assert f == 1.0 and f_raw > 1.0                      # clipped to PX4's range


def test_acceptance_esc_step_test_within_one_percent(tmp_path):
    """Acceptance: from a noisy Tyto step test the fitted eq. (5.13) reproduces the true RPM
    within 1 % over the fitted range; Omega_max follows from PWM 2000; R^2 reported."""
    p = tmp_path / "t.csv"
    make_tyto_csv(p, seed=7)
    s = read_stand(p, need=("pwm",))
    assert fits.is_stepped(s.pwm_us)
    lv = fits.steady_levels(s.pwm_us, s.rpm)
    e = fits.fit_esc(lv["pwm_us"], lv["rpm_mean"])
    grid = np.linspace(e.fit_pwm_us.min(), e.fit_pwm_us.max(), 200)
    rpm_true = true_rpm_from_pwm(grid, THESIS_PWM_COEFFICIENTS)
    assert np.max(np.abs(fits.rpm_from_pwm(grid, e.pwm_coefficients) / rpm_true - 1)) < 0.01
    assert e.rpm_max == pytest.approx(true_rpm_from_pwm(2000.0, THESIS_PWM_COEFFICIENTS), rel=0.01)
    assert e.r2 > 0.999
    assert e.rpm_min_pwm_us == 1050.0                    # generator's motor starts at 1050 us
    assert e.rpm_min == pytest.approx(true_rpm_from_pwm(1050.0, THESIS_PWM_COEFFICIENTS), rel=0.02)
    assert 0.0 <= e.thr_mdl_fac <= 1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_acceptance_esc_strobe_within_one_percent(tmp_path, seed):
    """Strobe table (sec. 5.4.2): motors 400 RPM apart are averaged per row; the quadratic fitted to
    the means reproduces the true mean RPM within 1 %; Omega_min is the slowest motor's reading at the
    lowest PWM (the thesis's 840 RPM at 1107 us was such a reading)."""
    p = tmp_path / "s.csv"
    _, truth = make_strobe_csv(p, seed=seed)
    st = read_strobe(p)
    e = fits.fit_esc(st.pwm_us, st.rpm_mean, rpm_min_readings=np.nanmin(st.rpm, axis=1))
    rpm_fit = fits.rpm_from_pwm(truth["pwm_us"], e.pwm_coefficients)
    assert np.max(np.abs(rpm_fit / truth["rpm_mean_true"] - 1)) < 0.01
    assert e.rpm_min == np.nanmin(st.rpm[0])
    assert e.r2 > 0.99


def test_steady_levels_drop_spin_up():
    """Step reduction averages only the settled part of each PWM step."""
    pwm = np.repeat([1200.0, 1500.0], 10)
    rpm = np.concatenate([np.r_[np.zeros(5), np.full(5, 2000.0)], np.r_[np.full(5, 2500.0), np.full(5, 4000.0)]])
    lv = fits.steady_levels(pwm, rpm, settle_fraction=0.5)
    np.testing.assert_array_equal(lv["rpm_mean"], [2000.0, 4000.0])
    np.testing.assert_array_equal(lv["n"], [5, 5])


# ---- added for the mutation report (docs/testing.md): each pins a survivor of tools/mutation.py
def test_fit_through_origin_statistics_against_their_definitions():
    """k = x.y / x.x; r^2 = 1 - SS_res / SS_tot (about the mean of y); rms = sqrt(SS_res / n);
    se = sqrt(SS_res / (n - 1) / x.x)."""
    rng = np.random.default_rng(11)
    x = np.linspace(1.0, 10.0, 40)
    y = 2.5 * x + rng.normal(0.0, 0.7, x.size) + 3.0
    fit = fits.fit_through_origin(x, y)
    k = x @ y / (x @ x)
    res = y - k * x
    assert fit.slope == pytest.approx(k, rel=1e-14)
    assert fit.r2 == pytest.approx(1.0 - res @ res / np.sum((y - y.mean()) ** 2), rel=1e-12)
    assert fit.rms_residual == pytest.approx(math.sqrt(np.mean(res ** 2)), rel=1e-12)
    assert fit.slope_se == pytest.approx(math.sqrt(res @ res / (x.size - 1) / (x @ x)), rel=1e-12)
    assert fit.n == x.size


@pytest.mark.parametrize("sign", [1, -1])
def test_propeller_torque_sign_follows_the_data(sign):
    """The reaction-torque sign is that of the fitted slope, for a realistic (tiny) k_q."""
    rpm = np.linspace(2000.0, 7000.0, 400)
    fit = fits.fit_propeller(rpm, THESIS_K_T_N_PER_RPM2 * rpm ** 2, sign * THESIS_K_Q_NM_PER_RPM2 * rpm ** 2)
    assert fit.torque_sign == sign
    assert fit.k_q_Nm_per_rpm2 == pytest.approx(THESIS_K_Q_NM_PER_RPM2, rel=1e-2)   # smoothing ends: 0.3 %


def test_steady_levels_keeps_minimal_steps_from_the_first_sample():
    """Steps of 6 samples keep their last 3 (settle 0.5, default min_samples 3); the first step starts at
    index 0; a one-sample level (min_samples=1) has scatter 0."""
    pwm = np.repeat([1100.0, 1200.0, 1300.0], 6)
    rpm = np.concatenate([[0, 0, 0, 10, 20, 30], [0, 0, 0, 40, 50, 60], [0, 0, 0, 70, 80, 90]]).astype(float)
    lv = fits.steady_levels(pwm, rpm)
    assert lv["pwm_us"].tolist() == [1100.0, 1200.0, 1300.0] and lv["start"].tolist() == [0, 6, 12]
    assert lv["rpm_mean"].tolist() == [20.0, 50.0, 80.0] and lv["n"].tolist() == [3, 3, 3]
    assert lv["rpm_std"] == pytest.approx([10.0, 10.0, 10.0])
    one = fits.steady_levels(np.array([1100.0, 1100.0, 1200.0, 1200.0]), np.array([0.0, 5.0, 0.0, 7.0]),
                             min_samples=1)
    assert one["rpm_mean"].tolist() == [5.0, 7.0] and one["rpm_std"].tolist() == [0.0, 0.0]


def test_bin_by_pwm_bins_and_drops_transients():
    """Mean RPM per 10 us bin; a bin whose scatter exceeds 2x the median scatter is dropped, one at 1.5x
    is kept; a zero width is refused."""
    pwm = np.repeat([1105.0, 1115.0, 1125.0, 1135.0, 1145.0], 2)
    rpm = np.array([990, 1010, 1990, 2010, 2985, 3015, 3950, 4050, 4990, 5010], dtype=float)
    b = fits.bin_by_pwm(pwm, rpm)
    # scatters (std): 14.1, 14.1, 21.2 (1.5x median), 70.7 (5x: dropped), 14.1
    assert b["pwm_us"].tolist() == [1105.0, 1115.0, 1125.0, 1145.0]
    assert b["rpm_mean"].tolist() == [1000.0, 2000.0, 3000.0, 5000.0] and b["n_dropped"] == 1
    with pytest.raises(ValueError, match="width_us"):
        fits.bin_by_pwm(pwm, rpm, width_us=0.0)


def test_is_stepped_at_exactly_min_run_samples_per_level():
    assert fits.is_stepped(np.repeat([1100.0, 1200.0], 5))          # 10 samples / 2 levels = 5
    assert not fits.is_stepped(np.repeat([1100.0, 1200.0, 1300.0], 4))


def test_fit_esc_thr_mdl_fac_is_the_one_implied_by_the_true_thrust_curve():
    """Static thrust goes with RPM^2 (eq. (3.48)): for a stand whose RPM(PWM) is the known thesis curve
    (eq. (5.13) inverted), the fitted THR_MDL_FAC equals the least-squares fit of PX4's
    T = (1 - f) u + f u^2 to T = (RPM / RPM(PWM_MAX))^2 computed here from the true curve, with a zero-thrust
    point where the motor does not turn (a thrust ~ RPM^1 instead of RPM^2 once went unnoticed)."""
    pwm = np.linspace(1000.0, 2000.0, 41)
    rpm = true_rpm_from_pwm(pwm, THESIS_PWM_COEFFICIENTS)
    rpm = np.where(pwm < 1080.0, 0.0, rpm)                       # below the ESC's start: not turning
    esc = fits.fit_esc(pwm, rpm, pwm_min_us=1000.0, pwm_max_us=2000.0)
    t_true = (rpm / true_rpm_from_pwm(2000.0, THESIS_PWM_COEFFICIENTS)) ** 2
    u = (pwm - 1000.0) / 1000.0
    g = u * u - u
    f_true = float(g @ (t_true - u) / (g @ g))
    assert 0.0 < f_true < 1.0
    assert esc.thr_mdl_fac_unclipped == pytest.approx(f_true, abs=2e-3)
    assert esc.thr_mdl_fac == pytest.approx(f_true, abs=2e-3)
