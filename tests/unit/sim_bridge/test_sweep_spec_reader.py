"""The sweep spec's validation goes through companion.config.Reader: every refusal reads
``FILE: [section] field: message`` (companion/config.py), wherever the bad value sits: a top-level key, a
grid axis, one element of a grid list, a distribution's field, a value of a choice distribution, a Monte
Carlo draw. No simulation runs here."""
from __future__ import annotations

import pytest

from companion.config import Reader
from sim_bridge.sweep.spec import AXES, parse_spec

B = {"name": "x", "base": "sim1"}


def _uniform(low, high, **extra):
    return {"dist": "uniform", "low": low, "high": high, **extra}


REFUSED = [
    ({**B, "speed": 1}, "S.toml: speed: unknown key; known: base, duration_s, grid, name, random"),
    ({"name": "", "base": "sim1"}, "S.toml: name: missing or not a non-empty string"),
    ({**B, "duration_s": -1}, "S.toml: duration_s: must be > 0, got -1"),
    ({**B, "grid": 3}, "S.toml: [grid]: must be a table"),
    ({**B, "grid": {"cable_length_m": -1.0}}, "S.toml: [grid] cable_length_m: must be > 0, got -1.0"),
    ({**B, "grid": {"cable_length_m": [0.5, -1.0]}}, "S.toml: [grid] cable_length_m[1]: must be > 0, got -1.0"),
    ({**B, "grid": {"cable_length_m": [-1.0]}}, "S.toml: [grid] cable_length_m: must be > 0, got -1.0"),
    ({**B, "grid": {"noise_seed": [1, 2.5]}}, "S.toml: [grid] noise_seed[1]: expected an integer, got 2.5"),
    ({**B, "grid": {"noise": ["yes"]}}, "S.toml: [grid] noise: expected true or false, got 'yes'"),
    ({**B, "grid": {"physics_dt_s": [0.001, 0.01]}}, "S.toml: [grid] physics_dt_s[1]: must be <= 0.0029, got 0.01"),
    ({**B, "grid": {"initial_swing_velocity_m_s": "sqrt(2 * h)"}},
     "S.toml: [grid] initial_swing_velocity_m_s: unknown name 'h'"),
    ({**B, "random": {"samples": 1.5}}, "S.toml: [random] samples: expected an integer, got 1.5"),
    ({**B, "random": {"samples": -1}}, "S.toml: [random] samples: must be an integer >= 0, got -1"),
    ({**B, "random": {"samples": 2, "payload_mass_kg": {"dist": "normal", "mean": 0.4}}},
     "S.toml: [random] payload_mass_kg: std: missing"),
    ({**B, "random": {"samples": 2, "payload_mass_kg": _uniform("a", 0.6)}},
     "S.toml: [random] payload_mass_kg: low: expected a finite number, got 'a'"),
    ({**B, "random": {"samples": 2, "payload_mass_kg": _uniform(0.3, 0.6, mean=1.0)}},
     "S.toml: [random] payload_mass_kg: mean: unknown key for dist = 'uniform'; expected low, high"),
    ({**B, "random": {"samples": 2, "payload_mass_kg": _uniform(-1.0, 0.3)}},
     "S.toml: [random] payload_mass_kg: low: must be > 0, got -1.0"),
    ({**B, "random": {"samples": 2, "noise_seed": {"dist": "randint", "low": 1.5, "high": 3}}},
     "S.toml: [random] noise_seed: low, high: expected integers"),
    ({**B, "random": {"samples": 2, "controller": {"dist": "choice", "values": ["A", "Z"]}}},
     "S.toml: [random] controller: values[1]: expected one of A, B, C, D, E, got 'Z'"),
    ({**B, "random": {"samples": 200, "payload_mass_kg": {"dist": "normal", "mean": 0.1, "std": 0.2}}},
     "S.toml: [random] payload_mass_kg: draw "),
    ({**B, "grid": {"wind_speed_m_s": [0.0, 3.0]}},
     "S.toml: [grid] payload_drag_coefficient_N_s2_m2: wind acts on the payload through its drag"),
]


@pytest.mark.parametrize("data,message", REFUSED, ids=[m[8:48] for _, m in REFUSED])
def test_every_refusal_names_file_section_and_field(data, message):
    with pytest.raises(ValueError) as exc:
        parse_spec(data, source="S.toml")
    assert str(exc.value).startswith(message), str(exc.value)


def test_an_axis_reads_its_value_from_a_reader():
    """Axis.check reads ``[section] key`` of a Reader: choices case-insensitive, numbers typed, errors located."""
    r = Reader({"grid": {"controller": " c ", "noise_seed": 7, "cable_length_m": 0}}, "f.toml")
    assert AXES["controller"].check(r, "grid", "controller") == "C"
    assert AXES["noise_seed"].check(r, "grid", "noise_seed") == 7
    with pytest.raises(ValueError, match=r"^f\.toml: \[grid\] cable_length_m: must be > 0, got 0$"):
        AXES["cable_length_m"].check(r, "grid", "cable_length_m")
    with pytest.raises(ValueError, match=r"^f\.toml: \[grid\] payload_mass_kg: missing$"):
        AXES["payload_mass_kg"].check(r, "grid", "payload_mass_kg")
    assert AXES["payload_mass_kg"].check_value("f.toml", "grid", "payload_mass_kg[0]", 1) == 1.0
    with pytest.raises(ValueError, match=r"^f\.toml: \[random\] quad_mass_kg: draw 3: must be > 0, got -2$"):
        AXES["quad_mass_kg"].check_value("f.toml", "random", "quad_mass_kg: draw 3", -2)
