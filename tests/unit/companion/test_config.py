"""The one configuration reader (companion.config): one error style for every TOML file."""
import pytest

from companion.config import Reader, data_path
from companion.control.gains import ControllerGains
from companion.control.mpc import MPCSettings
from sim_bridge.plant.config import PlantConfig
from sim_bridge.sim.scenario import Scenario


def test_data_path_finds_the_shipped_files():
    for name in ("pelican.toml", "gains_table3_2.toml", "mpc_weights.toml", "example_schedule.toml"):
        assert data_path(name).is_file()
    assert data_path("sim2.toml", "sim_bridge", "scenarios").is_file()


def test_reader_errors_read_file_section_field_message():
    r = Reader({"a": {"x": "s", "v": [1, 2]}, "top": True}, "f.toml")
    with pytest.raises(ValueError, match=r"^f\.toml: \[a\] x: expected a finite number, got 's'$"):
        r.number("a", "x")
    with pytest.raises(ValueError, match=r"^f\.toml: \[a\] v: expected 3 finite numbers"):
        r.vec3("a", "v")
    with pytest.raises(ValueError, match=r"^f\.toml: \[a\] y: missing$"):
        r.number("a", "y")
    with pytest.raises(ValueError, match=r"^f\.toml: top: expected an integer"):
        r.integer(None, "top")
    with pytest.raises(ValueError, match=r"^f\.toml: \[a\]: unknown key\(s\) \['v'\]"):
        r.section("a", {"x"})
    assert r.number("a", "z", 2.5) == 2.5


@pytest.mark.parametrize("text, match", [
    ("[position]\nkp_N_per_m = [1, 2]\n", r"g\.toml: \[position\] kp_N_per_m: expected 3 finite numbers"),
    ("[model]\nmodel_scale = 0\n", r"g\.toml: \[model\] model_scale: must be > 0"),
    ("[position]\nkp = 1\n", r"g\.toml: \[position\]: unknown key"),
])
def test_gains_file_errors(tmp_path, text, match):
    p = tmp_path / "g.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        ControllerGains.from_toml(p)


def test_mpc_and_plant_and_scenario_errors_name_the_field(tmp_path):
    src = data_path("mpc_weights.toml").read_text()
    p = tmp_path / "w.toml"
    p.write_text(src.replace("control_steps = 3", "control_steps = 30"))
    with pytest.raises(ValueError, match=r"w\.toml: \[horizon\] control_steps: M must be"):
        MPCSettings.from_toml(p)
    with pytest.raises(ValueError, match=r"s\.toml: \[plant\] physics_dt_s: must be a finite number > 0"):
        PlantConfig.from_dict({"physics_dt_s": -1.0}, source="s.toml")
    s = tmp_path / "s.toml"
    s.write_text("[plant]\nintegrator = 'euler'\n")
    with pytest.raises(ValueError, match=r"s\.toml: \[plant\] integrator: expected one of"):
        Scenario.from_toml(s)
    s.write_text("[noise]\nseed = -1\n")
    with pytest.raises(ValueError, match=r"s\.toml: \[noise\] seed: must be an integer >= 0"):
        Scenario.from_toml(s)


def test_a_file_level_error_names_the_file_once_and_is_a_slungload_error():
    from companion.config import ConfigError, Reader
    from companion.errors import SlungloadError
    r = Reader({"a": 1}, "spec.toml")
    e = r.error(None, None, "too many cases")
    assert str(e) == "spec.toml: too many cases" and isinstance(e, ConfigError)
    assert isinstance(e, ValueError) and isinstance(e, SlungloadError)
    assert str(r.error("grid", "speed_m_s", "must be > 0")) == "spec.toml: [grid] speed_m_s: must be > 0"
    assert str(r.error(None, "seed", "bad")) == "spec.toml: seed: bad"
