"""Short versions of the arm experiments (Figs. 10, 11, 14, 15, compliance), on the claims.

The thresholds are the paper's (issue 5, "Must show"); the runs are shorter than the
paper's so the suite stays fast. A claim the controller does not meet yet is a strict
xfail with what was measured (see docs/reproduction.md), never loosened: the day it
holds, the suite says so. Figs. 14 and 15 run the paper's 90 s: their claims compare
the end of a run with its start.
"""

import pytest

from control.experiments.runner import run_scenario
from control.experiments.scenario import parse_scenario

pytestmark = pytest.mark.slow


def _not_yet(reason: str):
    """A claim not held yet: it must fail on its assertion, and passing turns it red."""
    return pytest.mark.xfail(reason=reason, strict=True, raises=AssertionError)


def _run(d: dict) -> dict:
    return run_scenario(parse_scenario(d)).metrics


def test_fig10_kalman_less_noisy_and_less_delayed_than_butterworth():
    m = _run({"task": {"kind": "oscillate", "amplitude_m": 0.05, "frequency_hz": 1.0},
              "run": {"duration_s": 4.0}})
    k, b = m["kalman"], m["butterworth"]
    assert m["motion_amplitude_m"] > 0.01  # the patient really moved the arm
    assert k["position_noise_m"] < b["position_noise_m"]
    assert k["velocity_noise_m_s"] < b["velocity_noise_m_s"]
    assert k["position_lag_ms"] < b["position_lag_ms"]
    assert k["velocity_lag_ms"] < b["velocity_lag_ms"]


def test_fig11_kalman_effort_at_most_half_of_butterworth():
    base = {"task": {"kind": "position_sine", "amplitude_m": 0.025, "frequency_hz": 1.0},
            "run": {"duration_s": 8.0}}
    ek = _run({**base, "controller": {"estimator": "kalman"}})
    eb = _run({**base, "controller": {"estimator": "butterworth"}})
    assert ek["control_effort_v_s"] <= 0.5 * eb["control_effort_v_s"]


@pytest.mark.parametrize("f_hz", [
    pytest.param(0.5, marks=_not_yet("measured last/first 1.00 (2.98 / 2.98 mm): friction "
                                     "floor, and little to learn at 0.5 Hz")),
    pytest.param(1.0, marks=_not_yet("measured last/first 0.50 (2.59 / 5.19 mm): the "
                                     "cylinders' Coulomb friction")),
    2.0,
])
def test_fig14_sine_error_falls_to_a_third_and_under_5_mm_at_2_hz(f_hz):
    # the paper's 90 s (about 7 s here): in 20 s the last 2 s are barely past the
    # gradual start and no controller could show the claim
    m = _run({"task": {"kind": "position_sine", "amplitude_m": 0.025, "frequency_hz": f_hz},
              "run": {"duration_s": 90.0}})
    assert m["supervisor_trips"] == 0
    assert m["rms_error_last_m"] <= m["rms_error_first_m"] / 3
    if f_hz == 2.0:
        assert m["rms_error_last_m"] <= 0.005


@pytest.mark.parametrize("attached", [
    pytest.param(False, marks=_not_yet("measured last 8.66 mm, 0.71 of the first 20 s")),
    pytest.param(True, marks=_not_yet("measured last 9.60 mm, 0.69 of the first 20 s")),
])
def test_fig15_min_jerk_error_under_1_cm_and_half_the_first_20_s(attached):
    # the paper's 90 s: the claim compares seconds 70-90 with the first 20
    m = _run({"task": {"kind": "min_jerk", "from_m": -0.2, "to_m": 0.2,
                       "peak_speed_m_s": 0.148},
              "patient": {"attached": attached, "effort": "relaxed"},
              "run": {"duration_s": 90.0}})
    assert m["supervisor_trips"] == 0
    assert m["rms_error_last_m"] <= 0.01
    assert m["rms_error_last_m"] <= 0.5 * m["rms_error_first_m"]


def test_compliance_push_of_the_arm_weight_moves_the_hand_about_37_cm():
    m = _run({"task": {"kind": "push"}, "patient": {"arm_weight_n": 40.0}})
    assert m["supervisor_trips"] == 0
    # the paper's 109 N/m, within +/- 50 %
    assert 109 / 1.5 <= m["effective_stiffness_n_m"] <= 109 * 1.5
