"""Controller gains: the dataclass defaults and the shipped file are both thesis Table 3.2 (survivors of the
mutation report, docs/testing.md: every default constant, the model_scale check, the sampling lead)."""
import pytest

from companion.control.gains import ControllerGains

#: thesis Table 3.2 (diagonals x, y, z), copied from the table itself
TABLE_3_2 = dict(osc_kp_N=(3.0, 3.0, 0.0), osc_kd_N_s=(1.0, 1.0, 0.0), k_path=1.0, k_oscil=1.0,
                 pos_kp_N_per_m=(5.5, 5.5, 16.0), pos_kd_N_s_per_m=(4.0, 4.0, 9.0),
                 pos_ki_N_per_m_s=(0.0, 0.0, 16.0), att_kr_Nm=(20.0, 20.0, 0.4),
                 att_komega_Nm_s=(0.5, 0.5, 0.2), att_ki_Nm=(1.0, 1.0, 0.0), att_c2_per_s=(4.0, 4.0, 0.0))


@pytest.mark.parametrize("gains", [ControllerGains(), ControllerGains.from_toml(None), ControllerGains.from_dict({})],
                         ids=["defaults", "shipped-file", "empty-file"])
def test_defaults_and_shipped_file_are_table_3_2(gains):
    for name, want in TABLE_3_2.items():
        assert getattr(gains, name) == want, name
    assert gains.model_scale == 0.9 and gains.hold_lead_s is None      # sec. 3.4.3; thesis law unchanged


def test_model_scale_must_be_positive_and_hold_lead_defaults_to_5_ms():
    with pytest.raises(ValueError, match="model_scale"):
        ControllerGains.from_dict({"model": {"model_scale": 0.0}})
    assert ControllerGains.from_dict({"model": {"model_scale": 1e-3}}).model_scale == 1e-3
    assert ControllerGains.from_dict({"sampling": {"hold_compensation": True}}).hold_lead_s == 0.005
    assert ControllerGains.from_dict({"sampling": {"hold_compensation": True, "lead_s": 0.0}}).hold_lead_s == 0.0
