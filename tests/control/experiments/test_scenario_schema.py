"""Scenario validation: every error names its key, and nothing runs before it."""

from pathlib import Path

import pytest

from control.experiments import scenario as sc


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_empty_scenario_is_the_paper_setup():
    s = sc.parse_scenario({})
    assert s.kind == "position_sine"
    assert s.run["rate_hz"] == 1000.0
    assert s.run["duration_s"] == 90.0  # Fig. 14
    assert s.rig["supply_kpa"] == 690.0
    assert s.rig["kind"] == "arm"
    assert s.task["amplitude_m"] == 0.025  # 5 cm peak to peak
    assert s.controller["estimator"] == "kalman" and s.controller["smoothing"] is True


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[rig]\nleak_scal = 2\n", "rig.leak_scal"),
        ("[pateint]\nattached = true\n", "pateint"),
        ("[task]\nkind = 'position_sine'\nampl = 0.1\n", "task.ampl"),
        ("bogus = 1\n", "bogus"),
    ],
)
def test_unknown_key_names_the_key(tmp_path, text, key):
    with pytest.raises(sc.ScenarioError) as err:
        sc.load_scenario(_write(tmp_path, text))
    assert str(err.value).startswith(key + ":")
    assert "unknown" in str(err.value)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[rig]\nleak_scale = -1\n", "rig.leak_scale"),
        ("[rig]\nsupply_kpa = 'high'\n", "rig.supply_kpa"),
        ("[rig]\nvalve_map = 'guessed'\n", "rig.valve_map"),
        ("[run]\nseed = 1.5\n", "run.seed"),
        ("[run]\nduration_s = 0\n", "run.duration_s"),
        ("[patient]\nattached = 1\n", "patient.attached"),
        ("[patient]\nstrength = 1.2\n", "patient.strength"),
        ("[patient]\nweak_spot_m = [0, 0]\n", "patient.weak_spot_m"),
        ("[controller]\nestimator = 'magic'\n", "controller.estimator"),
        ("[task]\nkind = 'dance'\n", "task.kind"),
        ("[task]\nfrequency_hz = 0\n", "task.frequency_hz"),
        ("[task]\nkind = 'reach_game'\ntargets = [[0, 0, 'a']]\n", "task.targets[0][2]"),
        ("[task]\nkind = 'force_sine'\n[rig]\nkind = 'arm'\n", "rig.kind"),
        ("[task]\nkind = 'min_jerk'\nfrom_m = 0.1\nto_m = 0.1\n", "task.to_m"),
        ("[task]\nkind = 'oscillate'\n[patient]\nattached = false\n", "patient.attached"),
    ],
)
def test_bad_value_names_the_key(tmp_path, text, key):
    with pytest.raises(sc.ScenarioError) as err:
        sc.load_scenario(_write(tmp_path, text))
    assert str(err.value).startswith(key + ":"), str(err.value)


def test_bad_toml_is_refused_with_the_file_name(tmp_path):
    with pytest.raises(sc.ScenarioError, match=r"s\.toml: not valid TOML"):
        sc.load_scenario(_write(tmp_path, "[rig\n"))


def test_task_dependent_defaults():
    s = sc.parse_scenario({"task": {"kind": "force_hold"}})
    assert s.rig["kind"] == "cylinder" and s.task["force_n"] == 20.0
    s = sc.parse_scenario({"task": {"kind": "oscillate"}})
    assert s.patient["attached"] is True and s.patient["effort"] == "oscillate"
    s = sc.parse_scenario({"task": {"kind": "push"}, "patient": {"arm_weight_n": 55}})
    assert s.task["push_n"] == 55.0
    assert sc.task_spec(s) == ("hold", {})
    assert sc.task_spec(sc.parse_scenario({"task": {"kind": "oscillate"}})) is None


def test_mapping_onto_the_rig_and_the_controller():
    s = sc.parse_scenario({"rig": {"leak_scale": 3, "valve_map": "published"},
                           "patient": {"weak_spot_m": [0.1, 0, 0]},
                           "controller": {"estimator": "butterworth", "smoothing": False}})
    o = sc.rig_overrides(s)
    assert o["rig"]["leak_scale"] == 3.0
    assert o["patient"]["weak_spot_m"] == (0.1, 0.0, 0.0)
    c = sc.controller_options(s)
    assert c["estimator"] == "butterworth" and c["smoothing"] is False
    assert c["valve_map"] == "published" and "gains" not in c
    bench = sc.parse_scenario({"task": {"kind": "force_sine"}})
    assert "patient" not in sc.rig_overrides(bench)


def test_replace_revalidates():
    s = sc.parse_scenario({"task": {"kind": "position_sine", "frequency_hz": 2.0}})
    s2 = s.replace(rig={"leak_scale": 4.0})
    assert s2.rig["leak_scale"] == 4.0 and s2.task["frequency_hz"] == 2.0
    with pytest.raises(sc.ScenarioError, match=r"^rig\.leak_scale:"):
        s.replace(rig={"leak_scale": -4.0})


def test_shipped_scenarios_all_validate():
    from control.experiments import scenarios_dir

    files = sorted(scenarios_dir().glob("*.toml"))
    assert len(files) >= 10
    for f in files:
        sc.load_scenario(f)


def test_docs_scenarios_md_holds_the_schema_as_the_code_has_it():
    doc = (Path(__file__).parents[3] / "docs" / "scenarios.md").read_text()
    assert sc.schema_table().strip() in doc
