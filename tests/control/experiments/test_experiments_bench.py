"""Short versions of the cylinder-bench experiments (Figs. 12, 13, leakage), on the claims.

The thresholds are the paper's (issue 5, "Must show"), never tuned; a claim the
controller did not meet would be a strict xfail with what was measured, as in
``test_experiments_arm.py``.
"""

import pytest

from control.experiments.runner import run_scenario
from control.experiments.scenario import parse_scenario

pytestmark = pytest.mark.slow


def _force_sine(f_hz: float, smoothing: bool = True, seconds: float = 2.0) -> dict:
    s = parse_scenario({"task": {"kind": "force_sine", "frequency_hz": f_hz,
                                 "force_amplitude_n": 25.0},
                        "run": {"duration_s": seconds},
                        "controller": {"smoothing": smoothing}})
    return run_scenario(s).metrics


@pytest.mark.parametrize("f_hz", [1.0, 2.0, 4.0])
def test_fig12_smoothing_lowers_the_error_at_zero_crossings(f_hz):
    on = _force_sine(f_hz, True)
    off = _force_sine(f_hz, False)
    assert on["supervisor_trips"] == 0 and off["supervisor_trips"] == 0
    assert on["zero_crossing_error_n"] < off["zero_crossing_error_n"]


@pytest.mark.parametrize("f_hz", [1.0, 4.0, 10.0, 20.0])
def test_fig13_force_tracked_within_the_paper_bounds(f_hz):
    m = _force_sine(f_hz, True, seconds=max(1.0, min(2.0, 30.0 / f_hz)))
    assert 0.8 <= m["amplitude_ratio"] <= 1.2
    assert m["phase_lag_deg"] <= 45.0


def _hold(adapt: bool) -> dict:
    s = parse_scenario({"task": {"kind": "force_hold", "force_n": 20.0},
                        "run": {"duration_s": 8.0},
                        "controller": {"leak_adaptation": adapt}})
    return run_scenario(s).metrics


def test_leakage_adaptation_removes_the_bias_the_controller_sees():
    on, off = _hold(True), _hold(False)
    assert on["mean_measured_force_error_n"] <= 0.5
    assert off["mean_measured_force_error_n"] > 0.5
    assert off["mean_measured_force_error_n"] > 2 * on["mean_measured_force_error_n"]
    assert all(v != 0.0 for v in on["leak_estimates_kg_s"])
    assert off["leak_estimates_kg_s"] == [0.0, 0.0]


def test_leakage_adaptation_true_force_error_at_most_half_a_newton():
    assert _hold(True)["mean_force_error_n"] <= 0.5


def test_without_leakage_adaptation_a_true_force_bias_remains():
    # the report's reading of "a bias remains": > 0.5 N and more than twice the adapted
    # error, on the true rod force (holds once the transducers are zeroed)
    on, off = _hold(True), _hold(False)
    assert off["mean_force_error_n"] > 0.5
    assert off["mean_force_error_n"] > 2 * on["mean_force_error_n"]
    # the runtime zeroed the transducers first, with the supply shut: to the noise
    assert on["zeroing"] == "done" and on["supply_shut"]
    assert all(abs(r) < 300.0 for r in on["p_offset_residual_pa"])
