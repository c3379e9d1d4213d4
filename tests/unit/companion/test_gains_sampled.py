"""The second gains file (companion/data/gains_sampled.toml, beyond the thesis): Controller C sampled at PX4's
rates keeps Tables 3.3/3.4 stable with the thesis's damping times (hold compensation, eq. (3.1)-(3.4) prediction).

Table 3.2 sampled at 100 Hz diverges at l0 = 0.4 m and m_p = 0.3 kg (docs/controllers.md); with the [sampling]
table every row is stable at 100 Hz and 250 Hz (the 0.2 m row included, which the thesis's continuous C failed)
and the time to damp to +-3 deg stays within 10 % of the thesis's value (measured: within 1.2 %).
"""
import pytest

from companion.config import data_path
from companion.control.gains import ControllerGains
from sim_bridge.sim.scenario import simulate
from tools import reproduce_tables as rt

SAMPLED = str(data_path("gains_sampled.toml"))
#: (target, key) rows that Table 3.2 loses at 100 Hz, and the thesis's 0.2 m failure
HARD_ROWS = [("table3.3", 0.2), ("table3.3", 0.4), ("table3.4", 0.3), ("table3.3", 1.4)]


def _case(target, key):
    return next(c for c in rt.cases(target) if c["key"] == key and c["controller"] == "C")


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [100.0, 250.0])
@pytest.mark.parametrize("target,key", HARD_ROWS)
def test_sampled_gains_keep_c_stable_with_the_thesis_damping_times(rate_hz, target, key):
    case = _case(target, key)
    res = simulate(rt.case_scenario(case, rate_hz).replace(gains_file=SAMPLED), "C")
    assert res.metrics["stable"], res.error
    thesis = rt.thesis_value(target, key, 5, "C")
    if thesis is not None:                                  # None: the thesis's C was unstable (0.2 m)
        assert res.metrics["time_to_damp_3deg_s"] == pytest.approx(thesis, rel=0.10)


def test_table_3_2_at_100_hz_is_still_what_the_thesis_file_gives():
    """The default file has no [sampling] table: the thesis's law, sampled as it is."""
    assert ControllerGains.from_toml().hold_lead_s is None
    assert ControllerGains.from_toml(SAMPLED).hold_lead_s == pytest.approx(0.005)
    assert ControllerGains.from_toml(SAMPLED).replace(hold_lead_s=None) == ControllerGains.from_toml()


def test_sampling_table_is_validated(tmp_path):
    bad = tmp_path / "g.toml"
    bad.write_text("[sampling]\nhold_compensation = 1\n")
    with pytest.raises(ValueError, match=r"g.toml: \[sampling\] hold_compensation"):
        ControllerGains.from_toml(bad)
    bad.write_text("[sampling]\nlead_s = 0.01\n")
    with pytest.raises(ValueError, match=r"\[sampling\] lead_s: needs hold_compensation"):
        ControllerGains.from_toml(bad)
    bad.write_text("[sampling]\nhold_compensation = true\nlead = 0.01\n")
    with pytest.raises(ValueError, match="lead"):
        ControllerGains.from_toml(bad)
