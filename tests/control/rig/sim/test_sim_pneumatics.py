"""ISO 6358 valves, spool overlap, chamber filling and leakage of the simulated plant."""

import math

import numpy as np
import pytest

from control.rig.sim import pneumatics as pn
from control.rig.sim.params import SimConfig

RHO0 = 1.185
T0 = 293.15
C = 1.45e-8
B = 0.3


def iso_reference(C, b, p_up, p_dn, T=293.15):
    """ISO 6358 written out independently (no laminar segment)."""
    r = p_dn / p_up
    m_star = C * RHO0 * p_up * math.sqrt(T0 / T)
    if r <= b:
        return m_star
    return m_star * math.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)


def test_choked_flow_is_linear_in_upstream_pressure():
    for p_up in (3e5, 5e5, 8e5):
        m, d_up, d_dn = pn.iso6358_flow(C, B, 0.999, p_up, 0.25 * p_up, T0, RHO0, T0)
        assert m == pytest.approx(C * RHO0 * p_up)
        assert d_up == pytest.approx(C * RHO0)
        assert d_dn == 0.0


@pytest.mark.parametrize("r", [0.1, 0.3, 0.45, 0.7, 0.9, 0.99, 0.998])
def test_flow_matches_iso6358_below_laminar_segment(r):
    p_up = 6e5
    m, _, _ = pn.iso6358_flow(C, B, 0.999, p_up, r * p_up, T0, RHO0, T0)
    assert m == pytest.approx(iso_reference(C, B, p_up, r * p_up), rel=1e-12)


def test_laminar_segment_is_continuous_linear_and_zero_at_equal_pressure():
    p_up, r_lam = 6e5, 0.999
    m_edge = iso_reference(C, B, p_up, r_lam * p_up)
    m_in, _, _ = pn.iso6358_flow(C, B, r_lam, p_up, r_lam * p_up * (1 + 1e-12), T0, RHO0, T0)
    assert m_in == pytest.approx(m_edge, rel=1e-6)
    m_half, _, _ = pn.iso6358_flow(C, B, r_lam, p_up, p_up * (1 - (1 - r_lam) / 2), T0, RHO0, T0)
    assert m_half == pytest.approx(m_edge / 2, rel=1e-9)
    m_eq, _, _ = pn.iso6358_flow(C, B, r_lam, p_up, p_up, T0, RHO0, T0)
    assert m_eq == 0.0


@pytest.mark.parametrize("r", [0.2, 0.5, 0.8, 0.995, 0.9995])
def test_flow_derivatives_match_finite_differences(r):
    p_up = 5e5
    p_dn = r * p_up
    _, d_up, d_dn = pn.iso6358_flow(C, B, 0.999, p_up, p_dn, T0, RHO0, T0)
    h = 1e-3
    f = lambda a, b: pn.iso6358_flow(C, B, 0.999, a, b, T0, RHO0, T0)[0]  # noqa: E731
    assert d_up == pytest.approx((f(p_up + h, p_dn) - f(p_up - h, p_dn)) / (2 * h), rel=1e-5,
                                 abs=1e-14)
    assert d_dn == pytest.approx((f(p_up, p_dn + h) - f(p_up, p_dn - h)) / (2 * h), rel=1e-5,
                                 abs=1e-14)


def test_restriction_flow_is_antisymmetric():
    a = pn.restriction_flow(C, B, 0.999, 4e5, 2e5, T0, RHO0, T0)
    b = pn.restriction_flow(C, B, 0.999, 2e5, 4e5, T0, RHO0, T0)
    assert a[0] == pytest.approx(-b[0])
    # m_b(p1, p2) = -m_a(p2, p1), so each slope is minus the other one's
    assert a[1] == pytest.approx(-b[2]) and a[2] == pytest.approx(-b[1])


def test_overlap_is_a_dead_band_and_full_stroke_opens_fully():
    overlap, ramp = 0.04, 0.02
    for x in np.linspace(-overlap, overlap, 21):
        assert pn.opening(x, overlap, ramp) == (0.0, 0.0)
    assert pn.opening(1.0, overlap, ramp) == pytest.approx((1.0, 0.0))
    assert pn.opening(-1.0, overlap, ramp) == pytest.approx((0.0, 1.0))
    xs = np.linspace(0.0, 1.0, 201)
    a_s = np.array([pn.opening(x, overlap, ramp)[0] for x in xs])
    assert np.all(np.diff(a_s) >= 0.0)
    # linear beyond the rounded edge: equal steps give equal increments
    assert pn.opening(0.6, overlap, ramp)[0] - pn.opening(0.5, overlap, ramp)[0] == \
        pytest.approx(pn.opening(0.9, overlap, ramp)[0] - pn.opening(0.8, overlap, ramp)[0])


def test_spool_is_second_order_with_its_natural_frequency():
    wn, zeta, dt = 2 * np.pi * 100.0, 0.7, 1e-6
    x = v = 0.0
    xs = []
    for _ in range(20000):
        x, v = pn.spool_step(dt, 6.0, x, v, wn, zeta)  # step to x_cmd = 0.2
        xs.append(x)
    xs = np.array(xs)
    # overshoot of a second-order step: exp(-zeta pi / sqrt(1 - zeta^2))
    overshoot = xs.max() / 0.2 - 1.0
    assert overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)),
                                      abs=2e-3)
    assert xs[-1] == pytest.approx(0.2, rel=1e-4)


def _single_chamber(V_m3, u_v, p0_pa, n_ms, p_sup, leak=0.0, cfg=None, dt=1e-4):
    cfg = cfg or SimConfig()
    pp = pn.pack_pneumatic_params(cfg.gas, cfg.valve)
    u = np.array([u_v])
    spool = np.array([[(u_v - 5.0) / 5.0, 0.0]])
    buf = np.full((1, 1), spool[0, 0])
    p = np.array([p0_pa])
    V = np.array([V_m3])
    one = np.ones(1)
    Cl = np.full(1, leak)
    out = [np.zeros(1) for _ in range(3)]
    trace = []
    k = 0
    n = round(1e-3 / dt)
    for _ in range(n_ms):
        k, _ = pn.run_fixed_volume(n, dt, u, spool, buf, k, 0, p, V, p_sup, one, Cl, Cl,
                                   1.0, np.zeros(1, np.int64), pp, *out)
        trace.append(p[0])
    return np.array(trace), out[0][0]


def test_filling_170_cm3_reaches_95_percent_of_supply_in_about_90_ms():
    p_sup = 690e3 + 101325.0
    trace, _ = _single_chamber(170e-6, 10.0, 101325.0, 300, p_sup)
    t95_ms = int(np.argmax(trace >= 0.95 * p_sup)) + 1
    assert 0.7 * 90 <= t95_ms <= 1.3 * 90
    assert trace.max() <= p_sup * (1 + 1e-9)  # never above supply
    assert np.all(np.diff(trace) >= 0)


def test_integration_converges_with_the_substep():
    p_sup = 790e3
    fine, _ = _single_chamber(170e-6, 9.0, 101325.0, 60, p_sup, dt=1e-5)
    coarse, _ = _single_chamber(170e-6, 9.0, 101325.0, 60, p_sup, dt=1e-4)
    assert np.max(np.abs(coarse - fine)) < 0.01 * p_sup


def test_centred_valve_without_leakage_holds_pressure_exactly():
    trace, _ = _single_chamber(170e-6, 5.0, 3e5, 200, 790e3, leak=0.0)
    assert np.all(trace == 3e5)


def test_centred_valve_changes_pressure_only_by_leakage():
    """dp/dt equals (R T / V) (k_fill m_in - k_exh m_out) of the two leak paths alone."""
    cfg = SimConfig()
    p0, p_sup, V, Cl = 3e5, 790e3, 170e-6, 3e-10
    trace, m_leak = _single_chamber(V, 5.0, p0, 1, p_sup, leak=Cl)
    m_in = iso_reference(Cl, cfg.valve.b, p_sup, p0)
    m_out = iso_reference(Cl, cfg.valve.b, p0, cfg.gas.p_atm_pa)
    RT = cfg.gas.R_j_kg_k * cfg.gas.T_k
    dp_expected = RT / V * (cfg.gas.k_fill * m_in - cfg.gas.k_exhaust * m_out) * 1e-3
    assert trace[0] - p0 == pytest.approx(dp_expected, rel=0.02)
    assert m_leak == pytest.approx(m_in - m_out, rel=0.02)
    # leakage from supply into the chamber dominates here: it slowly rises
    assert trace[0] > p0


def test_pressure_is_clamped_above_zero():
    cfg = SimConfig()
    pp = pn.pack_pneumatic_params(cfg.gas, cfg.valve)
    # an outflow far larger than the chamber holds, with no slope to stabilize it
    p_new = pn.chamber_step(1e-3, 2e5, 1e-5, 0.0, -1.0, 0.0, pp)
    assert p_new == cfg.gas.p_min_pa
    # a closed chamber follows the polytrope p V^k_c = const
    p1 = pn.chamber_step(1e-4, 2e5, 1e-4, -5e-4, 0.0, 0.0, pp)  # V shrinks by 0.05 %
    assert p1 == pytest.approx(2e5 * (1.0 / (1 - 5e-4)) ** cfg.gas.k_compress, rel=1e-9)
    p2 = pn.chamber_step(1e-3, 2e5, 1e-4, 0.5, 0.0, 0.0, pp)  # V grows fivefold
    assert p2 == pytest.approx(2e5 * 6.0 ** -cfg.gas.k_compress, rel=1e-9)
