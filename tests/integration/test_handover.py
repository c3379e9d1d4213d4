"""The bumpless handover from the autopilot's hover to the companion's controller (companion.mavlink.flight_handover).

On PX4 v1.17 SITL at ``--output attitude`` PX4's thrust fell from its hover 0.356 to 0.113 at OFFBOARD and
the vehicle dropped 0.63 m to slungload's 2 m floor (exit 6 in loaded runs). These check the pieces of
the fix on their own and one flight on ``serve`` (lockstep, a few seconds), where the same handover
without the fix dipped 0.081 m (the thrust at t = 0 was the model weight, 0.312 against the hover 0.346).
"""
from __future__ import annotations

import asyncio
import csv

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as c

from companion.control.allocation import normalized_thrust, thrust_from_normalized
from companion.control.factory import make_controller
from companion.control.interface import Reference
from companion.mavlink import flight_handover as fh
from companion.params import VehicleParams

VEHICLE = VehicleParams.from_toml()


def _hover_measurement(v: VehicleParams, position=(1.0, -2.0, -2.5)):
    """Level, at rest at ``position``, the payload hanging straight below (cable + attachments)."""
    r = np.array(position, dtype=float)
    cable = v.cables[0]
    below = cable.quad_attachment_m[2] + cable.unstretched_length_m - cable.payload_attachment_m[2]
    return {"quad_position": r, "quad_velocity": np.zeros(3), "quad_quaternion": np.array([1.0, 0.0, 0.0, 0.0]),
            "quad_body_rate": np.zeros(3), "payload_position": r + np.array([0.0, 0.0, below]),
            "payload_velocity": np.zeros(3)}


def test_thrust_from_normalized_inverts_normalized_thrust():
    for t in (0.0, 0.1, 0.346, 0.358, 0.9, 1.0):
        assert normalized_thrust(thrust_from_normalized(t, VEHICLE), VEHICLE) == pytest.approx(t, abs=1e-12)
    assert thrust_from_normalized(0.0, VEHICLE) == pytest.approx(4 * VEHICLE.thrust_min_N)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("variant", ["A", "B", "C"])
def test_start_from_hover_makes_the_first_command_that_hover_and_keeps_it(variant, compiled):
    """After reset + start_from_hover(F) at zero position and velocity error, the thrust of eq. (3.38)
    is F (PX4's hover 0.358 in its normalised units), tick after tick; without it, the model weight
    0.9 (m^q + m^p) g of eq. (3.36) (0.311): the step the vehicle fell on at the handover."""
    meas = _hover_measurement(VEHICLE)
    ref = Reference.hold(meas["quad_position"])
    ctrl = make_controller(variant, VEHICLE, compiled=compiled)
    ctrl.reset(0.0)
    first = ctrl.update(0.0, meas, ref)
    assert first.thrust_normalized == pytest.approx(normalized_thrust(0.9 * 1.75 * 9.81, VEHICLE), abs=1e-6)
    assert first.thrust_normalized == pytest.approx(0.3106, abs=1e-4)

    ctrl.reset(0.0)
    assert ctrl.start_from_hover(thrust_from_normalized(0.358, VEHICLE))
    for k in range(50):
        out = ctrl.update(0.01 * k, meas, ref)
        assert out.thrust_normalized == pytest.approx(0.358, abs=1e-9)
        assert not out.held
    q = out.q_des
    assert abs(q[0]) == pytest.approx(1.0, abs=1e-9)       # level: the hover needs no tilt


def test_compiled_and_python_controllers_start_alike():
    meas = _hover_measurement(VEHICLE)
    ref = Reference.hold(meas["quad_position"] + np.array([0.05, -0.03, 0.02]))
    outs = []
    for compiled in (True, False):
        ctrl = make_controller("C", VEHICLE, compiled=compiled)
        ctrl.reset(0.0)
        ctrl.start_from_hover(17.7)
        outs.append([ctrl.update(0.01 * k, meas, ref).thrust_N for k in range(20)])
    assert outs[0] == pytest.approx(outs[1], rel=1e-12)


def test_start_from_hover_needs_a_vertical_integral():
    from companion.control.gains import ControllerGains
    ctrl = make_controller("C", VEHICLE, gains=ControllerGains().replace(pos_ki_N_per_m_s=(0.0, 0.0, 0.0)))
    ctrl.reset(0.0)
    assert not ctrl.start_from_hover(17.7)


class _Link:
    """The link's listener registry (what ThrustWatch uses of the transport)."""

    def __init__(self):
        self.listeners = []

    def add_listener(self, fn):
        self.listeners.append(fn)


class _VehicleLink:
    def __init__(self):
        self.link = _Link()
        self.target_system = 1


def _attitude_target(t_ms: int, thrust: float, sysid: int = 1):
    mav = c.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = mav.attitude_target_encode(t_ms, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)
    return c.MAVLink(None).decode(bytearray(msg.pack(mav)))


def test_thrust_watch_averages_px4s_commanded_thrust_over_its_window():
    vl = _VehicleLink()
    w = fh.ThrustWatch(vl, window_s=0.5)
    assert w.hover_thrust() is None
    feed = vl.link.listeners[0]
    for k in range(100):                                  # 2 s at 50 Hz: 0.30 for 1 s, then 0.36
        feed(_attitude_target(1000 + 20 * k, 0.30 if k < 50 else 0.36))
    feed(_attitude_target(2990, 0.9, sysid=7))            # another system: ignored
    feed(_attitude_target(2995, float("nan")))            # not a thrust: ignored
    assert w.hover_thrust() == pytest.approx(0.36, abs=1e-6)     # only the last 0.5 s
    assert w.hover_thrust(now_s=2.98 + 0.5) == pytest.approx(0.36, abs=1e-6)
    assert w.hover_thrust(now_s=2.98 + fh.STALE_S + 0.01) is None   # stale: nothing known now


def _fly_short_hop_on_serve(tmp_path):
    from sim_bridge.hitl.command import load_target, run_hitl
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "hop.toml"
    path.write_text('name = "hop"\ndescription = "a hop north from hover"\n[shaper]\nkind = "zv"\n'
                    '[[maneuver]]\nstart_s = 2.0\nduration_s = 4.0\nposition_m = [2.0, 0.0, 0.0]\n'
                    'velocity_m_s = [0.0, 0.0, 0.0]\nacceleration_m_s2 = [0.0, 0.0, 0.0]\n')
    sc, is_schedule = load_target(str(path))
    out = tmp_path / "out"
    result, _ = asyncio.run(run_hitl(sc, output="attitude", status=False, plots=False, is_schedule=is_schedule,
                                     autopilot="px4", out_dir=out))
    with open(out / "history.csv") as f:
        rows = [r for r in csv.DictReader(f) if float(r["t_s"]) <= 2.0]     # the hold before the hop
    heights = [-float(r["quad_z_m"]) for r in rows]
    return result, heights, float(rows[0]["thrust_normalized"])


def test_the_handover_on_serve_starts_at_the_hover_and_holds_the_height(tmp_path, monkeypatch):
    """serve (PX4's cascade, hovering) sends no ATTITUDE_TARGET: its MPC_THR_HOVER (0.346, its true hover)
    is taken; the first command is that hover and the height holds within 5 mm over the 2 s before the
    first maneuver. With the handover's hover thrust taken away (the model weight, as before the fix)
    the same flight dips more than 5 cm."""
    result, heights, thrust0 = _fly_short_hop_on_serve(tmp_path / "fix")
    assert result.exit_code == 0, result.reason
    events = [e for _, e in result.events]
    assert any("handover at" in e and "MPC_THR_HOVER" in e for e in events), events
    assert thrust0 == pytest.approx(0.346, abs=0.002)
    assert heights[0] - min(heights) < 0.005, (heights[0], min(heights))

    monkeypatch.setattr(fh, "hover_thrust", lambda flight, now_s=None: (None, "model weight"))
    result, heights, thrust0 = _fly_short_hop_on_serve(tmp_path / "model")
    assert result.exit_code == 0, result.reason
    assert thrust0 < 0.32                                   # the model weight (0.311) and the P/D terms
    assert heights[0] - min(heights) > 0.05, (heights[0], min(heights))
