"""Schedule files are validated through the one configuration reader (companion.config.Reader).

Contract (docs/architecture.md: config.py is the one configuration reader): every schedule field is
read by a ``Reader`` getter, so a schedule's error reads like any other file's, with the schedule's
documented places: ``FILE: field`` at the top level, ``FILE: [shaper]: field`` / ``FILE: [limits]: field``
in a table, ``FILE: maneuver N: field`` (1-based) in the ``[[maneuver]]`` array (README.md, docs/schedule.md).
"""
from __future__ import annotations

import pytest

from companion.config import Reader
from companion.schedule import Schedule, ScheduleReader

HOP = {"start_s": 0.0, "duration_s": 6.0, "position_m": [1.0, 0.0, 0.0]}


def _error(data) -> str:
    with pytest.raises(ValueError) as info:
        Schedule.from_dict(data, source="s.toml")
    return str(info.value)


def test_the_schedule_reader_is_the_config_reader():
    assert issubclass(ScheduleReader, Reader)
    r = ScheduleReader({"shaper": {"kind": "zv"}}, "s.toml")
    assert r.where("shaper", "kind") == "s.toml: [shaper]: kind"
    assert r.where(None, "name") == "s.toml: name"
    assert r.maneuver(2, {}).where(None, "start_s") == "s.toml: maneuver 2: start_s"


@pytest.mark.parametrize("data, message", [
    ({"name": 3, "maneuver": [HOP]}, "s.toml: name: expected a string, got 3"),
    ({"shaper": {"kind": "zv", "period_s": 2.0, "adapt": "yes"}, "maneuver": [HOP]},
     "s.toml: [shaper]: adapt: expected true or false, got 'yes'"),
    ({"shaper": {"kind": "zv", "vtol": "a"}, "maneuver": [HOP]},
     "s.toml: [shaper]: vtol: expected a finite number, got 'a'"),
    ({"maneuver": [HOP, dict(HOP, start_s=7.0, position_m=[1, 2])]},
     "s.toml: maneuver 2: position_m: expected 3 finite numbers, got [1, 2]"),
    ({"maneuver": [HOP, {"start_s": 7.0, "duration_s": 1.0}]}, "s.toml: maneuver 2: position_m: missing"),
    ({"maneuver": [HOP], "limits": {"max_tilt_deg": -1}}, "s.toml: [limits]: max_tilt_deg: must be >= 0.0, got -1.0"),
])
def test_a_bad_field_is_named_by_file_place_and_field_in_the_readers_words(data, message):
    assert _error(data) == message


def test_the_typed_getters_word_a_schedule_error_as_they_word_any_file():
    """The same bad value in a schedule and in another file gets the same words after the place."""
    generic = Reader({"shaper": {"zeta": True}}, "x.toml")
    with pytest.raises(ValueError) as info:
        generic.number("shaper", "zeta")
    words = str(info.value).split("zeta: ", 1)[1]
    assert _error({"shaper": {"kind": "zv", "zeta": True}, "maneuver": [HOP]}) == f"s.toml: [shaper]: zeta: {words}"
