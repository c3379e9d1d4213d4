"""Vehicle file (Table 3.1) loading and its errors."""
import math

import pytest

from companion.config import data_path
from companion.params import VehicleParams


def test_shipped_pelican_is_table_3_1():
    v = VehicleParams.from_toml()
    assert (v.quad_mass_kg, v.payload_mass_kg) == (1.35, 0.4)
    assert v.cables[0].stiffness_N_per_m == 6283.2 and v.cables[0].damping_N_s_per_m == 300.0
    assert v.k_t_N_per_rpm2 == 1.993e-7 and (v.rpm_min, v.rpm_max) == (840.0, 7800.0)
    # eq. (3.20): l = l0 + |r_P^{p1}| = 1.05 m
    assert v.pendulum_length_m == pytest.approx(1.05)
    assert v.replace(gravity_m_s2=9.8).swing_period_s == pytest.approx(2 * math.pi * math.sqrt(1.05 / 9.8))


def test_bad_vehicle_file_names_file_table_and_key(tmp_path):
    p = tmp_path / "bad.toml"
    src = data_path("pelican.toml").read_text()
    p.write_text(src.replace("mass_kg = 1.35", "mass_kg = -1.35"))
    with pytest.raises(ValueError, match=r"bad\.toml: \[quadrotor\] mass_kg"):
        VehicleParams.from_toml(p)
    p.write_text(src.replace("k_t_N_per_rpm2 = 1.993e-7", ""))
    with pytest.raises(ValueError, match=r"\[propeller\] k_t_N_per_rpm2: missing"):
        VehicleParams.from_toml(p)
