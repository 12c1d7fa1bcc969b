"""SimConfig: defaults, nested overrides and their validation."""

import dataclasses

import pytest

from control.rig.sim.params import SimConfig, parameter_table


def test_defaults_have_unit_and_source():
    cfg = SimConfig()
    for group in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, group.name)):
            assert f.metadata["unit"], f"{group.name}.{f.name} has no unit"
            assert f.metadata["source"], f"{group.name}.{f.name} has no source"


def test_required_override_keys_apply():
    cfg = SimConfig.from_overrides({
        "rig": {"supply_kpa": 600, "tube_length_m": 3, "leak_scale": 2.0,
                "sensor_noise_scale": 0.5, "accel_offset_v": 0.1},
        "patient": {"attached": False, "arm_weight_n": 30, "upper_arm_in": 12,
                    "shoulder_offset_in": 5, "impairment": "weak_spot", "strength": 0.3,
                    "weak_spot_m": [0.1, 0.0, -0.05], "effort": "reach", "tone": 2.0,
                    "tremor": 1.0},
    })
    assert cfg.rig.supply_kpa == 600.0 and isinstance(cfg.rig.supply_kpa, float)
    assert cfg.rig.tube_length_m == 3.0
    assert cfg.patient.weak_spot_m == (0.1, 0.0, -0.05)
    assert cfg.patient.attached is False
    assert cfg.patient.impairment == "weak_spot"
    # untouched groups and fields keep their defaults
    assert cfg.valve == SimConfig().valve
    assert cfg.rig.tube_bore_m == SimConfig().rig.tube_bore_m


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"rig": {"supply_psi": 90}}, "rig.supply_psi"),
        ({"rigg": {"supply_kpa": 600}}, "rigg"),
        ({"rig": {"supply_kpa": "600"}}, "rig.supply_kpa"),
        ({"rig": {"supply_kpa": -1}}, "rig.supply_kpa"),
        ({"patient": {"arm_weight_n": -5}}, "patient.arm_weight_n"),
        ({"arm": {"link_mass_kg": [1, 1, -1, 1, 1]}}, "arm.link_mass_kg[2]"),
        ({"arm": {"link_mass_kg": [1, 1, 1]}}, "arm.link_mass_kg"),
        ({"patient": {"impairment": "spasticity"}}, "patient.impairment"),
        ({"patient": {"attached": 1}}, "patient.attached"),
        ({"patient": {"strength": 1.5}}, "patient.strength"),
        ({"integration": {"mech_every": 1.5}}, "integration.mech_every"),
        ({"rig": 600}, "rig"),
    ],
)
def test_bad_overrides_name_the_key(overrides, key):
    with pytest.raises(ValueError) as err:
        SimConfig.from_overrides(overrides)
    assert str(err.value).startswith(key)


def test_config_is_frozen():
    cfg = SimConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rig.supply_kpa = 1.0  # type: ignore[misc]


def test_parameter_table_lists_every_field():
    table = parameter_table()
    cfg = SimConfig()
    for group in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, group.name)):
            assert f"`{group.name}.{f.name}`" in table
