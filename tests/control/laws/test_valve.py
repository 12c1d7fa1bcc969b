"""Tests of the servovalve flow maps (eqs. 20-25) and their fitting (eqs. 21-22)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from control.laws.valve import (
    PUBLISHED_FESTO_MPYE_LF,
    FlowSurface,
    ValveMap,
    bench_cases,
    fit_surface,
    map_from_points,
    offset_voltage,
    predict_voltage,
    published_festo_mpye_lf,
    rms_voltage_error,
    spool_voltages,
)
from control.params.physical import KG_S_PER_SLPM, P_ATM_PA, P_SUPPLY_PA

PACKED = PUBLISHED_FESTO_MPYE_LF.pack()
G_S = 1e-3  # kg/s per g/s
NOISE_V = 0.02


# Independent transcriptions of eqs. 20 and 24 with the reading of physics.md.
def eq20(m_g_s, p_c_pa, p_s_pa=P_SUPPLY_PA, c=(1.41, 0.351, -0.0319), q=(1.30, 0.530)):
    p = p_c_pa / p_s_pa
    den = 1.0 - p**2.8
    return c[0] * m_g_s**2 / den ** q[0] + c[1] * m_g_s**0.2 / den ** q[1] + c[2] * m_g_s**0.2


D_SWAPPED = (0.0109, 6.77e-6, 3.02e-5, -0.00737, -0.0135, 0.157, -0.109)
R_PUB = (0.757, 1.50, 0.233, 0.963)


def eq24(m_slpm, p_c_pa, d=D_SWAPPED, r=R_PUB):
    p = P_ATM_PA / p_c_pa
    d1, d2 = 1.0 - p**1.4, 1.0 - p**2.8
    return (
        d[0] * m_slpm / d1 ** r[0]
        + d[1] * m_slpm**2 / d1 ** r[1]
        + d[2] * m_slpm**2 / d2 ** r[2]
        + d[3] * m_slpm / d2 ** r[3]
        + d[4] * m_slpm
        + d[5] * m_slpm**0.5
        + d[6] * m_slpm**0.25
    )


def _u(mdot_kg_s: float, p_c_pa: float, packed: np.ndarray = PACKED) -> float:
    return float(spool_voltages(np.array([mdot_kg_s]), np.array([p_c_pa]), P_SUPPLY_PA, packed)[0])


# ------------------------------------------------------------------ published preset


def test_offset_voltage_matches_the_equations_as_written():
    m_g = np.array([0.1, 0.7, 1.5])
    p_c = np.array([1.2e5, 3.0e5, 6.0e5])
    got = offset_voltage(PUBLISHED_FESTO_MPYE_LF.inflow, m_g * G_S, p_c, P_SUPPLY_PA)
    np.testing.assert_allclose(got, eq20(m_g, p_c), rtol=1e-12)
    m_l = np.array([5.0, 100.0, 300.0])
    got = offset_voltage(PUBLISHED_FESTO_MPYE_LF.outflow, m_l * KG_S_PER_SLPM, p_c)
    np.testing.assert_allclose(got, eq24(m_l, p_c), rtol=1e-12)


def test_published_inflow_at_atmospheric_chamber():
    # physics.md: about 0.70 g/s at 1 V and 1.81 g/s at 5 V (offset from 5 V).
    m1 = brentq(lambda m: _u(m, P_ATM_PA) - 6.0, 1e-6, 5e-3)
    m5 = brentq(lambda m: _u(m, P_ATM_PA) - 9.999, 1e-6, 5e-3)
    assert m1 / G_S == pytest.approx(0.70, abs=0.015)
    assert m5 / G_S == pytest.approx(1.81, abs=0.015)


def test_published_inflow_diverges_near_supply_and_saturates():
    # The same 0.5 g/s needs more voltage as the chamber nears supply pressure.
    volts = [_u(0.5 * G_S, r * P_SUPPLY_PA) for r in (0.2, 0.6, 0.9, 0.99)]
    assert np.all(np.diff(volts) > 0)
    assert _u(0.5 * G_S, P_SUPPLY_PA) == 10.0
    assert _u(0.5 * G_S, 2 * P_SUPPLY_PA) == 10.0


@pytest.mark.parametrize("p_c_kpa", [200, 300, 500, 780])
def test_published_outflow_monotonic_and_positive_with_the_swap(p_c_kpa):
    m_slpm = np.linspace(1.0, 405.0, 800)
    off = eq24(m_slpm, p_c_kpa * 1e3)
    assert np.all(off > 0)
    assert np.all(np.diff(off) > 0)
    # physics.md: 1 V passes about 95-155 SLPM, 5 V about 320-405 SLPM (200-780 kPa).
    m1 = brentq(lambda m: 5.0 - _u(-m * KG_S_PER_SLPM, p_c_kpa * 1e3) - 1.0, 1.0, 1e3)
    m5 = brentq(lambda m: 5.0 - _u(-m * KG_S_PER_SLPM, p_c_kpa * 1e3) - 4.999, 1.0, 1e3)
    assert 90.0 <= m1 <= 160.0
    assert 315.0 <= m5 <= 410.0


def test_as_printed_outflow_is_not_a_valve_map():
    printed = published_festo_mpye_lf(as_printed=True)
    assert printed.outflow.coef[5:] == (-0.109, 0.157)
    assert PUBLISHED_FESTO_MPYE_LF.outflow.coef[5:] == (0.157, -0.109)
    m_slpm = np.linspace(1.0, 405.0, 800)
    broken = 0
    for p_c_kpa in (200, 300, 500, 780):
        off = offset_voltage(printed.outflow, m_slpm * KG_S_PER_SLPM, np.full(800, p_c_kpa * 1e3))
        broken += int(np.any(off < 0) or np.any(np.diff(off) < 0))
    assert broken == 4


# ------------------------------------------------------------------ spool_voltages


def test_spool_voltages_direction_zero_and_saturation():
    mdot = np.array([1e-3, -50 * KG_S_PER_SLPM, 0.0, 0.5, -0.5])
    p_c = np.full(5, 3e5)
    u = spool_voltages(mdot, p_c, P_SUPPLY_PA, PACKED)
    assert u[0] > 5.0
    assert u[1] < 5.0
    assert u[2] == 5.0
    assert u[3] == 10.0
    assert u[4] == 0.0
    # values from the closed forms
    assert u[0] == pytest.approx(5.0 + eq20(1.0, 3e5), rel=1e-12)
    assert u[1] == pytest.approx(5.0 - eq24(50.0, 3e5), rel=1e-12)


@pytest.mark.parametrize("p_c_pa", [P_ATM_PA, 1.05e5, 2e5, 4e5, 6e5, 7.5e5])
def test_spool_voltages_monotonic_in_flow_magnitude(p_c_pa):
    m = np.linspace(0.0, 20e-3, 4001)
    p = np.full_like(m, p_c_pa)
    u_in = spool_voltages(m, p, P_SUPPLY_PA, PACKED)
    u_out = spool_voltages(-m, p, P_SUPPLY_PA, PACKED)
    assert np.all(np.diff(u_in) >= 0.0)
    assert np.all(np.diff(u_out) <= 0.0)
    assert np.all((u_in >= 5.0) & (u_in <= 10.0))
    assert np.all((u_out >= 0.0) & (u_out <= 5.0))


def test_spool_voltages_agrees_with_numpy_prediction():
    rng = np.random.default_rng(3)
    m = rng.uniform(1e-5, 4e-3, 200)
    p_c = rng.uniform(1.1e5, 7.5e5, 200)
    np.testing.assert_allclose(
        spool_voltages(m, p_c, P_SUPPLY_PA, PACKED),
        predict_voltage(PUBLISHED_FESTO_MPYE_LF, "in", m, p_c, P_SUPPLY_PA),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        spool_voltages(-m, p_c, P_SUPPLY_PA, PACKED),
        predict_voltage(PUBLISHED_FESTO_MPYE_LF, "out", m, p_c, P_SUPPLY_PA),
        rtol=1e-12,
    )


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(mdot=finite, p_c=finite, p_s=finite, as_printed=st.booleans())
def test_spool_voltages_never_nan(mdot, p_c, p_s, as_printed):
    packed = published_festo_mpye_lf(as_printed).pack() if as_printed else PACKED
    u = spool_voltages(np.array([mdot, -mdot]), np.array([p_c, p_c]), p_s, packed)
    assert np.all(np.isfinite(u))
    assert np.all((u >= 0.0) & (u <= 10.0))


# ------------------------------------------------------------------ serialisation


def test_json_round_trip():
    text = PUBLISHED_FESTO_MPYE_LF.to_json()
    data = json.loads(text)
    assert data["inflow"]["c"] == [1.41, 0.351, -0.0319]
    assert data["outflow"]["r"] == list(R_PUB)
    back = ValveMap.from_json(text)
    assert back == PUBLISHED_FESTO_MPYE_LF
    np.testing.assert_array_equal(back.pack(), PACKED)
    with pytest.raises(ValueError):
        ValveMap.from_json(json.dumps({"format": "other"}))
    with pytest.raises(ValueError):
        FlowSurface("in", (1.0, 2.0), (1.0, 1.0), "g/s", "p_c/p_supply")


# ------------------------------------------------------------------ fitting


def _sample(direction: str, n: int, rng: np.random.Generator, noise_v: float):
    """Points on the published surfaces (closed forms above) with voltage noise."""
    m_list, p_list, u_list = [], [], []
    while len(m_list) < n:
        if direction == "in":
            m_g = rng.uniform(0.0, 2.0)
            p_c = rng.uniform(P_ATM_PA, 0.9 * P_SUPPLY_PA)
            off, m_kg = eq20(m_g, p_c), m_g * G_S
        else:
            m_l = rng.uniform(0.0, 420.0)
            p_c = rng.uniform(1.5e5, 7.8e5)
            off, m_kg = eq24(m_l, p_c), m_l * KG_S_PER_SLPM
        if 0.1 < off < 4.9:
            m_list.append(m_kg)
            p_list.append(p_c)
            u_list.append(off)
    u = np.array(u_list)
    return np.array(m_list), np.array(p_list), u, u + rng.normal(0.0, noise_v, n)


@pytest.mark.parametrize(
    ("direction", "guess", "unit"),
    [
        ("in", (3.0, 3.0), "g/s"),
        ("in", (0.05, 3.5), "SLPM"),
        ("out", (3.0, 3.0, 3.0, 3.0), "SLPM"),
        ("out", (0.1, 0.1, 0.1, 0.1), "g/s"),
    ],
)
def test_fit_recovers_the_surface_from_a_poor_guess(direction, guess, unit):
    rng = np.random.default_rng(11)
    m, p_c, _, u_noisy = _sample(direction, 300, rng, NOISE_V)
    fit = fit_surface(direction, m, p_c, P_SUPPLY_PA, u_noisy, expo0=guess, flow_unit=unit)
    assert fit.converged
    assert fit.surface.flow_unit == unit
    assert fit.rms_v < 1.2 * NOISE_V
    # held-out points, compared with the noise-free truth
    m_t, p_t, u_true, _ = _sample(direction, 300, rng, NOISE_V)
    pred = offset_voltage(fit.surface, m_t, p_t, P_SUPPLY_PA)
    assert np.sqrt(np.mean((pred - u_true) ** 2)) < 0.5 * NOISE_V


def test_fit_without_noise_is_exact():
    rng = np.random.default_rng(5)
    m, p_c, u, _ = _sample("in", 80, rng, 0.0)
    fit = fit_surface("in", m, p_c, P_SUPPLY_PA, u, expo0=(3.0, 3.0))
    assert fit.rms_v < 1e-6
    np.testing.assert_allclose(fit.surface.coef, (1.41, 0.351, -0.0319), rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(fit.surface.expo, (1.30, 0.530), rtol=1e-3)


def test_fit_rejects_too_few_points():
    with pytest.raises(ValueError, match="cannot determine"):
        fit_surface("out", np.ones(5), np.full(5, 3e5), P_SUPPLY_PA, np.ones(5))


def test_map_from_points_and_held_out_error():
    rng = np.random.default_rng(21)
    points = []
    for direction in ("in", "out"):
        m, p_c, _, u_noisy = _sample(direction, 200, rng, NOISE_V)
        sign = 1.0 if direction == "in" else -1.0
        points += [
            (direction, 5.0 + sign * u, pc, P_SUPPLY_PA, mm)
            for mm, pc, u in zip(m, p_c, u_noisy, strict=True)
        ]
    vmap, report = map_from_points(points, name="test", metadata={"source": "synthetic"})
    assert report["in"]["n_points"] == 200
    assert report["out"]["n_points"] == 200
    assert report["rms_v"] < 1.2 * NOISE_V
    assert vmap.metadata["source"] == "synthetic"
    assert ValveMap.from_json(vmap.to_json()) == vmap
    held_out = []
    for direction in ("in", "out"):
        m, p_c, u, _ = _sample(direction, 200, rng, 0.0)
        sign = 1.0 if direction == "in" else -1.0
        held_out += [
            (direction, 5.0 + sign * uu, pc, P_SUPPLY_PA, mm)
            for mm, pc, uu in zip(m, p_c, u, strict=True)
        ]
    assert rms_voltage_error(vmap, held_out) < 0.5 * NOISE_V
    # the published map itself is the truth here
    assert rms_voltage_error(PUBLISHED_FESTO_MPYE_LF, held_out) < 1e-9


def test_bench_cases_run():
    cases = bench_cases()
    assert cases
    for name, fn in cases:
        assert "spool_voltages" in name
        u = fn()
        assert u.shape == (8,)
        assert np.all((u >= 0.0) & (u <= 10.0))


@pytest.mark.parametrize("p_c_pa", [P_ATM_PA, 0.5 * P_ATM_PA, 1.0, -1e5])
def test_outflow_at_or_below_atmosphere_stays_finite_and_saturates(p_c_pa):
    # p_atm / p_c >= 1: the required voltage diverges; the clamp saturates it instead.
    u = spool_voltages(
        -np.array([1e-3, 100 * KG_S_PER_SLPM, 1.0]), np.full(3, p_c_pa), P_SUPPLY_PA, PACKED
    )
    assert np.all(np.isfinite(u))
    assert np.all((u >= 0.0) & (u <= 5.0))
    assert u[1] == 0.0 and u[2] == 0.0
