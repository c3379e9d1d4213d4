"""Tables 3.3 and 3.4 of thesis sec. 3.4.4: the 1 m / 0.4 kg rows and Controller C's instability at 0.2 m.

The thesis states its cable-length and mass sweeps are reproducible from Tables 3.1 and 3.2;
with the control law at 1 kHz (the thesis evaluated it inside ode15s) every entry is within 5%.
"""
import pytest

from tools.reproduce_tables import METRICS, cases, run_case, thesis_value


def _case(target, key, controller):
    return next(c for c in cases(target) if c["key"] == key and c["controller"] == controller)


@pytest.mark.slow
@pytest.mark.parametrize("target,key", [("table3.3", 1.0), ("table3.4", 0.4)])
@pytest.mark.parametrize("controller", ["A", "C"])
def test_row_within_5_percent(target, key, controller):
    """Table 3.3 row l0 = 1 m (v = sqrt(2 g l0)) and Table 3.4 row m_p = 0.4 kg (0.5 m_p v^2 = 5 J):
    max swing, max x displacement and time to damp to +-3 deg within 5% of the thesis."""
    r = run_case(_case(target, key, controller))
    assert r["stable"]
    for name, _, _, idx in METRICS:
        th = thesis_value(target, key, idx, controller)
        assert r[name] == pytest.approx(th, rel=0.05), (name, r[name], th)


@pytest.mark.slow
def test_controller_c_unstable_at_0_2_m():
    """Sec. 3.4.4: Controller C is unstable for a 0.2 m cable (all motors saturate); A is not."""
    rc = run_case(_case("table3.3", 0.2, "C"))
    assert not rc["stable"]
    assert rc["motor_saturation_fraction"] > 0.5
    ra = run_case(_case("table3.3", 0.2, "A"))
    assert ra["stable"]
    assert ra["time_to_damp_3deg_s"] == pytest.approx(4.94, rel=0.05)
