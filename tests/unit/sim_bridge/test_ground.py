"""Ground contact of the plant: landing gear and payload on a flat ground (spring-damper normal force, friction).

Physical claims: bodies at rest stay at rest on the ground with sub-millimetre
penetration; a contact never pulls; friction decelerates a sliding body at
mu g (Coulomb); contact forces are exactly zero while nothing touches the
ground (so the thesis's airborne simulations are unchanged); the compiled and
the numpy right-hand sides agree in contact; the motors stop when disarmed.
"""
import math

import numpy as np
import pytest

from companion.params import VehicleParams
from sim_bridge.plant.dynamics import NX, Plant, PlantConfig, pack_parameters, reference_rhs, rhs_out

PELICAN = VehicleParams.from_toml()
GROUND = PlantConfig(ground_z_m=0.30)


def run(plant, seconds, rpm=None):
    rpm = plant.hover_rpm() if rpm is None else rpm
    for _ in range(int(round(seconds / 0.01))):
        plant.step(0.01, rpm)


def test_rest_on_ground_stays_at_rest_with_submillimetre_penetration():
    plant = Plant(PELICAN, GROUND)
    s0 = plant.reset_on_ground(north_m=1.0, east_m=-2.0, yaw_rad=0.3)
    assert s0.quad_position[2] == pytest.approx(0.0, abs=1e-3)     # CoM at the home level (z = 0)
    assert plant.cable_tensions()[0] == 0.0                        # cable slack
    run(plant, 3.0, np.zeros(4))
    s = plant.state
    foot, bottom = plant.ground_clearance_m()
    assert -1e-3 < foot <= 0.0 and -1e-3 < bottom <= 0.0
    assert np.linalg.norm(s.quad_velocity) < 1e-4 and np.linalg.norm(s.payload_velocity) < 1e-4
    assert np.allclose(s.quad_position[:2], [1.0, -2.0], atol=1e-5)
    f_q, f_p = plant.ground_reaction_N()
    g = PELICAN.gravity_m_s2
    assert -f_q[2] == pytest.approx(PELICAN.quad_mass_kg * g, rel=1e-4)     # the gear carries the quadrotor
    assert -f_p[2] == pytest.approx(PELICAN.payload_mass_kg * g, rel=1e-4)  # the ground carries the payload
    assert plant.motor_rpm().tolist() == [0.0] * 4                          # disarmed: rotors stopped


def test_contact_is_exactly_zero_in_the_air():
    with_ground = Plant(PELICAN, PlantConfig(ground_z_m=50.0))
    without = Plant(PELICAN)
    for p in (with_ground, without):
        p.reset(quad_position=(0.0, 0.0, -10.0), quad_velocity=(1.0, 0.5, 2.0),
                payload_relative_velocity=(0.5, 0.0, 0.0))
    x = with_ground.state_vector
    u = with_ground.hover_rpm()
    d1, d2 = np.zeros(NX), np.zeros(NX)
    rhs_out(0.0, x, with_ground.parameters, u, d1)
    rhs_out(0.0, x, without.parameters, u, d2)
    assert np.array_equal(d1, d2)
    run(with_ground, 1.0)
    run(without, 1.0)
    assert np.array_equal(with_ground.state_vector, without.state_vector)


def test_compiled_and_numpy_rhs_agree_in_contact():
    plant = Plant(PELICAN, GROUND)
    plant.reset_on_ground()
    rng = np.random.default_rng(3)
    x = plant.state_vector
    x[2] += 0.004                                   # 4 mm into the ground
    x[3:6] = rng.normal(0, 0.5, 3)                  # sliding, sinking or rising
    x[8] += 0.003
    x[9:12] = rng.normal(0, 0.5, 3)
    x[12:15] = rng.normal(0, 0.3, 3)                # rocking on the gear
    q = np.array([1.0, 0.02, -0.03, 0.1])
    x[18:22] = q / np.linalg.norm(q)
    p, u = plant.parameters, np.full(4, 2000.0)
    d = np.zeros(NX)
    rhs_out(0.0, x, p, u, d)
    np.testing.assert_allclose(d, reference_rhs(0.0, x, p, u), rtol=1e-9, atol=1e-9)


def test_drop_lands_and_never_pulls():
    plant = Plant(PELICAN, GROUND)
    plant.reset(quad_position=(0.0, 0.0, -3.0))
    plant.motors_stopped = True                     # disarmed in the air: it falls
    zs, fz = [], []
    for _ in range(300):
        plant.step(0.01, plant.hover_rpm())
        zs.append(plant.state.quad_position[2])
        fz.append(plant.ground_reaction_N()[0][2])
    assert max(fz) <= 0.0                           # the ground only pushes (NED up is -z)
    foot, bottom = plant.ground_clearance_m()
    assert foot > -1e-3 and bottom > -1e-3          # at rest again within a millimetre
    assert min(plant.ground_clearance_m()) > -1e-3
    assert np.linalg.norm(plant.state.quad_velocity) < 1e-3
    # it fell: about sqrt(2 g h) at impact
    assert max(zs) > -0.01


def test_friction_stops_a_sliding_payload_at_coulomb_deceleration():
    plant = Plant(PELICAN, GROUND)
    plant.reset_on_ground()
    v0 = 1.0
    plant.set_state(payload_velocity=(v0, 0.0, 0.0))
    x0 = plant.state.payload_position[0]
    run(plant, 1.0, np.zeros(4))
    dist = plant.state.payload_position[0] - x0
    mu, g = GROUND.ground_friction_coefficient, PELICAN.gravity_m_s2
    assert dist == pytest.approx(v0 ** 2 / (2 * mu * g), rel=0.05)
    assert abs(plant.state.payload_velocity[0]) < 1e-3


def test_lift_off_takes_the_payload_when_the_cable_comes_taut():
    # strict cable (no pull while shorter than l0): eq. (3.9) taken literally pulls a slack cable that
    # lengthens faster than k (l0 - l) / b, i.e. lifts the payload early (see PlantConfig.cable_model)
    plant = Plant(PELICAN, GROUND.replace(cable_model="strict"))
    plant.reset_on_ground(motors_stopped=False)
    climb = np.full(4, plant.hover_rpm()[0] * 1.05)
    lifted_at = None
    for k in range(400):
        plant.step(0.01, climb)
        if lifted_at is None and plant.ground_clearance_m()[1] > 0.01:
            lifted_at = plant.state.quad_position[2]
    assert lifted_at is not None
    # the payload leaves the ground only once the cable is taut: quad CoM ~ mount + l0 + payload above it
    c = PELICAN.cables[0]
    z_payload_mount = GROUND.ground_z_m - GROUND.payload_bottom_m + c.payload_attachment_m[2]
    z_quad_taut = z_payload_mount - c.unstretched_length_m - c.quad_attachment_m[2]
    assert lifted_at == pytest.approx(z_quad_taut, abs=0.05)
    assert plant.cable_tensions()[0] > 0.0


def test_config_rejects_bad_ground_values():
    with pytest.raises(ValueError, match="ground_z_m"):
        PlantConfig(ground_z_m=math.inf)
    with pytest.raises(ValueError, match="gear_stiffness"):
        PlantConfig(ground_z_m=0.0, gear_stiffness_N_per_m=0.0)
    with pytest.raises(ValueError, match="no ground"):
        Plant(PELICAN).reset_on_ground()
    assert pack_parameters(PELICAN, PlantConfig()).shape == pack_parameters(PELICAN, GROUND).shape
