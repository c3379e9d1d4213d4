"""Clocks that cannot be poisoned. One camera sample stamped 1000 s in the future once froze the
payload estimate for the rest of the flight (its age went negative, every later sample was refused as
'time went backwards'): over MAVLink (LANDING_TARGET, ``CameraPayloadSource.camera_sample``) and over MJPEG
(``X-Vehicle-Time-Us``, ``ImagePayloadSource.detected``). A vehicle clock reset (reboot, px4-sim restart)
restarts the estimator."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.camera import CameraPayloadSource
from companion.params import VehicleParams

V = VehicleParams.from_toml(None)
STATE = (np.array([0.0, 0.0, -10.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
SWING_RAD = math.radians(10.0)


def _tan(t):
    """A payload swinging north at 10 deg amplitude seen by the camera (tan of the angle from the axis)."""
    return math.tan(SWING_RAD * math.sin(2 * math.pi * t / V.swing_period_s)), 0.0


def _fly(src, t0, t1, poison_at=None, feed=None):
    """Ticks at 100 Hz, camera at 50 Hz, from t0 to t1 (vehicle time); returns (from_camera flags, errors)."""
    feed = feed or (lambda t: src.camera_sample(t, *_tan(t), *STATE))
    flags, errors = [], 0
    for k, t in enumerate(np.arange(t0, t1, 0.01)):
        if k % 2 == 0:
            ts = t + 1000.0 if poison_at is not None and abs(t - poison_at) < 0.005 else t
            try:
                feed(ts)
            except ValueError:
                errors += 1
        flags.append(src.measurement(t, *STATE)[2])
    return np.array(flags), errors


@pytest.mark.parametrize("estimator", ["thesis", "kalman"])
def test_future_camera_sample_is_rejected_and_counted(estimator):
    src = CameraPayloadSource(V, estimator=estimator)
    flags, errors = _fly(src, 0.0, 4.0, poison_at=1.0)
    assert errors == 1 and src.future_rejected == 1
    # before the fix the estimate froze at the poisoned sample: never stale (always 'from camera') but every
    # later sample refused; now the real samples keep coming in
    assert src.estimator.last_sample_t_s == pytest.approx(3.98, abs=0.011)
    assert flags[50:].all()
    assert src.clock_stats() == {"camera_future_rejected": 1, "camera_clock_resets": 0}


def test_future_sample_before_the_first_tick_is_dropped_at_the_first_tick():
    """A sample taken before any vehicle time was known cannot poison the estimator either."""
    src = CameraPayloadSource(V)
    src.camera_sample(1000.0, *_tan(0.0), *STATE)
    flags, errors = _fly(src, 0.0, 1.0)
    # the sample fed just before that first tick is still behind the poisoned one (refused, counted)
    assert errors <= 1 and src.future_rejected == 1 and flags[5:].all()


def test_vehicle_clock_reset_restarts_the_estimator():
    """The vehicle reboots: its clock goes from 30 s back to 0. The estimator restarts (counted, an event)
    and the samples of the new clock are used (before: all refused as 'time went backwards')."""
    src = CameraPayloadSource(V)
    _fly(src, 28.0, 30.0)
    flags, errors = _fly(src, 0.0, 2.0)
    # (a sample of the new clock that arrives before the first tick of it is refused: the reset is the
    # vehicle's clock going back, never a sample's)
    assert errors <= 1 and src.clock_resets == 1 and any(e[1] == "clock reset" for e in src.events)
    assert flags[5:].all()


def test_mjpeg_frame_from_the_future_is_rejected(tmp_path):
    """The image path (MJPEG X-Vehicle-Time-Us stamps): a detection stamped +1000 s is rejected and counted
    in camera_rejected / camera_future_rejected; the later frames are used."""
    from companion.vision.camera_model import CameraConfig
    from companion.vision.marker import MarkerDetection
    from companion.vision.pipeline import ImagePayloadSource

    src = ImagePayloadSource(V, CameraConfig.from_toml(None))

    def feed(t):
        tx, ty = _tan(t if t < 500 else t - 1000.0)
        det = MarkerDetection(t, np.zeros((4, 2)), np.zeros((4, 2)), np.array([tx, ty]), np.zeros(3),
                              np.eye(3), np.zeros(3), 0.0)
        src.detected(t, det, *STATE, state_t_s=t)
    flags, _ = _fly(src, 0.0, 3.0, poison_at=1.0, feed=feed)
    st = src.stats()
    assert st["camera_future_rejected"] == 1 and st["camera_rejected"] == 1
    assert src.estimator.last_sample_t_s == pytest.approx(2.98, abs=0.011) and flags[50:].all()
