"""Airframe drag of the quadrotor (vehicle file ``[aerodynamics] quad_drag_coefficient_N_s2_m2``).

Zero (the shipped default) is the thesis's plant bit for bit; a positive coefficient bounds the speed
that open-loop thrust reaches (without it, ``offboard_attitude`` climbed to 470 m at 51 m/s): the
terminal climb rate of constant collective thrust F is where F - (m^q + m^p) g = c v^2 (the payload's
own drag left at zero), v_t = sqrt((F - m g) / c).
"""
import math

import numpy as np

from companion.params import VehicleParams
from sim_bridge.plant.dynamics import Plant, pack_parameters
from sim_bridge.plant.config import PlantConfig


def _climb(vehicle, rpm, seconds=20.0, dt=1e-3):
    plant = Plant(vehicle, PlantConfig())
    plant.reset(quad_position=(0.0, 0.0, -10.0))
    for _ in range(int(round(seconds / dt))):
        plant.step(dt, np.full(4, rpm))
    return plant


def test_zero_drag_is_the_thesis_plant_bit_for_bit():
    v = VehicleParams.from_toml()
    assert v.quad_drag_coefficient_N_s2_m2 == 0.0
    a, b = _climb(v, 5000.0, 2.0), _climb(v.replace(quad_drag_coefficient_N_s2_m2=0.0), 5000.0, 2.0)
    assert np.array_equal(a.state_vector, b.state_vector)
    assert pack_parameters(v, PlantConfig())[55] == 0.0


def test_drag_bounds_the_open_loop_climb_at_its_terminal_speed():
    v = VehicleParams.from_toml()
    c = 0.1
    rpm = 6000.0
    thrust = 4 * v.k_t_N_per_rpm2 * rpm ** 2
    weight = v.total_mass_kg * v.gravity_m_s2
    v_t = math.sqrt((thrust - weight) / c)
    free = _climb(v, rpm)
    dragged = _climb(v.replace(quad_drag_coefficient_N_s2_m2=c), rpm)
    assert -free.state.quad_velocity[2] > 2 * v_t                 # no drag: it keeps accelerating
    assert -dragged.state.quad_velocity[2] == pytest_approx(v_t, 0.03)


def pytest_approx(x, rel):
    import pytest
    return pytest.approx(x, rel=rel)
