"""The compiled Controllers A-C (companion/control/kernel_c.py) equal the Python path tick by tick.

Closed-loop runs with the Python GeometricController are recorded (every measurement and reference
it was given, every output), then the same inputs are replayed into KernelGeometricController:
every output must agree to 1e-12 (relative, absolute for values near zero), including through
maneuvers (swing prediction active, sim2), the hold of sim1, saturation (Controller C at 0.2 m,
Table 3.3's unstable case) and invalid inputs (holds).
"""
import copy
import math

import numpy as np
import pytest

import companion.control.geometric as geo
from companion.control.kernel_c import KernelGeometricController
from sim_bridge.sim.scenario import Scenario, simulate

KEYS_ARR = ("rpm", "moment_Nm", "motor_thrust_N", "f_des_N", "f_oscil_N", "f_path_N", "q_des",
            "body_rate_des_rad_s", "payload_ref_position", "payload_ref_velocity")
KEYS_SCALAR = ("thrust_N", "ref_swing_angle_deg")
KEYS_BOOL = ("saturated", "held")


class _Recorder(geo.GeometricController):
    """The Python controller, recording what it was given and what it returned."""

    log: list = []

    def update(self, t_s, measurement, reference):
        out = super().update(t_s, measurement, reference)
        _Recorder.log.append((t_s, copy.deepcopy(measurement), copy.deepcopy(reference),
                              copy.deepcopy(out)))
        return out


def _record(monkeypatch, scenario, controller, **kw):
    _Recorder.log = []
    made = []

    class Rec(_Recorder):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append((a, k))

    monkeypatch.setattr(geo, "GeometricController", Rec)
    simulate(scenario, controller, controller_options={"compiled": False}, **kw)
    monkeypatch.undo()
    return made[0], list(_Recorder.log)


def _field(out, key):
    """A ControlOutput field, or one of its diagnostics."""
    return getattr(out, key) if hasattr(out, key) else out.diagnostics[key]


def _close(a, b):
    return a == b or abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


def _replay(made, log):
    args, kwargs = made
    ctl = KernelGeometricController(*args, **kwargs)
    ctl.reset(0.0, None, None)
    worst = 0.0
    for t, meas, ref, want in log:
        got = ctl.update(t, meas, ref)
        for k in KEYS_ARR:
            a, b = np.asarray(_field(want, k), float), np.asarray(_field(got, k), float)
            assert a.shape == b.shape, k
            for x, y in zip(a, b):
                assert _close(x, y), (t, k, want[k], got[k])
                worst = max(worst, abs(x - y) / max(1.0, abs(x)))
        for k in KEYS_SCALAR + ("thrust_normalized",):
            assert _close(_field(want, k), _field(got, k)), (t, k)
        for k in KEYS_BOOL:
            assert _field(want, k) == _field(got, k), (t, k)
    return worst


@pytest.mark.parametrize("name,controller,over", [
    ("sim2", "C", {}),                         # 2EI u-turn: swing prediction (3.28)-(3.33) active
    ("sim2", "B", {}),
    ("sim1", "A", {}),
    ("sim1", "C", {}),
    ("sim3", "C", {}),
    ("sim1", "C", {"cable_length_m": 0.2}),    # Table 3.3: C unstable at 0.2 m (saturated motors)
])
def test_kernel_equals_python_controller_in_closed_loop(monkeypatch, name, controller, over):
    sc = Scenario.load(name).replace(duration_s=4.0)
    if over:
        sc = sc.with_vehicle(**over)
    made, log = _record(monkeypatch, sc, controller)
    assert len(log) > 300
    worst = _replay(made, log)
    assert worst <= 1e-12


def test_kernel_holds_like_python_on_invalid_inputs(monkeypatch):
    """Missing payload, non-finite values, a zero quaternion: both hold their last command."""
    sc = Scenario.load("sim2").replace(duration_s=0.3)
    made, log = _record(monkeypatch, sc, "C")
    py = geo.GeometricController(*made[0], **made[1])
    kc = KernelGeometricController(*made[0], **made[1])
    for c in (py, kc):
        c.reset(0.0, None, None)
    bad = []
    for i, (t, meas, ref, _) in enumerate(log):
        m = {k: getattr(meas, k) for k in meas.FIELDS}     # the mapping form controllers also take
        if i % 7 == 3:
            m["payload_position"] = np.array([np.nan, 0.0, 1.0])
        elif i % 7 == 5:
            m["quad_quaternion"] = np.zeros(4)
        elif i % 7 == 6:
            m.pop("payload_velocity")
        a, b = py.update(t, m, ref), kc.update(t, m, ref)
        bad.append(a.held)
        for k in KEYS_ARR:
            assert np.allclose(_field(a, k), _field(b, k), rtol=1e-12, atol=1e-12), (i, k)
        assert a.held == b.held and math.isclose(a.thrust_N, b.thrust_N, rel_tol=1e-12)
    assert any(bad) and not all(bad)


def test_kernel_reports_the_unsaturated_thrust_of_eq_3_38(monkeypatch):
    """out[O_TDES] is F^thrust = f^des . h_hat (3.38) before allocation; equal to the achieved thrust
    while no motor saturates."""
    from companion.control import kernel_c as K

    sc = Scenario.load("sim2").replace(duration_s=0.5)
    made, log = _record(monkeypatch, sc, "C")
    kc = KernelGeometricController(*made[0], **made[1])
    kc.reset(0.0, None, None)
    for t, meas, ref, want in log:
        arrs = kc._arrays(meas)
        rd, vd, ad, jd, sd = (np.array(v) for v in ref.vectors())
        o = np.empty(K.NO)
        assert K.controller_step(float(t), *arrs, rd, vd, ad, jd, sd, ref.yaw_rad, ref.yaw_rate_rad_s,
                                 ref.yaw_acc_rad_s2, ref.maneuvering, kc._p, kc._st, o) == 0
        if not want.saturated:
            assert o[K.O_TDES] == pytest.approx(want.thrust_N, rel=1e-12)


def test_multirate_uses_the_python_path():
    from companion.params import VehicleParams

    veh = VehicleParams.from_toml()
    kc = KernelGeometricController(veh, rate_hz=100.0, attitude_rate_hz=400.0)
    assert kc.multirate


def test_hold_compensation_uses_the_python_path():
    from companion.control.gains import ControllerGains
    from companion.params import VehicleParams

    veh = VehicleParams.from_toml()
    kc = KernelGeometricController(veh, ControllerGains().replace(hold_lead_s=0.005), rate_hz=100.0)
    assert kc.hold_compensation is not None and not kc.compiled
    assert KernelGeometricController(veh, rate_hz=100.0).compiled


def test_set_swing_model_refreshes_the_kernel(monkeypatch):
    """A new T_d and l mid-maneuver (adaptive shaping): the kernel follows the Python path exactly."""
    sc = Scenario.load("sim2").replace(duration_s=3.0)
    made, log = _record(monkeypatch, sc, "C")
    py = geo.GeometricController(*made[0], **made[1])
    kc = KernelGeometricController(*made[0], **made[1])
    for c in (py, kc):
        c.reset(0.0, None, None)
    for i, (t, meas, ref, _) in enumerate(log):
        if i == 100:
            for c in (py, kc):
                c.set_swing_model(2.5, 1.4)
        a, b = py.update(t, meas, ref), kc.update(t, meas, ref)
        for k in KEYS_ARR + KEYS_SCALAR:
            assert np.array_equal(_field(a, k), _field(b, k)) or np.allclose(_field(a, k), _field(b, k),
                                                                              rtol=1e-12, atol=1e-12), (i, k)
    assert kc._p[0] == 1.4 and py.predictor.l == 1.4


def test_make_controller_builds_the_kernel_by_default():
    from companion.control.factory import make_controller
    from companion.params import VehicleParams

    veh = VehicleParams.from_toml()
    assert isinstance(make_controller("C", veh), KernelGeometricController)
    assert type(make_controller("B", veh, compiled=False)) is geo.GeometricController
