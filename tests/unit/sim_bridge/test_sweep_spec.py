"""Sweep specs (sim_bridge/sweep/spec.py): expansion, draws, stable ids, case inputs, bad specs refused.

No simulation runs here; the Dask engine is tested in test_sweep_dask.py and test_sweep_resume.py.
"""
import textwrap

import pytest

from companion.cli import main
from sim_bridge.sweep.spec import AXES, SweepSpec, case_inputs, load_spec, parse_spec


def _write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_grid_is_the_cartesian_product_in_file_order(tmp_path):
    spec = load_spec(_write(tmp_path, """
        name = "g"
        base = "sim1"
        [grid]
        cable_length_m = [0.6, 1.0, 1.4]
        controller = ["A", "C"]
        """))
    cs = spec.cases()
    assert [(c.params["cable_length_m"], c.params["controller"]) for c in cs] == [
        (0.6, "A"), (0.6, "C"), (1.0, "A"), (1.0, "C"), (1.4, "A"), (1.4, "C")]
    assert [c.index for c in cs] == list(range(6)) and len({c.case_id for c in cs}) == 6
    assert spec.duration_s == 15.0                      # sim1's own duration when not overridden


def test_random_draws_are_seeded_common_and_in_range(tmp_path):
    text = """
        name = "mc"
        base = "sim1"
        duration_s = 2.0
        [grid]
        controller = ["A", "C"]
        [random]
        samples = 5
        seed = 7
        payload_mass_kg = { dist = "uniform", low = 0.3, high = 0.6 }
        noise_seed = { dist = "randint", low = 0, high = 1000 }
        wind_direction_deg = { dist = "normal", mean = 90.0, std = 10.0 }
        """
    a = load_spec(_write(tmp_path, text)).cases()
    b = load_spec(_write(tmp_path, text, "copy.toml")).cases()
    assert len(a) == 10
    assert [c.case_id for c in a] == [c.case_id for c in b]       # same spec, same ids wherever it lies
    assert all(0.3 <= c.params["payload_mass_kg"] <= 0.6 for c in a)
    assert all(isinstance(c.params["noise_seed"], int) for c in a)
    # common random numbers: draw i is the same at every grid point
    for i in range(5):
        assert a[i].params["payload_mass_kg"] == a[5 + i].params["payload_mass_kg"]
        assert a[i].draw == a[5 + i].draw == i
    assert len({c.params["payload_mass_kg"] for c in a}) == 5
    c = load_spec(_write(tmp_path, text.replace("seed = 7", "seed = 8"), "s8.toml")).cases()
    assert c[0].params["payload_mass_kg"] != a[0].params["payload_mass_kg"]
    assert a[0].case_id != c[0].case_id


def test_case_id_depends_on_duration_and_base_content(tmp_path):
    base = "name = \"h\"\nbase = \"sim1\"\n[grid]\ncontroller = [\"A\"]\n"
    ids = [load_spec(_write(tmp_path, base + extra, f"{i}.toml")).cases()[0].case_id
           for i, extra in enumerate(("", "", "[random]\nsamples = 0\n"))]
    assert ids[0] == ids[1] == ids[2]
    other = load_spec(_write(tmp_path, base.replace("[grid]", "duration_s = 3.0\n[grid]"), "d.toml"))
    assert other.cases()[0].case_id != ids[0]
    sc = tmp_path / "mysim.toml"
    sc.write_text("name = \"mine\"\nduration_s = 15.0\n[vehicle]\ngravity_m_s2 = 9.81\n")
    mine = load_spec(_write(tmp_path, base.replace("sim1", "mysim.toml"), "m.toml"))
    assert mine.cases()[0].case_id != ids[0]


def test_table_3_3_swing_velocity_rule():
    """Sec. 3.4.4, Table 3.3: 0.5 v^2 = g l0, v = 4.427 m/s for l0 = 1 m (g = 9.8, sim1's vehicle)."""
    spec = load_spec("table3_3")
    v = {c.params["cable_length_m"]: c.params["initial_swing_velocity_m_s"] for c in spec.cases()}
    assert v[1.0] == pytest.approx(4.427, abs=5e-4)
    assert v[0.2] == pytest.approx(1.98, abs=5e-3)
    spec4 = load_spec("table3_4")
    v4 = {c.params["payload_mass_kg"]: c.params["initial_swing_velocity_m_s"] for c in spec4.cases()}
    assert 0.5 * 0.4 * v4[0.4] ** 2 == pytest.approx(5.0)        # 0.5 m_p v^2 = 5 J


@pytest.mark.parametrize("name,target", [("table3_3", "table3.3"), ("table3_4", "table3.4")])
def test_shipped_table_specs_fly_todays_table_scenarios(name, target):
    """The shipped specs give simulate exactly the scenarios of tools/reproduce_tables.py (so the same numbers)."""
    from tools.reproduce_tables import case_scenario, cases

    spec = load_spec(name)
    ref = cases(target)
    assert spec.n_cases == len(ref)
    key = "cable_length_m" if target == "table3.3" else "payload_mass_kg"
    for c in spec.cases():
        sc, controller, kw = case_inputs(spec.base_scenario, c.params)
        r = next(x for x in ref if x["key"] == c.params[key] and x["controller"] == controller)
        assert kw == {}
        assert sc.replace(name="n", source="s") == case_scenario(r).replace(name="n", source="s")


def test_case_inputs_td_error_wind_and_gains():
    from companion.control.gains import ControllerGains
    from companion.pendulum import point_mass_length

    spec = parse_spec({"name": "x", "base": "sim2", "grid": {
        "td_error_factor": 1.2, "shaper": "zv", "wind_speed_m_s": 4.0, "wind_direction_deg": 90.0,
        "payload_drag_coefficient_N_s2_m2": 0.05, "gains_scale": 2.0, "attitude_gains_scale": 0.5,
        "initial_swing_velocity_m_s": 1.5, "initial_swing_direction_deg": 90.0}})
    [case] = spec.cases()
    sc, controller, kw = case_inputs(spec.base_scenario, case.params)
    veh = sc.vehicle()
    td = 1.2 * veh.swing_period_s                     # sec. 3.3.1.1: shaper and prediction share T_d
    assert sc.schedule.shaper.kind == "zv" and sc.schedule.shaper.period_s == pytest.approx(td)
    assert kw["controller_options"]["swing_period_s"] == pytest.approx(td)
    assert kw["controller_options"]["pendulum_length_m"] == pytest.approx(point_mass_length(td, veh.gravity_m_s2))
    w = sc.plant_config().wind_velocity_m_s           # from the east (90 deg) blows toward the west
    assert w == pytest.approx((0.0, -4.0, 0.0), abs=1e-12)
    g0, g1 = ControllerGains(), sc.gains_file
    assert g1.pos_kp_N_per_m == pytest.approx(tuple(2 * v for v in g0.pos_kp_N_per_m))
    assert g1.att_kr_Nm == pytest.approx(g0.att_kr_Nm)           # 2 x 0.5
    assert g1.k_path == g0.k_path and g1.att_c2_per_s == g0.att_c2_per_s
    assert sc.payload_relative_velocity_m_s == pytest.approx((0.0, 1.5, 0.0), abs=1e-12)
    assert controller == "C"


def test_every_axis_is_applied():
    """Each axis of AXES changes the inputs of simulate (no parameter silently ignored)."""
    values = {"controller": "A", "shaper": "zv", "noise": False, "noise_seed": 9, "payload_source": "camera",
              "initial_swing_velocity_m_s": 1.0, "physics_dt_s": 0.0005, "wind_gust_m_s": 1.0,
              "wind_speed_m_s": 2.0, "payload_drag_coefficient_N_s2_m2": 0.1, "attitude_rate_hz": 200.0}
    for name, axis in AXES.items():
        # sim1 starts with a swing to turn; sim2 flies a shaped maneuver
        base = parse_spec({"name": "b", "base": "sim1" if name == "initial_swing_direction_deg" else "sim2"})
        ref = case_inputs(base.base_scenario, {"controller": "C"})
        v = values.get(name, 1.3 if axis.kind == "float" else 3)
        params = {"controller": "C", name: v}
        if name.startswith("wind"):
            params["payload_drag_coefficient_N_s2_m2"] = 0.1
        out = case_inputs(base.base_scenario, params)
        assert out != ref, name


BAD = [
    ("name = 'x'\nbase = 'sim1'\n[grid]\ncable_len = [1.0]\n", "[grid] cable_len: unknown axis"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ncable_length_m = [0.5, -1.0]\n", "[grid] cable_length_m[1]: must be > 0"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ncontroller = ['A', 'Z']\n", "[grid] controller[1]: expected one of A, B"),
    ("name = 'x'\n[grid]\ncontroller = ['A']\n", "base: missing"),
    ("name = 'x'\nbase = 'sim9'\n", "base: 'sim9' is neither a built-in scenario"),
    ("base = 'sim1'\n", "name: missing"),
    ("name = 'x'\nbase = 'sim1'\nspeed = 3\n", "speed: unknown key"),
    ("name = 'x'\nbase = 'sim1'\nduration_s = -1\n", "duration_s: must be > 0"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ncontroller = []\n", "[grid] controller: empty list"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ncontroller = ['A', 'A']\n", "[grid] controller: repeated value"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 3\npayload_mass_kg = { dist = 'beta', low = 0.1 }\n",
     "[random] payload_mass_kg: dist: expected one of uniform"),
    ("name = 'x'\nbase = 'sim1'\n[random]\npayload_mass_kg = { dist = 'uniform', low = 0.3, high = 0.6 }\n",
     "[random] samples: must be > 0"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 1.5\n", "[random] samples: expected an integer"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 2\npayload_mass_kg = { dist = 'uniform', low = 0.6, high = 0.3 }\n",
     "[random] payload_mass_kg: high: must be > low"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 2\npayload_mass_kg = { dist = 'uniform', low = -1.0, high = 0.3 }\n",
     "[random] payload_mass_kg: low: must be > 0"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 2\nnoise_seed = { dist = 'uniform', low = 1, high = 3 }\n",
     "[random] noise_seed: dist: 'uniform' does not fit this axis; use randint"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 2\npayload_mass_kg = { dist = 'normal', mean = 0.4 }\n",
     "[random] payload_mass_kg: std: missing"),
    ("name = 'x'\nbase = 'sim1'\n[random]\nsamples = 200\npayload_mass_kg = { dist = 'normal', mean = 0.1, std = 0.2 }\n",
     "[random] payload_mass_kg: draw"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\npayload_mass_kg = [0.4]\n[random]\nsamples = 2\n"
     "payload_mass_kg = { dist = 'uniform', low = 0.3, high = 0.6 }\n", "[random] payload_mass_kg: also a [grid] axis"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\nshaper = ['zv', '2ei']\n", "[grid] shaper: the base scenario 'sim1' flies no"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\nwind_speed_m_s = [0.0, 3.0]\n", "payload_drag_coefficient_N_s2_m2: wind"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ninitial_swing_velocity_m_s = 'sqrt(2 * h)'\n",
     "[grid] initial_swing_velocity_m_s: unknown name 'h'"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ninitial_swing_velocity_m_s = '__import__(\"os\")'\n",
     "[grid] initial_swing_velocity_m_s: unsupported expression"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\ninitial_swing_velocity_m_s = 'sqrt(g - 20)'\n",
     "initial_swing_velocity_m_s: 'sqrt(g - 20)': math domain error"),
    ("name = 'x'\nbase = 'sim1'\n[grid\n", "not valid TOML"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\nnoise = [1, 0]\n", "[grid] noise[0]: expected true or false"),
    ("name = 'x'\nbase = 'sim1'\n[grid]\nphysics_dt_s = 0.01\n", "[grid] physics_dt_s: must be <= 0.0029"),
]


@pytest.mark.parametrize("text,message", BAD, ids=[m.split(":")[0][:30] for _, m in BAD])
def test_bad_spec_refused_with_one_line_and_nothing_written(tmp_path, capsys, text, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"slungload sweep: {spec}: "), err
    assert message in err, err
    assert "\n" not in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("argv,message", [
    (["--workers", "0"], "--workers: must be >= 1"),
    (["--scheduler", "localhost:8786"], "--scheduler: expected tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers applies to the embedded cluster"),
    (["--heatmap", "cable_length_m,wind_speed_m_s"], "--heatmap cable_length_m,wind_speed_m_s: expected two"),
])
def test_bad_arguments_refused(tmp_path, capsys, argv, message):
    assert main(["sweep", "table3_3", "--out", str(tmp_path / "o"), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_missing_spec_file(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "nope.toml: cannot read sweep spec" in err and "table3_3" in err


S = {"name": "x", "base": "sim1"}


def _grid(**axes):
    return parse_spec({**S, "grid": axes}, source="S.toml")


def _drawn(samples=8, base="sim1", **axes):
    return parse_spec({"name": "x", "base": base, "random": {"samples": samples, "seed": 3, **axes}}, source="S.toml")


def _refused(data, message):
    with pytest.raises(ValueError) as exc:
        parse_spec(data, source="S.toml")
    assert message in str(exc.value), str(exc.value)


# -- every number axis on its documented bounds: "> 0" open, ">= 0" closed, physics_dt_s <= 2.9 ms ---------
#: axes that must be > 0 (a value just above 0 is admissible); physics_dt_s also has an upper bound
POSITIVE = ("cable_length_m", "payload_mass_kg", "quad_mass_kg", "td_error_factor", "wind_gust_period_s",
            "gains_scale", "oscillation_gains_scale", "position_gains_scale", "attitude_gains_scale", "model_scale",
            "controller_rate_hz", "attitude_rate_hz", "record_rate_hz", "physics_dt_s")
#: axes that must be >= 0 (0 itself is admissible)
NONNEGATIVE = ("noise_sigma_position_m", "noise_sigma_velocity_m_s", "wind_speed_m_s", "wind_gust_m_s",
               "payload_drag_coefficient_N_s2_m2")


@pytest.mark.parametrize("axis", POSITIVE)
def test_positive_axes_refuse_zero_and_accept_just_above_it(axis):
    small = 1e-4 if axis == "physics_dt_s" else 0.01
    assert _grid(**{axis: [small, 2 * small]}).grid[axis] == (small, 2 * small)
    _refused({**S, "grid": {axis: [small, 0.0]}}, f"[grid] {axis}[1]: must be > 0, got 0.0")
    _refused({**S, "grid": {axis: -small}}, f"[grid] {axis}: must be > 0")
    # the same bounds hold for a distribution's bounds
    _refused({**S, "random": {"samples": 2, axis: {"dist": "uniform", "low": 0.0, "high": small}}},
             f"[random] {axis}: low: must be > 0, got 0.0")
    spec = _drawn(**{axis: {"dist": "uniform", "low": small, "high": 2 * small}})
    assert all(small <= c.params[axis] <= 2 * small for c in spec.cases())


@pytest.mark.parametrize("axis", NONNEGATIVE)
def test_nonnegative_axes_accept_zero_and_refuse_below_it(axis):
    extra = {} if axis == "payload_drag_coefficient_N_s2_m2" else {"payload_drag_coefficient_N_s2_m2": 0.1}
    assert _grid(**{axis: [0.0, 0.01]}, **extra).grid[axis] == (0.0, 0.01)
    _refused({**S, "grid": {axis: [0.0, -0.01]}}, f"[grid] {axis}[1]: must be >= 0, got -0.01")
    spec = parse_spec({**S, "grid": extra, "random": {"samples": 6, axis: {"dist": "uniform", "low": 0.0,
                                                                          "high": 0.01}}})
    assert all(0.0 <= c.params[axis] <= 0.01 for c in spec.cases())
    _refused({**S, "random": {"samples": 2, axis: {"dist": "uniform", "low": -0.01, "high": 0.01}}},
             f"[random] {axis}: low: must be >= 0, got -0.01")


def test_physics_step_upper_bound_is_inclusive_for_values_and_distributions():
    assert _grid(physics_dt_s=[0.001, 0.0029]).grid["physics_dt_s"] == (0.001, 0.0029)
    _refused({**S, "grid": {"physics_dt_s": 0.00291}}, "[grid] physics_dt_s: must be <= 0.0029, got 0.00291")
    spec = _drawn(physics_dt_s={"dist": "uniform", "low": 0.002, "high": 0.0029})
    assert all(0.002 <= c.params["physics_dt_s"] <= 0.0029 for c in spec.cases())
    _refused({**S, "random": {"samples": 2, "physics_dt_s": {"dist": "uniform", "low": 0.002, "high": 0.003}}},
             "[random] physics_dt_s: high: must be <= 0.0029, got 0.003")


def test_unbounded_axes_take_any_sign():
    spec = _grid(wind_direction_deg=[-90.0, 0.0, 400.0], initial_swing_direction_deg=-45.0)
    assert spec.grid["wind_direction_deg"] == (-90.0, 0.0, 400.0)


def test_noise_seed_is_a_nonnegative_integer():
    assert _grid(noise_seed=[0, 5]).grid["noise_seed"] == (0, 5)
    _refused({**S, "grid": {"noise_seed": [0, -1]}}, "[grid] noise_seed[1]: must be >= 0, got -1")
    _refused({**S, "random": {"samples": 2, "noise_seed": {"dist": "randint", "low": -1, "high": 3}}},
             "[random] noise_seed: low: must be >= 0, got -1")


# -- the distributions ---------------------------------------------------------------------------------
#: a second drawn axis, so that repeated draws of a few-valued axis are distinct cases
MASS = {"dist": "uniform", "low": 0.3, "high": 0.6}


def test_randint_includes_both_bounds():
    """docs/sweep.md: randint's ``low``, ``high`` are inclusive."""
    spec = _drawn(samples=40, noise_seed={"dist": "randint", "low": 3, "high": 4}, payload_mass_kg=MASS)
    seeds = [c.params["noise_seed"] for c in spec.cases()]
    assert set(seeds) == {3, 4} and all(type(s) is int for s in seeds)
    _refused({**S, "random": {"samples": 2, "noise_seed": {"dist": "randint", "low": 3, "high": 3}}},
             "[random] noise_seed: high: must be > low (3), got 3")


def test_uniform_needs_low_below_high():
    _refused({**S, "random": {"samples": 2, "payload_mass_kg": {"dist": "uniform", "low": 0.5, "high": 0.5}}},
             "[random] payload_mass_kg: high: must be > low (0.5), got 0.5")


def test_loguniform_draws_stay_in_range_and_need_a_positive_low():
    spec = _drawn(samples=20, payload_mass_kg={"dist": "loguniform", "low": 0.1, "high": 10.0})
    m = [c.params["payload_mass_kg"] for c in spec.cases()]
    assert all(0.1 <= v <= 10.0 for v in m) and len(set(m)) == 20
    assert min(m) < 1.0 < max(m)                      # log-spread over two decades
    # low = 0 is admissible for the axis (>= 0) but not for a log scale
    _refused({**S, "random": {"samples": 2, "wind_speed_m_s": {"dist": "loguniform", "low": 0.0, "high": 3.0}}},
             "[random] wind_speed_m_s: low: must be > 0 for loguniform, got 0")
    # uniform has no such rule: low = 0 on a >= 0 axis is fine
    spec = parse_spec({**S, "grid": {"payload_drag_coefficient_N_s2_m2": 0.1},
                       "random": {"samples": 4, "wind_speed_m_s": {"dist": "uniform", "low": 0.0, "high": 3.0}}})
    assert all(0.0 <= c.params["wind_speed_m_s"] <= 3.0 for c in spec.cases())


def test_normal_std_zero_is_the_mean_and_negative_std_refused():
    spec = _drawn(samples=3, wind_direction_deg={"dist": "normal", "mean": 45.0, "std": 0.0}, payload_mass_kg=MASS)
    assert [c.params["wind_direction_deg"] for c in spec.cases()] == [45.0] * 3
    spec = _drawn(samples=3, wind_direction_deg={"dist": "normal", "mean": 45.0, "std": 0.5})
    assert len({c.params["wind_direction_deg"] for c in spec.cases()}) == 3
    _refused({**S, "random": {"samples": 2, "wind_direction_deg": {"dist": "normal", "mean": 45.0, "std": -1.0}}},
             "[random] wind_direction_deg: std: must be >= 0, got -1")


@pytest.mark.parametrize("axis, dist, message", [
    ("controller", {"dist": "uniform", "low": 1, "high": 2}, "'uniform' does not fit this axis; use choice"),
    ("noise", {"dist": "normal", "mean": 0.5, "std": 0.1}, "'normal' does not fit this axis; use choice"),
    ("payload_mass_kg", {"dist": "randint", "low": 1, "high": 2},
     "'randint' does not fit this axis; use uniform, loguniform or normal"),
    ("noise_seed", {"dist": "loguniform", "low": 1, "high": 3}, "'loguniform' does not fit this axis; use randint"),
])
def test_a_distribution_that_does_not_fit_the_axis_names_the_one_that_does(axis, dist, message):
    _refused({**S, "random": {"samples": 2, axis: dist}}, f"[random] {axis}: dist: {message}")


def test_choice_distribution_draws_only_its_values():
    spec = _drawn(samples=30, controller={"dist": "choice", "values": ["a", "C"]}, payload_mass_kg=MASS)
    assert {c.params["controller"] for c in spec.cases()} == {"A", "C"}


def test_spec_without_samples_has_one_case_per_grid_point():
    """SweepSpec's documented default: samples = 0, no draws (each grid point once)."""
    base = parse_spec({**S, "grid": {"controller": ["A", "C"]}})
    spec = SweepSpec(name="d", base="sim1", base_scenario=base.base_scenario, duration_s=2.0,
                     grid={"controller": ("A", "C")}, random={})
    assert spec.samples == 0 and spec.n_cases == 2
    assert [(c.params, c.draw) for c in spec.cases()] == [({"controller": "A"}, 0), ({"controller": "C"}, 0)]


def test_n_cases_is_grid_points_times_samples():
    spec = parse_spec({**S, "grid": {"controller": ["A", "C"]},
                       "random": {"samples": 3, "payload_mass_kg": {"dist": "uniform", "low": 0.3, "high": 0.6}}})
    assert spec.n_cases == 6 == len(spec.cases())


# -- sizes: the costliest case, at the largest rate of each axis ------------------------------------
@pytest.mark.parametrize("grid", [
    {"controller_rate_hz": [100.0, 1e7]},             # the highest grid value counts, not the first
    {"attitude_rate_hz": [1e7, 200.0]},
    {"record_rate_hz": [50.0, 1e7]},
    {"physics_dt_s": [0.001, 1e-9]},                  # the smallest step counts
])
def test_the_costliest_grid_value_decides_the_size(grid):
    _refused({**S, "grid": grid}, "steps")
    (axis, vals), = grid.items()
    ok = [v for v in vals if 1e-4 < v < 1e6]
    assert _grid(**{axis: ok}).n_cases == 1


@pytest.mark.parametrize("axis, dist", [
    ("controller_rate_hz", {"dist": "uniform", "low": 100.0, "high": 1e7}),
    ("physics_dt_s", {"dist": "uniform", "low": 1e-9, "high": 0.001}),
])
def test_the_costliest_draw_bound_decides_the_size(axis, dist):
    _refused({**S, "random": {"samples": 2, axis: dist}}, "steps")


def test_the_base_scenarios_physics_rate_counts_in_the_size():
    """sim1 steps its plant at 1 kHz: 20000 s is 2e7 steps (accepted), 60000 s is 6e7 > 5e7 (refused)."""
    assert parse_spec({**S, "duration_s": 20000.0}).duration_s == 20000.0
    _refused({**S, "duration_s": 60000.0}, "a case would take 6e+07 steps")


# -- case inputs -------------------------------------------------------------------------------------
def test_pendulum_length_in_an_expression_follows_the_cases_cable():
    spec = _grid(cable_length_m=[0.5, 2.0], initial_swing_velocity_m_s="pendulum_length_m")
    for c in spec.cases():
        sc = spec.base_scenario.with_vehicle(cable_length_m=c.params["cable_length_m"])
        assert c.params["initial_swing_velocity_m_s"] == pytest.approx(sc.vehicle().pendulum_length_m)
    base = _grid(initial_swing_velocity_m_s="pendulum_length_m - cable_length_m")
    veh = base.base_scenario.vehicle()
    assert base.cases()[0].params["initial_swing_velocity_m_s"] == pytest.approx(
        veh.pendulum_length_m - veh.cables[0].unstretched_length_m)


def test_turning_the_initial_swing_keeps_its_speed():
    """sim1 starts with a 4 m/s swing to the north; a direction alone turns it, its speed stays."""
    spec = _grid(initial_swing_direction_deg=90.0)
    v0 = spec.base_scenario.payload_relative_velocity_m_s
    sc, _, _ = case_inputs(spec.base_scenario, spec.cases()[0].params)
    speed = (v0[0] ** 2 + v0[1] ** 2) ** 0.5
    assert speed > 0 and sc.payload_relative_velocity_m_s == pytest.approx((0.0, speed, v0[2]), abs=1e-12)


@pytest.mark.parametrize("controller", ["D", "E"])
def test_mpc_controllers_get_the_period_only_with_a_td_error(controller):
    """D/E keep their own pendulum model's T_d; a td_error_factor != 1 gives them factor x the true T_d."""
    spec = parse_spec({"name": "x", "base": "sim2", "grid": {"controller": controller, "shaper": "zv"}})
    sc, ctl, kw = case_inputs(spec.base_scenario, spec.cases()[0].params)
    assert ctl == controller and kw == {} and sc.schedule.shaper.kind == "zv"
    spec = parse_spec({"name": "x", "base": "sim2", "grid": {"controller": controller, "td_error_factor": 1.2}})
    sc, _, kw = case_inputs(spec.base_scenario, spec.cases()[0].params)
    assert kw["controller_options"]["swing_period_s"] == pytest.approx(1.2 * sc.vehicle().swing_period_s)
    c = parse_spec({"name": "x", "base": "sim2", "grid": {"controller": "C", "shaper": "zv"}})
    _, _, kw = case_inputs(c.base_scenario, c.cases()[0].params)
    assert kw["controller_options"]["swing_period_s"] == pytest.approx(c.base_scenario.vehicle().swing_period_s)
