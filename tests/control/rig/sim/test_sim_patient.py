"""The simulated patient: impairment fields, support, intents, pushes."""

import math

import numpy as np
import pytest

from control.params import geometry as geo
from control.rig.sim.params import SimConfig
from control.rig.sim.patient import Patient, min_jerk

CENTRE = np.asarray(geo.RBF_GRID_CENTRE_M)


def patient(**kw):
    cfg = SimConfig.from_overrides({"patient": kw}).patient
    return Patient(cfg, np.random.default_rng(0))


def test_no_impairment_no_deficit():
    p = patient(impairment="none", strength=0.2)
    assert np.all(p.impairment_force(CENTRE) == 0.0)


def test_weak_spot_is_a_gaussian_of_the_missing_strength():
    p = patient(impairment="weak_spot", strength=0.25, arm_weight_n=40.0,
                weak_spot_m=[0.1, 0.0, -0.05], weak_spot_sigma_m=0.08)
    spot = CENTRE + np.array([0.1, 0.0, -0.05])
    assert p.impairment_force(spot) == pytest.approx([0.0, 0.0, 40.0 * 0.75])
    one_sigma = spot + np.array([0.0, 0.08, 0.0])
    assert p.impairment_force(one_sigma)[2] == pytest.approx(30.0 * math.exp(-0.5))
    assert p.impairment_force(spot + 0.5)[2] < 1e-6 * 30.0


def test_gravity_impairment_grows_with_height_and_reach():
    p = patient(impairment="gravity", strength=0.0, arm_weight_n=40.0)
    f_low = p.impairment_force(CENTRE - np.array([0, 0, 0.1]))[2]
    f_mid = p.impairment_force(CENTRE)[2]
    f_high = p.impairment_force(CENTRE + np.array([0, 0, 0.1]))[2]
    f_far = p.impairment_force(CENTRE * [1.0, 1.3, 1.0])[2]
    assert f_low < f_mid < f_high <= 40.0
    assert f_mid == pytest.approx(20.0)  # half the weight at the grid centre
    assert f_far > f_mid
    healthy = patient(impairment="gravity", strength=1.0)
    assert np.all(healthy.impairment_force(CENTRE + np.array([0, 0, 0.1])) == 0.0)


def test_relaxed_patient_leaves_the_whole_weight():
    p = patient(effort="relaxed", impairment="weak_spot", strength=0.5, arm_weight_n=35.0)
    assert p.unsupported_weight_force(CENTRE) == pytest.approx([0, 0, 35.0])
    out = np.zeros(Patient.force_params_size())
    p.force_params(0.0, CENTRE, out)
    assert np.all(out == 0.0)  # no force of its own
    p2 = patient(effort="reach", impairment="weak_spot", strength=0.5, arm_weight_n=35.0)
    assert p2.unsupported_weight_force(CENTRE) == pytest.approx(p2.impairment_force(CENTRE))
    detached = patient(attached=False)
    assert detached.arm_mass_kg == 0.0
    assert np.all(detached.unsupported_weight_force(CENTRE) == 0.0)


def test_static_support_adds_the_orthosis_weight():
    cfg = SimConfig.from_overrides({"patient": {"effort": "reach", "impairment": "weak_spot",
                                                "strength": 0.0}}).patient
    p = Patient(cfg, np.random.default_rng(0), lambda x: np.array([1.0, 2.0, 30.0, 0.5]))
    w = p.static_support_wrench(CENTRE)
    assert w == pytest.approx(np.r_[p.impairment_force(CENTRE), 0.0] + [1, 2, 30, 0.5])
    assert p.static_support_force(CENTRE) == pytest.approx(w[:3])


def test_reach_intent_follows_minimum_jerk():
    p = patient(effort="reach", strength=0.5)
    x0 = CENTRE.copy()
    target = CENTRE + np.array([0.2, 0.0, 0.0])
    p.set_intent_target(target, t_now_s=1.0, duration_s=2.0)
    out = np.zeros(Patient.force_params_size())
    p.force_params(1.0, x0, out)  # the intent starts where the hand is
    assert out[3:6] == pytest.approx(x0)
    p.force_params(2.0, x0, out)  # halfway in time: halfway in space, peak speed
    assert out[3:6] == pytest.approx((x0 + target) / 2)
    assert out[6] == pytest.approx(1.875 * 0.2 / 2.0)  # 15/8 * distance / duration
    assert out[9] == pytest.approx(0.5 * SimConfig().patient.reach_gain_n_m)
    p.force_params(5.0, x0, out)
    assert out[3:6] == pytest.approx(target) and out[6] == 0.0
    # an active patient holds their own arm: the weight less the (zero) deficit
    assert out[0:3] == pytest.approx([0.0, 0.0, SimConfig().patient.arm_weight_n])


def test_min_jerk_endpoints():
    assert min_jerk(0.0) == (0.0, 0.0)
    assert min_jerk(1.0) == pytest.approx((1.0, 0.0))
    assert min_jerk(0.5)[0] == pytest.approx(0.5)


def test_oscillate_moves_along_x_at_the_set_frequency():
    p = patient(effort="oscillate")
    p.set_oscillation(0.03, 2.0)
    out = np.zeros(Patient.force_params_size())
    p.force_params(0.0, CENTRE, out)
    assert out[3:6] == pytest.approx(CENTRE)
    p.force_params(0.125, CENTRE, out)  # a quarter period
    assert out[3:6] == pytest.approx(CENTRE + np.array([0.03, 0, 0]))
    assert out[7] == 0.0 and out[8] == 0.0


def test_push_lasts_its_duration_and_tremor_and_tone_apply():
    p = patient(tremor=2.0, tremor_hz=5.0, tone=3.0)
    p.push(np.array([5.0, 0.0, 0.0]), 0.1, t_now_s=1.0)
    out = np.zeros(Patient.force_params_size())
    p.force_params(1.05, CENTRE, out)
    tremor = 2.0 * math.sin(2 * math.pi * 5.0 * 1.05)
    assert np.linalg.norm(out[0:3] - [5.0, 0, 0]) == pytest.approx(abs(tremor))
    assert out[11] == 3.0
    p.force_params(1.2, CENTRE, out)
    assert np.linalg.norm(out[0:3]) == pytest.approx(abs(2.0 * math.sin(2 * math.pi * 6.0)))
    with pytest.raises(ValueError):
        p.push(np.zeros(2), 1.0, 0.0)


def test_intent_callback_converts_clock_time_to_plant_time():
    p = patient(effort="reach")
    p.clock_origin_fn = lambda: 100.0  # the rig was configured at clock time 100 s
    cb = p.set_intent_target_callback()
    target = CENTRE + np.array([0.1, 0.0, 0.0])
    cb(np.r_[target, 0.3], 101.0, 1.0)  # task targets carry theta_z: ignored
    out = np.zeros(Patient.force_params_size())
    p.force_params(1.0, CENTRE, out)  # plant time 1 s: the intent starts
    assert out[3:6] == pytest.approx(CENTRE)
    p.force_params(2.0, CENTRE, out)
    assert out[3:6] == pytest.approx(target)
