"""The controller contract (companion.control.interface) holds for all five controllers A-E."""
import math
import warnings
from dataclasses import fields

import numpy as np
import pytest

from companion.control.factory import CONTROLLERS, make_controller
from companion.control.interface import ControlOutput, Controller, Reference
from companion.params import VehicleParams
from companion.shaping import make_shaper
from companion.trajectory import plan

VEH = VehicleParams.from_toml()


def _meas(r=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), payload_offset=(0.05, -0.02, 1.05)):
    r = np.asarray(r, float)
    return {"quad_position": r, "quad_velocity": np.asarray(v, float),
            "quad_quaternion": np.array([1.0, 0.0, 0.0, 0.0]), "quad_body_rate": np.zeros(3),
            "payload_position": r + np.asarray(payload_offset), "payload_velocity": np.asarray(v, float)}


def _check(out: ControlOutput):
    assert isinstance(out, ControlOutput)
    assert out.problems() == [], out.problems()
    for f in fields(ControlOutput):                 # every field is set (none left None)
        assert getattr(out, f.name) is not None, f.name
    for key in ("f_des_N", "f_oscil_N", "f_path_N", "ref_swing_angle_deg"):
        assert key in out.diagnostics
        assert np.all(np.isfinite(out.diagnostics[key]))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_meets_the_output_contract(name):
    """Hover, a maneuver with look-ahead trajectory, sensor dropout and a bad reference:
    every output is a ControlOutput with all fields set and finite; dropout is `held`."""
    c = make_controller(name, VEH)
    assert isinstance(c, Controller) and c.variant == name
    c.reset(0.0)
    out = c.update(0.0, _meas(), Reference.hold(np.zeros(3)))
    _check(out)
    assert not out.held
    # hover: the collective thrust carries the model weight (0.9 (m^q + m^p) g); the normalised
    # thrust is its 0..1 fraction of eq. (5.11)'s range
    assert 0.1 < out.thrust_normalized < 0.6
    traj = plan({"position": [0, 0, 0], "velocity": [0, 0, 0]}, {"position": [2, 0, 0], "velocity": [0, 0, 0]},
                3.0, make_shaper("zv", VEH.swing_period_s))
    for k in range(1, 30):
        t = 0.01 * k
        s = traj.sample(t)
        out = c.update(t, _meas(s.position, s.velocity),
                       Reference.from_sample(s, maneuvering=True, trajectory=traj, t_maneuver_s=t))
        _check(out)
    assert not out.held
    dropout = dict(_meas(), payload_position=np.array([np.nan, 0.0, 1.0]), quad_quaternion=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # the MPC says once that it holds
        held = c.update(0.31, dropout, Reference.hold(np.zeros(3)))
    _check(held)
    assert held.held and np.array_equal(held.rpm, out.rpm)
    assert np.array_equal(held.motor_thrust_N, out.motor_thrust_N) and held.thrust_N == out.thrust_N
    bad_ref = Reference(np.array([math.nan, 0.0, 0.0]), np.zeros(3))
    _check(c.update(0.32, _meas(), bad_ref))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_unknown_options_are_errors_not_swallowed(name):
    with pytest.raises(TypeError):
        make_controller(name, VEH, no_such_option=1)


def test_factory_passes_each_controller_what_it_takes():
    # Table 3.2 gains are the geometric controller's; D and E are tuned by the MPC weight file
    d = make_controller("D", VEH, gains="ignored-not-read.toml")
    assert d.variant == "D"
    with pytest.raises(TypeError):
        make_controller("C", VEH, horizon=5)           # an MPC option is not a geometric one
    with pytest.raises(TypeError):
        make_controller("E", VEH, attitude_rate_hz=500.0)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_reference_must_be_a_reference(name):
    c = make_controller(name, VEH)
    with pytest.raises(TypeError):
        c.update(0.0, _meas(), {"position": np.zeros(3), "velocity": np.zeros(3)})
