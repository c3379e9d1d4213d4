"""Tables 3.3 and 3.4 of thesis sec. 3.4.4: the 1 m / 0.4 kg rows and Controller C's instability at 0.2 m.

The thesis evaluated its control law inside ode15s (continuous time). A sampled controller
converges to it as its rate rises; at the sweep's default rate (TABLE_RATE_HZ = 400 Hz, the
lowest rate tried that reproduces both tables within 5 %) every entry is within 5 %; the
1 m and 0.4 kg rows checked here are within 0.32 % (tested at 1 %).
"""
import pytest

from tools.reproduce_tables import METRICS, TABLE_RATE_HZ, cases, run_case, thesis_value


def _case(target, key, controller):
    return next(c for c in cases(target) if c["key"] == key and c["controller"] == controller)


@pytest.mark.slow
@pytest.mark.parametrize("target,key", [("table3.3", 1.0), ("table3.4", 0.4)])
@pytest.mark.parametrize("controller", ["A", "C"])
def test_row_within_1_percent(target, key, controller):
    """Table 3.3 row l0 = 1 m (v = sqrt(2 g l0)) and Table 3.4 row m_p = 0.4 kg (0.5 m_p v^2 = 5 J):
    max swing, max x displacement and time to damp to +-3 deg within 1 % of the thesis (measured:
    at most 0.32 %, C's 0.633 m against 0.635 m; the thesis prints 2-4 digits)."""
    r = run_case(_case(target, key, controller))
    assert r["stable"]
    for name, _, _, idx in METRICS:
        th = thesis_value(target, key, idx, controller)
        assert r[name] == pytest.approx(th, rel=0.01), (name, r[name], th)


@pytest.mark.slow
def test_controller_c_unstable_at_0_2_m():
    """Sec. 3.4.4: Controller C is unstable for a 0.2 m cable (all motors saturate); A is not."""
    rc = run_case(_case("table3.3", 0.2, "C"))
    assert not rc["stable"]
    assert rc["motor_saturation_fraction"] > 0.5
    ra = run_case(_case("table3.3", 0.2, "A"))
    assert ra["stable"]
    assert ra["time_to_damp_3deg_s"] == pytest.approx(4.94, rel=0.05)


@pytest.mark.slow
def test_rate_dependence_of_controller_c_at_0_4_m():
    """Table 3.3, l0 = 0.4 m, Controller C (the most rate-sensitive stable entry): at the default rate
    it is stable and within 5 % of the thesis; with a 100 Hz zero-order hold it is not stable - the
    sampling removes damping from the hover attitude mode (zeta 0.084 -> 0.049, docs/controllers.md),
    which the large initial swing then destabilises. Not an implementation defect: the no-delay and
    sampled-PID tests pin the loop timing and the discrete attitude law."""
    case = _case("table3.3", 0.4, "C")
    r = run_case(case)
    assert TABLE_RATE_HZ == 400.0 and r["stable"]
    for name, _, _, idx in METRICS:
        th = thesis_value("table3.3", 0.4, idx, "C")
        assert r[name] == pytest.approx(th, rel=0.05), (name, r[name], th)
    assert not run_case(case, rate_hz=100.0)["stable"]
