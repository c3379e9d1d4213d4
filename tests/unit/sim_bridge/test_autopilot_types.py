"""The emulated PX4's typed seams: its mode is a ``Px4Mode`` and its navigator task a ``NavigatorTask``
(closed sets, PX4's names); the thesis cascade is given a ``Reference``, not a dict."""
from __future__ import annotations

import math

import numpy as np

from companion.control.interface import Reference
from companion.mavlink import px4_modes
from companion.mavlink.px4_modes import Px4Mode
from sim_bridge.vehicle.autopilot import PositionSetpoint
from sim_bridge.vehicle.autopilot.tasks import NavigatorTask
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

NAN3 = np.full(3, math.nan)


def test_every_px4_mode_has_its_main_and_sub_mode_and_round_trips():
    assert set(px4_modes.MODES) == set(Px4Mode)
    for mode in Px4Mode:
        main, sub = px4_modes.mode_from_name(mode)
        assert px4_modes.mode_name(main, sub) is mode and mode == mode.name     # "HOLD" == Px4Mode.HOLD
    assert px4_modes.mode_from_name("auto.loiter") == px4_modes.mode_from_name(Px4Mode.HOLD) == (4, 3)


def _vehicle(**cfg):
    return SimVehicle(config=VehicleConfig(links=(), lockstep=True, **cfg))


def test_mode_and_task_are_typed_through_takeoff_hold_offboard_and_land():
    v = _vehicle(start="ground")
    ap = v.autopilot
    assert ap.mode is Px4Mode.HOLD and ap.task is NavigatorTask.HOLD
    assert ap.arm(True, False, v.time_s, v.plant.state)[0] == 0
    assert ap.takeoff(5.0, v.time_s, v.plant.state)[0] == 0
    assert ap.mode is Px4Mode.TAKEOFF and ap.task is NavigatorTask.TAKEOFF
    for _ in range(int(12.0 / v.dt)):
        v.step()
    assert ap.mode is Px4Mode.HOLD and ap.task is NavigatorTask.HOLD          # PX4: TAKEOFF ends in LOITER
    sp = PositionSetpoint(NAN3, np.zeros(3), NAN3, 0.0, math.nan)
    for k in range(3):
        ap.accept_setpoint(v.time_s + 0.01 * k, sp)
    for _ in range(5):
        v.step()
    assert ap.request_mode("OFFBOARD", v.time_s, v.plant.state)[0] == 0
    assert ap.mode is Px4Mode.OFFBOARD
    assert ap.request_mode("LAND", v.time_s, v.plant.state)[0] == 0
    assert ap.mode is Px4Mode.LAND and ap.task is NavigatorTask.LAND


def test_the_thesis_cascade_is_given_a_reference():
    v = _vehicle(start="air", altitude_m=5.0, autopilot="thesis")
    ref = v.autopilot._thesis_reference(v.time_s, v.plant.state)   # noqa: SLF001 (the seam under test)
    assert isinstance(ref, Reference) and not ref.maneuvering
    limited = v.autopilot.thesis.limit(ref, v.plant.state)
    assert isinstance(limited, Reference) and limited.yaw_rad == ref.yaw_rad
