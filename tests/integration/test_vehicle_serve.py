"""``slungload serve`` argument handling: PX4 SITL defaults (udp 14540 from 14580, GCS 14550 from 18570)."""
import argparse

import pytest

from sim_bridge.vehicle import command as serve_cmd
from sim_bridge.vehicle.vehicle import DEFAULT_GCS_URL, DEFAULT_OFFBOARD_URL


def _args(*argv):
    p = argparse.ArgumentParser()
    serve_cmd.add_arguments(p)
    return p.parse_args(list(argv))


def test_defaults_are_px4_sitl_links():
    """No options: the two PX4 SITL links, 10 m, real time, no signing (sec. 5.1 start from hover)."""
    vehicle, cfg = serve_cmd.build(_args())
    assert cfg.links == (DEFAULT_OFFBOARD_URL, DEFAULT_GCS_URL)
    assert DEFAULT_OFFBOARD_URL == "udpout://127.0.0.1:14540?local_port=14580"
    assert DEFAULT_GCS_URL == "udpout://127.0.0.1:14550?local_port=18570"
    assert cfg.altitude_m == 10.0 and cfg.speed == 1.0 and cfg.signing_key is None
    assert vehicle.payload_mass_kg == pytest.approx(0.4)     # Table 3.1


def test_options_map_to_the_config():
    """--listen replaces the 14540 link, --no-gcs drops 14550, payload/cable/params/key are applied."""
    key = "ab" * 32
    vehicle, cfg = serve_cmd.build(_args("--listen", "udpin://0.0.0.0:14560", "--no-gcs", "--speed", "3",
                                         "--payload-mass", "0.3", "--cable-length", "0.5",
                                         "--param", "COM_OF_LOSS_T=0.5", "--signing-key", key,
                                         "--swing", "4", "0", "0", "--velocity", "6", "0", "0",
                                         "--start-on-offboard"))
    assert cfg.links == ("udpin://0.0.0.0:14560",)
    assert cfg.speed == 3.0 and cfg.params == {"COM_OF_LOSS_T": 0.5}
    assert cfg.signing_key == bytes.fromhex(key)
    assert cfg.payload_relative_velocity_m_s == (4.0, 0.0, 0.0)
    assert cfg.quad_velocity_m_s == (6.0, 0.0, 0.0) and cfg.initial_state_on_offboard
    assert vehicle.payload_mass_kg == 0.3 and vehicle.cables[0].unstretched_length_m == 0.5


@pytest.mark.parametrize("argv", [("--listen", "udpout://1.2.3.4:5"), ("--connect", "udpin://0.0.0.0:5"),
                                  ("--param", "COM_OF_LOSS_T"), ("--signing-key", "xyz"),
                                  ("--payload-mass", "-1"), ("--listen", "bogus"),
                                  ("--swing", "-1000", "0", "0"), ("--velocity", "0", "0", "1e9"),
                                  ("--ready-delay-s", "-1")])
def test_bad_options_raise_value_error(argv):
    """Bad input is a ValueError naming the option, never a traceback later."""
    with pytest.raises(ValueError):
        serve_cmd.build(_args(*argv))
