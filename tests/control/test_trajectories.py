import numpy as np
import pytest

from control.trajectories import (
    ForceSine,
    MinJerk,
    MinJerkBackForth,
    Sine,
    min_jerk_duration,
    min_jerk_profile,
)


def _fd(fun, t, h=1e-5):
    return (fun(t + h) - fun(t - h)) / (2 * h)


def test_min_jerk_peak_speed_is_1_875_distance_over_duration():
    x0, x1 = np.zeros(4), np.array([0.4, 0, 0, 0])
    T = min_jerk_duration(0.4, 0.148)
    mj = MinJerk(x0, x1, 0.0, T)
    speeds = [mj(t)[1][0] for t in np.linspace(0, T, 2001)]
    assert max(speeds) == pytest.approx(0.148, rel=1e-4)
    # Fig. 15: -20 to 20 cm at 14.8 cm/s peak is a 5 s move, 0.1 Hz back and forth.
    assert T == pytest.approx(5.07, abs=0.01)


def test_min_jerk_starts_and_ends_at_rest():
    for tau in (0.0, 1.0):
        s, ds, dds = min_jerk_profile(tau)
        assert (ds, dds) == (0.0, 0.0)
        assert s == tau


@pytest.mark.parametrize("t", [0.3, 1.7, 2.49, 4.0])
def test_sine_derivatives_match_finite_differences(t):
    sine = Sine(np.zeros(4), 0, 0.025, 1.0, fade_in_s=2.5)
    xd = sine(t)[1][0]
    xdd = sine(t)[2][0]
    assert xd == pytest.approx(_fd(lambda tt: sine(tt)[0][0], t), rel=1e-5, abs=1e-9)
    assert xdd == pytest.approx(_fd(lambda tt: sine(tt)[1][0], t), rel=1e-4, abs=1e-7)


def test_sine_gradual_start_reaches_full_amplitude():
    sine = Sine(np.zeros(4), 0, 0.025, 1.0, fade_in_s=5.0)
    early = max(abs(sine(t)[0][0]) for t in np.linspace(0, 1, 200))
    late = max(abs(sine(t)[0][0]) for t in np.linspace(10, 12, 400))
    assert early < 0.1 * 0.025
    assert late == pytest.approx(0.025, rel=1e-3)


def test_back_and_forth_alternates_and_is_continuous():
    xa, xb = np.array([-0.2, 0, 0, 0]), np.array([0.2, 0, 0, 0])
    mj = MinJerkBackForth(xa, xb, 0.0, 5.0)
    assert mj(5.0)[0][0] == pytest.approx(0.2)
    assert mj(10.0)[0][0] == pytest.approx(-0.2, abs=1e-12)
    ts = np.linspace(0, 20, 20001)
    xs = np.array([mj(t)[0][0] for t in ts])
    assert np.max(np.abs(np.diff(xs))) < 1e-3


def test_force_sine_rate():
    fs = ForceSine(25.0, 4.0)
    assert fs(0.01)[1] == pytest.approx(_fd(lambda t: fs(t)[0], 0.01), rel=1e-6)
