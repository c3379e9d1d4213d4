"""Clocks that cannot be poisoned, for telemetry: the vehicle's state messages (ODOMETRY, LOCAL_POSITION_NED,
ATTITUDE_QUATERNION: what ``VehicleLink`` takes ``telemetry.t_s`` from) are checked against the vehicle's clock
(``companion.estimation.vehicle_time``). Before: one ODOMETRY stamped +1000 s became the vehicle's time
(``VehicleClock`` ran 1000 s ahead: the flight's tick passed its end at once), one LOCAL_POSITION_NED stamped
+1000 s held ``telemetry.t_s`` there for good (``max``), and a vehicle reboot froze it the same way."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.estimation.camera import CameraPayloadSource
from companion.estimation.vehicle_time import CLOCK_RESET_S, MAX_AHEAD_S, VehicleTimeline
from companion.mavlink.clocks import VehicleClock
from companion.mavlink.link import VehicleLink
from companion.params import VehicleParams

NAN21 = [math.nan] * 21


class _Link:
    """The part of a transport VehicleLink touches when it is fed by hand."""

    def __init__(self):
        self.mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=191)
        self.address = "test"

    def add_listener(self, fn, **kw):
        pass


class _Vehicle:
    """Encodes the vehicle's messages (system 1) and decodes them as the link would deliver them."""

    def __init__(self):
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)

    def _wire(self, msg):
        return self.rx.decode(bytearray(msg.pack(self.mav)))

    def odometry(self, t_s, x=0.0):
        return self._wire(self.mav.odometry_encode(
            int(round(t_s * 1e6)), mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_NED, x, 0.0, -10.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, NAN21, NAN21, 0, 0, 100))

    def local_position(self, t_s, x=0.0):
        return self._wire(self.mav.local_position_ned_encode(int(round(t_s * 1e3)), x, 0.0, -10.0, 0.0, 0.0, 0.0))

    def attitude(self, t_s):
        return self._wire(self.mav.attitude_quaternion_encode(int(round(t_s * 1e3)), 1.0, 0.0, 0.0, 0.0,
                                                              0.0, 0.0, 0.0, [0.0] * 4))


def _vlink():
    vl = VehicleLink(_Link())
    vl.target_system, vl.target_component = 1, 1
    return vl


# ------------------------------------------------------------------------------------------- the rule
def test_timeline_rejects_a_future_stamp_and_never_moves_forward_for_it():
    tl = VehicleTimeline()
    wall = 0.0
    for k in range(100):
        t = 0.01 * k
        assert tl.check(t + 1000.0 if k == 50 else t, wall + 0.001 * k) == ("future" if k == 50 else "ok")
        assert tl.newest_t_s <= t + 1e-12
    assert (tl.future_rejected, tl.past_rejected, tl.resets, tl.jumps) == (1, 0, 0, 0)
    # within the tolerance is taken (a stream's next stamp), beyond it is not
    assert tl.check(tl.newest_t_s + MAX_AHEAD_S - 1e-3, 0.1) == "ok"
    assert tl.check(tl.newest_t_s + MAX_AHEAD_S + 1e-3, 0.1) == "future"


def test_timeline_single_far_back_stamp_is_rejected_three_in_a_row_are_a_reset():
    tl = VehicleTimeline()
    for k in range(300):
        tl.check(28.0 + 0.01 * k, 0.001 * k)
    assert tl.check(0.0, 0.5) == "past" and tl.check(31.0, 0.5) == "ok"    # a stray stamp: the stream goes on
    verdicts = [tl.check(0.01 * k, 1.0 + 0.001 * k) for k in range(5)]       # the vehicle rebooted
    assert verdicts == ["past", "past", "reset", "ok", "ok"]
    assert tl.resets == 1 and tl.past_rejected == 3 and tl.newest_t_s == pytest.approx(0.04)
    # the time made continuous: where it was, not back at 0
    assert tl.newest_t_s + tl.offset_s == pytest.approx(31.0 + 0.02, abs=1e-9)


def test_timeline_takes_a_slow_stream_and_a_jump_after_a_gap():
    tl = VehicleTimeline()
    # 1 Hz at real-time speed (a vehicle's default rates): every stamp is 1 s after the last, 1 s of wall later
    assert [tl.check(float(k), float(k)) for k in range(5)] == ["ok"] * 5
    # faster than real time, the stream came back after 2 s of vehicle time in 10 ms of wall: three agree
    assert [tl.check(6.0 + 0.01 * k, 4.0 + 0.001 * k) for k in range(4)] == ["future", "future", "jump", "ok"]
    assert tl.jumps == 1 and tl.offset_s == 0.0


# --------------------------------------------------------------------------------------- the link
@pytest.mark.parametrize("kind", ["odometry", "local_position+attitude"])
def test_state_stamped_in_the_future_is_rejected_counted_and_never_moves_the_clock(kind):
    """One state message stamped +1000 s (its position also 5 m off, to see whether its state was used): the
    vehicle's time and VehicleClock never pass the true time, the state is never that message's, it is
    counted (metrics ``link_telemetry_future_rejected``), and the stream goes on."""
    v, vl = _Vehicle(), _vlink()
    clock = VehicleClock(vl)
    for k in range(200):
        t = 0.01 * k
        poison = k == 100
        ts, x = (t + 1000.0, 5.0) if poison else (t, 0.0)
        msgs = [v.odometry(ts, x)] if kind == "odometry" else [v.local_position(ts, x), v.attitude(ts)]
        for m in msgs:
            vl.handle(m)
        assert vl.telemetry.t_s <= t + 1e-9 and clock.now() <= t + 1e-9
        assert vl.telemetry.position[0] == 0.0
    assert vl.telemetry.t_s == pytest.approx(1.99)
    n = 1 if kind == "odometry" else 2
    assert vl.clock_stats() == {"telemetry_future_rejected": n, "telemetry_past_rejected": 0,
                                "telemetry_clock_resets": 0, "telemetry_clock_jumps": 0}
    # the counters reach metrics.json with the link's other counters (Flight.link_summary -> link_*)
    assert vl.errors.as_metrics()["telemetry_future_rejected"] == n and vl.errors.total == 0


def test_state_stamped_far_back_once_is_rejected():
    v, vl = _Vehicle(), _vlink()
    for k in range(200):
        t = 5.0 + 0.01 * k
        vl.handle(v.odometry(0.0 if k == 100 else t, 5.0 if k == 100 else 0.0))
        assert vl.telemetry.position[0] == 0.0 and vl.telemetry.t_s >= 5.0
    assert vl.clock_stats()["telemetry_past_rejected"] == 1 and vl.clock_stats()["telemetry_clock_resets"] == 0


def test_vehicle_reboot_is_a_reset_the_clock_stays_continuous_and_the_estimators_restart():
    """The vehicle's clock goes from 30 s back to 0 (a reboot, px4-sim restarted). Before: LOCAL_POSITION_NED's
    ``max`` held telemetry.t_s at 30 s for good (the vehicle clock stood still: every tick a 0.25 s stall).
    Now: three stamps in a row on the new clock are a reset (counted); telemetry.t_s follows the vehicle;
    VehicleClock stays continuous (the control ticks go on); the camera estimator, given the tick's vehicle
    time as the flight gives it, restarts (camera_clock_resets, the 'clock reset' event) and takes the new
    clock's samples."""
    V = VehicleParams.from_toml(None)
    state = (np.array([0.0, 0.0, -10.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    v, vl = _Vehicle(), _vlink()
    clock = VehicleClock(vl)
    src = CameraPayloadSource(V)
    times = [28.0 + 0.01 * k for k in range(200)] + [0.01 * k for k in range(200)]
    continuous, from_cam = [], []
    for t in times:
        vl.handle(v.local_position(t))
        vl.handle(v.attitude(t))
        tel = vl.telemetry
        continuous.append(clock.now())
        if int(round(t * 100)) % 2 == 0:
            try:
                src.camera_sample(t, 0.05, 0.0, *state)
            except ValueError:
                pass
        from_cam.append(src.measurement(tel.t_s, *state)[2])
    assert vl.clock_stats()["telemetry_clock_resets"] == 1
    assert vl.telemetry.t_s == pytest.approx(1.99)
    steps = np.diff(continuous)
    assert steps.min() >= -1e-9 and steps.max() <= 0.01 + 1e-9     # never back, never a jump
    assert continuous[-1] == pytest.approx(29.99 + 1.99 - 0.01, abs=1e-6)  # the reset took at the new 0.01 s
    assert src.clock_resets == 1 and any(e[1] == "clock reset" for e in src.events)
    assert all(from_cam[210:])                 # the new clock's samples are used


def test_the_shared_tolerances():
    """One rule for camera and telemetry stamps."""
    assert CameraPayloadSource.MAX_AHEAD_S == MAX_AHEAD_S and CameraPayloadSource.CLOCK_RESET_S == CLOCK_RESET_S


def test_swing_frequency_estimator_restarts_its_filters_on_a_clock_reset():
    """The in-flight T_d estimate (``[shaper] adapt``) is fed the vehicle's time too. Before: after the clock went
    back from 30 s to 0 every sample was 'older' and ignored until the new clock passed 30 s (frozen). Now a time
    more than CLOCK_RESET_S back restarts its filters (the parameters kept, as after a long gap) and the
    samples of the new clock count."""
    from companion.estimation.swing_frequency import SwingFrequencyEstimator

    period = 2.2
    est = SwingFrequencyEstimator(period)

    def feed(t0, t1):
        for t in np.arange(t0, t1, 0.01):
            th = math.radians(8.0) * math.sin(2 * math.pi * t / period)
            est.update(t, [math.sin(th), 0.0, math.cos(th)], [0.0, 0.0, 0.0])
    feed(20.0, 30.0)
    before = est.estimate()
    feed(0.0, 10.0)
    after = est.estimate()
    assert after.samples > before.samples + 900       # the new clock's samples were used
    assert after.period_s == pytest.approx(period, rel=0.02) and after.confident
