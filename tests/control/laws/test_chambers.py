"""Tests of chamber-force selection: eqs. (12), (13) (sign-corrected) and (26)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.laws.chambers import (
    bench_cases,
    desired_chamber_forces,
    desired_chamber_forces_unsmoothed,
    hand_over_pinned_exhaust,
    net_force,
)

forces = st.floats(-2000.0, 2000.0, allow_nan=False)
f0s = st.floats(20.0, 600.0)
deltas = st.floats(0.002, 2.0)
f_atms = st.floats(0.0, 60.0)


def _one(f: float, f_0: float, f_atm: float, delta: float | None, fdot: float = 1.0):
    args = (np.array([f]), np.array([fdot]), np.array([f_0]), np.array([f_atm]))
    out = (
        desired_chamber_forces_unsmoothed(*args)
        if delta is None
        else desired_chamber_forces(*args, delta)
    )
    return tuple(float(a[0]) for a in out)


def test_net_force_closed_form() -> None:
    f = net_force(np.array([300.0, 250.0]), np.array([200.0, 260.0]), np.array([20.0, 20.0]))
    assert f == pytest.approx([80.0, -30.0])


@settings(max_examples=300, deadline=None)
@given(f=forces, f_0=f0s, f_atm=f_atms, delta=deltas)
def test_smoothed_forces_give_the_net_force_and_stay_above_f0(f, f_0, f_atm, delta) -> None:
    f_A, f_B, fd_A, fd_B = _one(f, f_0, f_atm, delta, fdot=1.0)
    assert f_A - f_B - f_atm == pytest.approx(f, abs=1e-9 * (1 + abs(f) + f_0 + 1 / delta))
    assert f_A >= f_0 + f_atm and f_B >= f_0
    assert fd_A - fd_B == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(f=forces, f_0=f0s, f_atm=f_atms)
def test_unsmoothed_forces_give_the_net_force_and_stay_above_f0(f, f_0, f_atm) -> None:
    f_A, f_B, fd_A, fd_B = _one(f, f_0, f_atm, None)
    assert f_A - f_B - f_atm == pytest.approx(f, abs=1e-9 * (1 + abs(f) + f_0))
    assert f_A >= f_0 + f_atm and f_B >= f_0
    # Without smoothing one chamber sits exactly at its minimum.
    assert min(f_A - f_0 - f_atm, f_B - f_0) == pytest.approx(0.0, abs=1e-9 * (1 + f_0))
    assert fd_A - fd_B == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(f_0=f0s, f_atm=f_atms, delta=deltas)
def test_smoothed_slope_is_continuous_through_zero(f_0, f_atm, delta) -> None:
    eps = 1e-6 / delta  # |delta f| = 1e-6: slope changes by O(1e-6)
    left = _one(-eps, f_0, f_atm, delta)
    right = _one(+eps, f_0, f_atm, delta)
    for k in (2, 3):  # d f_A / d f_n and d f_B / d f_n
        assert left[k] == pytest.approx(right[k], abs=1e-5)
    assert right[2] == pytest.approx(0.5, abs=1e-5) and right[3] == pytest.approx(-0.5, abs=1e-5)
    # At zero the smoothing term adds 1 / (2 delta) to both chambers.
    z = _one(0.0, f_0, f_atm, delta)
    assert z[0] == pytest.approx(f_0 + f_atm + 0.5 / delta)
    assert z[1] == pytest.approx(f_0 + 0.5 / delta)


def test_unsmoothed_slope_jumps_at_zero() -> None:
    left = _one(-1e-9, 200.0, 20.0, None)
    right = _one(1e-9, 200.0, 20.0, None)
    assert right[2] - left[2] == pytest.approx(1.0)
    assert right[3] - left[3] == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(
    f=st.one_of(st.floats(-1500.0, -0.5), st.floats(0.5, 1500.0)),
    f_0=f0s,
    f_atm=f_atms,
    delta=st.floats(0.005, 1.0),
    fdot=st.floats(-500.0, 500.0),
)
def test_rates_match_finite_differences(f, f_0, f_atm, delta, fdot) -> None:
    """Chain rule of eq. (13) against a central difference of the forces themselves."""
    h = 1e-4
    fA_p, fB_p, *_ = _one(f + h, f_0, f_atm, delta)
    fA_m, fB_m, *_ = _one(f - h, f_0, f_atm, delta)
    _, _, fd_A, fd_B = _one(f, f_0, f_atm, delta, fdot=fdot)
    tol = 1e-5 * (1 + abs(fdot))
    assert fd_A == pytest.approx((fA_p - fA_m) / (2 * h) * fdot, abs=tol)
    assert fd_B == pytest.approx((fB_p - fB_m) / (2 * h) * fdot, abs=tol)


def test_vectorised_over_cylinders() -> None:
    f = np.array([-40.0, 0.0, 3.0, 90.0])
    fdot = np.array([10.0, -20.0, 30.0, 0.0])
    f_0 = np.array([200.0, 210.0, 220.0, 230.0])
    f_atm = np.array([10.0, 11.0, 12.0, 13.0])
    f_A, f_B, fd_A, fd_B = desired_chamber_forces(f, fdot, f_0, f_atm, 0.05)
    assert net_force(f_A, f_B, f_atm) == pytest.approx(f)
    for i in range(4):
        one = _one(f[i], f_0[i], f_atm[i], 0.05, fdot[i])
        assert (f_A[i], f_B[i], fd_A[i], fd_B[i]) == pytest.approx(one)


def test_bench_cases_run() -> None:
    for name, fn in bench_cases():
        assert name.startswith("chambers.")
        fn()


def test_a_pinned_exhausting_chamber_hands_its_shortfall_to_the_other():
    fA_d, fB_d = np.array([120.0, 150.0]), np.array([110.0, 100.0])
    fA, fB = np.array([130.0, 140.0]), np.array([110.0, 104.0])
    # cylinder 0's cap side pinned at exhaust, 10 N above its target; cylinder 1's rod
    # side pinned, 4 N above; a valve pinned on the supply side changes nothing
    pinned = np.array([-1.0, 0.0, 1.0, -1.0])
    big, unit = 1e9, np.ones(2)  # no bound; a bound in N when the areas are 1 m^2
    A, B = hand_over_pinned_exhaust(fA, fB, fA_d, fB_d, pinned, 1.0, big, unit)
    assert np.allclose(A, [130.0, 154.0]) and np.allclose(B, [120.0, 104.0])
    assert np.allclose(A - B, fA_d - fB_d)  # the net force of eq. (12) is kept
    A, B = hand_over_pinned_exhaust(fA, fB, fA_d, fB_d, pinned, 0.5, big, unit)
    assert np.allclose(A, [125.0, 152.0]) and np.allclose(B, [115.0, 102.0])
    # a reading falsely 1 kN high raises both targets by the bound only
    A, B = hand_over_pinned_exhaust(fA + 1000.0, fB, fA_d, fB_d, pinned, 1.0, 16.0, unit)
    assert np.allclose(A - fA_d, [16.0, 4.0]) and np.allclose(A - B, fA_d - fB_d)
    # share 0, no valve pinned, or a pinned chamber already below its target: eq. (13)
    for args in ((pinned, 0.0, big, unit), (np.zeros(4), 1.0, big, unit)):
        A, B = hand_over_pinned_exhaust(fA, fB, fA_d, fB_d, *args)
        assert np.array_equal(A, fA_d) and np.array_equal(B, fB_d)
    A, B = hand_over_pinned_exhaust(fA_d - 5.0, fB_d - 5.0, fA_d, fB_d, -np.ones(4), 1.0, big,
                                    unit)
    assert np.array_equal(A, fA_d) and np.array_equal(B, fB_d)
