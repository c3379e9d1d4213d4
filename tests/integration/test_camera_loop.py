"""Closed loop through pixels: `slungload sim sim2 --payload-source image` with Controller C flies like the
angle camera of thesis sec. 5.3 (`--payload-source camera`): max XY error within 10 %, swing angle within
1 deg RMS of it, the marker detected in >= 99 % of the frames, and the estimate close to the true payload."""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.sim.scenario import Scenario, simulate

# one worker runs the module, so the two flights of the fixture (~7 s) run once, not once per worker
pytestmark = pytest.mark.xdist_group("camera_loop")


@pytest.fixture(scope="module")
def runs():
    sc = Scenario.load("sim2")
    ref = simulate(sc, "C", payload_source="camera")
    img = simulate(sc, "C", payload_source="image", image_options={"measurement": "angles", "estimator": "thesis"})
    return ref, img


@pytest.mark.slow
def test_sim2_controller_c_through_pixels_matches_angle_camera(runs):
    ref, img = runs
    m, r = img.metrics, ref.metrics
    assert m["stable"] and r["stable"]
    assert abs(m["max_xy_error_m"] - r["max_xy_error_m"]) <= 0.10 * r["max_xy_error_m"]
    d = img.history["swing_angle_deg"] - ref.history["swing_angle_deg"]
    assert np.sqrt(np.mean(d * d)) <= 1.0
    assert m["camera_detection_rate"] >= 0.99
    assert m["camera_fallback_ticks"] == 0


@pytest.mark.slow
def test_image_estimate_against_truth_in_metrics(runs):
    """metrics.json carries the estimate's error against the true payload and the camera-to-controller latency."""
    m = runs[1].metrics
    assert m["camera_angle_error_rms_deg"] < 0.2               # marker centre ray vs truth
    assert m["camera_pnp_error_rms_pct_of_distance"] < 3.0     # solvePnP 3-D position vs truth
    assert m["payload_estimate_error_rms_m"] < 0.01            # eqs. (5.1)-(5.8) estimate vs true payload
    assert m["swing_estimate_error_rms_deg"] < 0.5
    assert m["camera_latency_mean_ms"] == 0.0                   # in process: used at the tick of its exposure
