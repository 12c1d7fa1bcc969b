"""Reach metrics against closed forms: minimum-jerk reaches, the SPARC reference value."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from control.analysis.reaching import ldlj, reach_metrics, sparc

FS = 1000.0


def _min_jerk_trial(
    D: float = 0.3, T: float = 1.2, reaction: float = 0.4, direction=(1.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples of a still hand for ``reaction`` s, then a straight minimum-jerk reach."""
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    start = np.array([0.0, 0.4, -0.1])
    t = np.arange(0.0, reaction + T + 0.3 + 1e-9, 1 / FS)
    tau = np.clip((t - reaction) / T, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    x = start + np.outer(D * s, u)
    return t, x, start + D * u, start


def test_sparc_reference_value() -> None:
    t = np.arange(-1.0, 1.0, 0.01)
    assert sparc(np.exp(-5 * t**2), 100.0) == pytest.approx(-1.41403, abs=1e-5)


def test_sparc_is_lower_for_a_less_smooth_profile() -> None:
    t = np.arange(-1.0, 1.0, 0.01)
    smooth = np.exp(-5 * t**2)
    two_bumps = np.exp(-40 * (t - 0.4) ** 2) + np.exp(-40 * (t + 0.4) ** 2)
    assert sparc(two_bumps, 100.0) < sparc(smooth, 100.0) - 0.3


def test_ldlj_of_minimum_jerk_is_minus_ln_204_8() -> None:
    # closed form: (T^3 / v_peak^2) int v''^2 dt = 720 / 1.875^2 = 204.8 for any D, T
    for D, T in ((0.1, 0.8), (0.3, 1.5)):
        t = np.arange(0.0, T + 1e-12, 1 / FS)
        tau = t / T
        v = D / T * 30 * (tau**2 - 2 * tau**3 + tau**4)
        assert ldlj(v, FS) == pytest.approx(-math.log(204.8), abs=2e-3)


def test_minimum_jerk_reach_metrics() -> None:
    D, T, reaction = 0.3, 1.2, 0.4
    t, x, target, start = _min_jerk_trial(D, T, reaction, direction=(1.0, 2.0, -0.5))
    F = np.tile([0.0, 0.0, 10.0], (t.size, 1))
    F[: t.size // 2, 2] = 20.0
    m = reach_metrics(t, x, target, start, F, shown_at_s=0.0)
    assert m.path_length_ratio == pytest.approx(1.0, abs=1e-9)
    assert m.n_speed_peaks == 1
    assert m.peak_speed_m_s == pytest.approx(1.875 * D / T, rel=1e-4)
    assert m.speed_threshold_m_s == pytest.approx(0.1 * m.peak_speed_m_s)
    assert m.initial_direction_error_deg == pytest.approx(0.0, abs=1e-5)
    # onset/offset: where 30 tau^2 (1 - tau)^2 = 0.1 * 1.875, solved independently
    tau_on = brentq(lambda s: 30 * s**2 * (1 - s) ** 2 - 0.1875, 1e-6, 0.5)
    assert m.onset_s == pytest.approx(reaction + tau_on * T, abs=2e-3)
    assert m.offset_s == pytest.approx(reaction + (1 - tau_on) * T, abs=2e-3)
    assert m.reaction_time_s == pytest.approx(m.onset_s)
    assert m.movement_time_s == pytest.approx((1 - 2 * tau_on) * T, abs=3e-3)
    # mean speed between onset and offset over peak: distance covered / (mt * v_peak)
    s_on = 10 * tau_on**3 - 15 * tau_on**4 + 6 * tau_on**5
    expected = D * (1 - 2 * s_on) / ((1 - 2 * tau_on) * T) / (1.875 * D / T)
    assert m.speed_metric == pytest.approx(expected, rel=2e-3)
    assert -2.0 < m.sparc < -1.3 and m.ldlj is not None
    assert m.mean_robot_force_n == pytest.approx(15.0, abs=0.02)
    assert m.robot_work_share is None


def test_two_submovements_and_a_curved_start() -> None:
    # a first bell towards a point 30 degrees off the target line, then a correction
    t = np.arange(0.0, 3.0, 1 / FS)
    start, target = np.zeros(3), np.array([0.2, 0.0, 0.0])
    via = np.array([0.1, 0.1 * math.tan(math.radians(30)), 0.0])
    tau1 = np.clip(t / 1.0, 0, 1)
    tau2 = np.clip((t - 1.2) / 1.0, 0, 1)
    s = lambda tau: 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # noqa: E731
    x = start + np.outer(s(tau1), via - start) + np.outer(s(tau2), target - via)
    m = reach_metrics(t, x, target, start)
    assert m.n_speed_peaks == 2
    assert m.initial_direction_error_deg == pytest.approx(30.0, abs=0.5)
    path = np.linalg.norm(via) + np.linalg.norm(target - via)
    assert m.path_length_ratio == pytest.approx(path / 0.2, rel=1e-6)
    one = reach_metrics(*_min_jerk_trial()[:1], _min_jerk_trial()[1], *_min_jerk_trial()[2:])
    assert m.sparc < one.sparc and m.ldlj < one.ldlj


def test_robot_work_share_with_a_patient_force() -> None:
    t, x, target, start = _min_jerk_trial()
    v_dir = (target - start) / np.linalg.norm(target - start)
    F_r = np.tile(3.0 * v_dir, (t.size, 1))
    F_p = np.tile(1.0 * v_dir, (t.size, 1))
    m = reach_metrics(t, x, target, start, F_r, f_patient_n=F_p)
    assert m.robot_work_share == pytest.approx(0.75, abs=1e-9)


def test_degenerate_inputs_give_none_not_errors() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    still = np.zeros((t.size, 3))
    m = reach_metrics(t, still, np.array([0.1, 0, 0]), np.zeros(3))
    assert m.peak_speed_m_s == 0.0 and m.onset_s is None and m.path_length_ratio == 0.0
    short = reach_metrics(t[:2], still[:2], np.ones(3), np.zeros(3))
    assert short.peak_speed_m_s is None
    same = reach_metrics(t, still, np.zeros(3), np.zeros(3))
    assert same.path_length_ratio is None


def test_a_still_hand_with_noise_is_not_a_reach() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0, 1 / FS)
    x = 1e-8 * rng.normal(size=(t.size, 3))  # speeds of ~1e-5 m/s: below the 1 mm/s floor
    m = reach_metrics(t, x, np.array([0.1, 0.0, 0.0]), np.zeros(3))
    assert m.peak_speed_m_s == 0.0 and m.sparc is None and m.n_speed_peaks is None
    with pytest.raises(ValueError):
        ldlj(np.zeros(20), 100.0)
