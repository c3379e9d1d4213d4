"""``slungload reproduce ch2``: thesis sec. 2.3.3 residual-swing results, end to end (gantry, l = 0.5 m)."""
import json

import pytest

from companion import cli

FIGURES = ("fig2_3_prv_vs_frequency_ratio.png", "fig2_4_prv_vs_damping.png",
           "fig2_7_rest_to_rest_trajectories.png", "fig2_8_rest_to_rest_swing.png",
           "fig2_9_non_rest_to_rest_trajectories.png", "fig2_10_non_rest_to_rest_swing.png",
           "fig2_11_design_error_swing.png")

# one worker runs the whole module, so the ~13 s `reproduce ch2` fixture runs once, not once per worker
pytestmark = pytest.mark.xdist_group("reproduce_ch2")


@pytest.fixture(scope="module")
def ch2(tmp_path_factory):
    """README's ``slungload reproduce ch2 --out results/ch2``, run once (tools/check_docs.py's SKIP names this
    fixture as the command's run), its folder in a temporary directory."""
    out = tmp_path_factory.mktemp("ch2")
    rc = cli.main(["reproduce", "ch2", "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_writes_every_figure_and_a_flat_metrics_file(ch2):
    """Contract: Figs. 2.3, 2.4, 2.7-2.11 as non-empty PNGs and a flat metrics.json of finite numbers."""
    out, m = ch2
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in m.values())
    for case in ("rest_to_rest", "non_rest_to_rest", "design_error"):
        for kind in ("unshaped", "zv", "2ei"):
            assert m[f"{case}_{kind}_residual_swing_deg"] >= 0.0


def test_thesis_periods_and_insensitivity_widths(ch2):
    """Sec. 2.3.3: l = 0.5 m gives T_d = 1.4192 s; design error T_d = 1.1354 s (omega/omega_IS = 0.8);
    insensitivity widths at V_tol = 0.05 (Singhose et al.'s values, thesis Fig. 2.3)."""
    _, m = ch2
    assert m["period_s"] == pytest.approx(1.4192, abs=5e-5)
    assert m["design_error_period_s"] == 1.1354
    assert m["shaper_duration_2ei_s"] == pytest.approx(2.1288, abs=1e-4)
    want = {"zv": 0.064, "zvd": 0.287, "zvdd": 0.480, "ei": 0.399, "2ei": 0.725, "3ei": 0.964}
    for kind, w in want.items():
        assert m[f"insensitivity_width_{kind}"] == pytest.approx(w, abs=0.005), kind


def test_rest_to_rest_shaping_cuts_residual_swing_to_a_third(ch2):
    """Sec. 2.3.3, Fig. 2.8: 20 m in 5 s rest to rest, all trajectories 5 s long: ZV and 2EI leave at most
    a third of the unshaped residual swing (the thesis reports roughly a fourfold decrease)."""
    _, m = ch2
    base = m["rest_to_rest_unshaped_residual_swing_deg"]
    assert base > 5.0    # the unshaped quintic does leave the payload swinging
    for kind in ("zv", "2ei"):
        assert m[f"rest_to_rest_{kind}_residual_swing_deg"] <= base / 3.0, kind
        assert m[f"rest_to_rest_{kind}_residual_ratio"] <= 1.0 / 3.0


def test_non_rest_to_rest_shaping_cuts_residual_swing_to_a_fifth(ch2):
    """Sec. 2.3.3, Fig. 2.10: v [-3,0,0] -> [-2,3,0] m/s reaching [20,-15,0] m in 10 s: shaped residual
    swing at most a fifth of the unshaped one."""
    _, m = ch2
    base = m["non_rest_to_rest_unshaped_residual_swing_deg"]
    assert base > 1.0
    for kind in ("zv", "2ei"):
        assert m[f"non_rest_to_rest_{kind}_residual_swing_deg"] <= base / 5.0, kind


def test_two_hump_ei_is_robust_to_the_design_error(ch2):
    """Sec. 2.3.3, Fig. 2.11: shapers designed for T_d = 1.1354 s on the 0.5 m cable: the 2EI residual stays
    within 1.5x its no-error value, while ZV's grows (it is not robust, Fig. 2.3)."""
    _, m = ch2
    ei = m["design_error_2ei_residual_swing_deg"]
    assert ei <= 1.5 * m["non_rest_to_rest_2ei_residual_swing_deg"]
    assert m["design_error_zv_residual_swing_deg"] > 3.0 * m["non_rest_to_rest_zv_residual_swing_deg"]
    assert m["design_error_2ei_residual_swing_deg"] < m["design_error_zv_residual_swing_deg"]


def test_conclusions_hold_for_the_exact_pendulum_too(ch2):
    """Cross-check of the model: the exact constrained pendulum gives the same ordering (shaped residual
    below a third / a fifth of unshaped), so the results are not an artefact of the expansion in eq. (2.53)."""
    _, m = ch2
    for case, frac in (("rest_to_rest", 1 / 3), ("non_rest_to_rest", 1 / 5)):
        base = m[f"{case}_unshaped_residual_swing_exact_model_deg"]
        for kind in ("zv", "2ei"):
            assert m[f"{case}_{kind}_residual_swing_exact_model_deg"] <= frac * base, (case, kind)


def test_all_runs_last_the_same_time(ch2):
    """Sec. 2.3.3's fair comparison: shaped trajectories need higher speeds than the unshaped one because
    all of them take the same total duration."""
    _, m = ch2
    for case in ("rest_to_rest", "non_rest_to_rest"):
        assert m[f"{case}_2ei_max_speed_m_s"] > m[f"{case}_unshaped_max_speed_m_s"]
    assert m["rest_to_rest_unshaped_max_speed_m_s"] == pytest.approx(1.875 * 20.0 / 5.0, rel=1e-9)
