"""hitl --payload-source image: the vehicle renders its camera and serves it as MJPEG on loopback, the companion
opens it like a real camera, detects the marker and flies on it. Sim 2 with Controller C stays within 10 % max
XY error and 1 deg RMS swing of `sim --payload-source camera` (the thesis's angle camera); the marker is found
in >= 99 % of the flown frames; metrics.json reports the estimate error against the simulator's true payload
and the camera-to-controller latency. A camera that cannot be opened is refused before flight."""
from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from companion.cli import main
from sim_bridge.hitl.command import load_target, run_hitl
from sim_bridge.sim.scenario import simulate


@pytest.mark.slow
def test_hitl_sim2_controller_c_on_the_detected_marker(tmp_path):
    sc, _ = load_target("sim2")
    res, m = asyncio.run(run_hitl(sc, controller="C", status=False, plots=False, out_dir=tmp_path,
                                  payload_source="image"))
    assert res.exit_code == 0 and m["stable"]
    ref = simulate(sc, "C", payload_source="camera")
    r = ref.metrics
    assert abs(m["max_xy_error_m"] - r["max_xy_error_m"]) <= 0.10 * r["max_xy_error_m"]
    h = res.history
    swing = np.interp(ref.history["t_s"], h["t_s"], h["swing_angle_deg"])
    d = swing - ref.history["swing_angle_deg"]
    assert np.sqrt(np.mean(d * d)) <= 1.0
    assert m["camera_detection_rate"] >= 0.99 and m["camera_frames"] >= 0.95 * sc.duration_s * 50
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("camera_detection_rate", "camera_latency_mean_ms", "camera_latency_p99_ms",
                "payload_estimate_error_rms_m", "swing_estimate_error_rms_deg"):
        assert on_disk[key] is not None, key
    assert on_disk["payload_estimate_error_rms_m"] < 0.02 and on_disk["swing_estimate_error_rms_deg"] < 1.0
    assert 0.0 <= on_disk["camera_latency_mean_ms"] < 50.0      # vehicle-clock latency, lockstep


@pytest.mark.slow
def test_hitl_controller_d_flies_on_the_detected_marker():
    sc, _ = load_target("sim2")
    sc = sc.replace(duration_s=4.0)
    res, m = asyncio.run(run_hitl(sc, controller="D", status=False, plots=False, payload_source="image",
                                  estimator="kalman"))
    assert res.exit_code == 0 and m["stable"]
    assert m["camera_detection_rate"] >= 0.99 and m["camera_fallback_fraction"] < 0.01


def test_bad_camera_file_refused_before_flight(tmp_path, capsys):
    bad = tmp_path / "cam.toml"
    bad.write_text("[camera]\nfx_px = 0\n")
    assert main(["hitl", "sim2", "--payload-source", "image", "--camera-file", str(bad), "--out",
                 str(tmp_path / "o"), "--quiet", "--no-compare"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: [camera] fx_px: must be > 0" in err and "Traceback" not in err
