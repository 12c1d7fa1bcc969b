"""Metrics on synthetic signals whose answers are known in closed form."""

import math

import numpy as np
import pytest

from control.experiments import metrics as m

DT = 1e-3


def _t(seconds: float) -> np.ndarray:
    return np.arange(round(seconds / DT)) * DT


def test_delay_of_a_sine_delayed_by_5_ms_is_5_ms():
    t = _t(4.0)
    truth = 0.025 * np.sin(2 * math.pi * 1.0 * t)
    late = 0.025 * np.sin(2 * math.pi * 1.0 * (t - 0.005))
    lag, noise = m.lag_and_noise(late, truth, DT)
    assert lag * 1e3 == pytest.approx(5.0, abs=0.05)
    assert noise == pytest.approx(0.0, abs=1e-9)


def test_fractional_delay_is_refined_below_a_sample():
    t = _t(4.0)
    truth = np.sin(2 * math.pi * 2.0 * t)
    late = np.sin(2 * math.pi * 2.0 * (t - 0.0025))
    assert m.delay_s(late, truth, DT) == pytest.approx(0.0025, abs=1e-4)


def test_a_lead_is_a_negative_delay():
    t = _t(4.0)
    truth = np.sin(2 * math.pi * t)
    early = np.sin(2 * math.pi * (t + 0.003))
    assert m.delay_s(early, truth, DT) == pytest.approx(-0.003, abs=1e-4)


def test_noise_of_white_noise_added_to_a_delayed_copy_is_its_sigma():
    rng = np.random.default_rng(3)
    t = _t(20.0)
    truth = 0.05 * np.sin(2 * math.pi * 0.7 * t)
    y = 0.05 * np.sin(2 * math.pi * 0.7 * (t - 0.010)) + 1e-4 * rng.standard_normal(t.size)
    lag, noise = m.lag_and_noise(y, truth, DT)
    assert lag == pytest.approx(0.010, abs=3e-4)
    assert noise == pytest.approx(1e-4, rel=0.03)


def test_amplitude_ratio_and_phase_of_a_known_sinusoid():
    t = _t(3.0)
    f = 4.0
    ref = 25.0 * np.sin(2 * math.pi * f * t)
    y = 3.0 + 20.0 * np.sin(2 * math.pi * f * t - math.radians(30.0))
    ratio, lag = m.amplitude_phase(t, y, ref, f)
    assert ratio == pytest.approx(0.8, rel=1e-9)
    assert lag == pytest.approx(30.0, abs=1e-6)


def test_phase_lead_is_negative_and_wraps():
    t = _t(2.0)
    ref = np.cos(2 * math.pi * t)
    y = np.cos(2 * math.pi * t + math.radians(200.0))  # a lead of 200 deg = lag of 160
    _, lag = m.amplitude_phase(t, y, ref, 1.0)
    assert lag == pytest.approx(160.0, abs=1e-6)
    y2 = np.cos(2 * math.pi * t + math.radians(10.0))
    assert m.amplitude_phase(t, y2, ref, 1.0)[1] == pytest.approx(-10.0, abs=1e-6)


def test_rms_of_constant_and_of_vectors():
    assert m.rms(np.full(100, -3.0)) == pytest.approx(3.0)
    e = np.tile([3.0, 4.0, 0.0], (10, 1))
    assert m.rms(e) == pytest.approx(5.0)
    # RMS of a sine of amplitude A is A / sqrt(2)
    t = _t(1.0)
    assert m.rms(2.0 * np.sin(2 * math.pi * 5 * t)) == pytest.approx(2.0 / math.sqrt(2), rel=1e-6)


def test_control_effort_of_a_ramp_and_a_square_wave():
    n = 1001
    ramp = np.column_stack([np.linspace(0, 1, n), np.zeros(n)])  # 1 V over 1 s, one valve still
    assert m.control_effort_v_s(ramp, DT) == pytest.approx(0.5)
    sq = np.tile([[0.0], [1.0]], (50, 1))  # toggles 1 V every sample
    assert m.control_effort_v_s(sq, DT) == pytest.approx(1000.0)
    assert m.control_effort_by_valve_v_s(ramp, DT) == pytest.approx([1.0, 0.0])


def test_zero_crossing_error_sees_only_the_crossings():
    t = _t(2.0)
    f = 1.0
    fd = 25.0 * np.sin(2 * math.pi * f * t)
    # an error of 2 N only where |phase from a crossing| < 5 deg, else 7 N
    phase = np.mod(2 * math.pi * f * t, math.pi)
    near = (phase < math.radians(5)) | (phase > math.pi - math.radians(5))
    meas = fd + np.where(near, 2.0, 7.0)
    # a window of +/- 1 % of a period (3.6 deg) falls inside the 2 N band
    assert m.zero_crossing_error(t, meas, fd, f, half_width_frac=0.01) == pytest.approx(2.0)
    assert m.force_tracking(t, meas, fd, f)["rms_force_error_n"] > 6.0


def test_window_mask_and_map_agreement():
    t = _t(10.0)
    assert int(m.window(t, 8.0).sum()) == 2000
    assert int(m.window(t, None, 1.0).sum()) == 1000
    rng = np.random.default_rng(0)
    true = rng.standard_normal((30, 3))
    corr, err = m.map_agreement(2.0 * true, true)
    assert corr == pytest.approx(1.0)
    assert err == pytest.approx(m.rms(true))
    corr, _ = m.map_agreement(-true, true)
    assert corr == pytest.approx(-1.0)


def test_effective_stiffness_matches_the_paper_arithmetic():
    # 40 N over 109 N/m is about 37 cm (paper, section 2)
    assert m.effective_stiffness(40.0, 40.0 / 109.0) == pytest.approx(109.0)
    assert 40.0 / 109.0 == pytest.approx(0.37, abs=0.005)


def test_calibration_errors_are_not_noise():
    # a 1 % scale error and a 2 mm offset move with the motion: slow, not noise
    t = _t(6.0)
    truth = 0.05 * np.sin(2 * math.pi * 1.0 * t)
    y = 1.01 * 0.05 * np.sin(2 * math.pi * 1.0 * (t - 0.004)) + 0.002
    lag, noise = m.lag_and_noise(y, truth, DT)
    assert lag == pytest.approx(0.004, abs=3e-4)
    assert noise < 2e-5  # against 2 mm of offset and 0.5 mm of scale error


def test_vertical_map_agreement_takes_out_a_constant_load():
    rng = np.random.default_rng(1)
    deficit = rng.uniform(0, 20, 40)
    learned = deficit + 25.0  # the orthosis's weight on top
    corr, err, offset = m.map_agreement_vertical(learned, deficit)
    assert corr == pytest.approx(1.0)
    assert err == pytest.approx(0.0, abs=1e-9)
    assert offset == pytest.approx(25.0)
    corr, err, _ = m.map_agreement_vertical(learned + np.tile([3.0, -3.0], 20), deficit)
    assert err == pytest.approx(3.0)


def test_tracking_error_is_reported_against_the_truth_and_as_the_controller_measures_it():
    # the estimate follows the reference exactly while the true hand sits 3 mm off in x
    # (a potentiometer calibration error): the truth-based error is 3 mm, the error the
    # controller can measure with its own sensors is 0, and the bias names the difference
    from control.experiments.runner import _tracking_metrics

    t = _t(14.0)
    x_des = np.zeros((t.size, 4))
    x_des[:, 0] = 0.025 * np.sin(2 * math.pi * t)
    x = x_des.copy()
    x[:, 0] -= 0.003
    series = {"t_s": t, "x_des": x_des, "x": x, "x_hat": x_des.copy(),
              "u": np.full((t.size, 8), 5.0), "t_u_s": t}
    out = _tracking_metrics(series, 1.0, "position_sine", DT)
    assert out["rms_error_last_m"] == pytest.approx(0.003)
    assert out["rms_error_first_m"] == pytest.approx(0.003)
    assert out["rms_measured_error_last_m"] == pytest.approx(0.0, abs=1e-12)
    assert out["rms_measured_error_first_m"] == pytest.approx(0.0, abs=1e-12)
    assert out["estimate_bias_m"] == pytest.approx([0.003, 0.0, 0.0])


def test_reach_map_counts_every_centre_the_recorded_hand_came_near():
    """The visited region is judged from every recorded sample (the runner records the
    reaching game every 20th tick), so a short pass near a centre counts."""
    from types import SimpleNamespace

    from control.experiments.runner import _reach_metrics
    from control.laws import position
    from control.params import geometry as geo

    centres = position.rbf_centres(geo.RBF_GRID_CENTRE_M, geo.RBF_SPACING_M,
                                   geo.RBF_GRID_SHAPE)
    home, far = centres[52], centres[70]  # 0.14 m apart
    x = np.tile(np.r_[home, 0.0], (60, 1))  # 1.2 s at 20 ms a sample
    x[23:28, :3] = far  # 0.1 s at the other centre
    series = {"x": x, "F_des": np.zeros((60, 4))}
    rng = np.random.default_rng(0)
    runtime = SimpleNamespace(state=SimpleNamespace(a_hat=rng.uniform(0, 5, 360)))
    rig = SimpleNamespace(patient=SimpleNamespace(
        impairment_force=lambda c: np.array([0.0, 0.0, 10.0 + 50.0 * c[2] + 20.0 * c[0]])))
    out = _reach_metrics(series, [], runtime, rig)
    near = {i for i, c in enumerate(centres)
            for p in (home, far) if np.linalg.norm(c - p) <= geo.RBF_SIGMA_M}
    assert out["map_centres"] == len(near)
    assert len(near) > len({i for i, c in enumerate(centres)
                            if np.linalg.norm(c - home) <= geo.RBF_SIGMA_M})
