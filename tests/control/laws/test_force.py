"""Tests of the force law: chamber dynamics (14, 16), mass flows (17), leakage (18), errors (19)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from control.laws.chambers import desired_chamber_forces
from control.laws.force import (
    bench_cases,
    chamber_force_rate,
    chamber_forces_from_pressure,
    chamber_volumes,
    force_errors,
    interleave,
    leak_update,
    mass_flows,
    pressure_prefilter,
)
from control.params.gains import leak_phi_for_bandwidth
from control.params.physical import K_AIR, P_ATM_PA, R_AIR_J_KG_K, T_AIR_K

K, R, T = K_AIR, R_AIR_J_KG_K, T_AIR_K
# The paper's test cylinder (section 4.2): 5.08 cm bore, 7.62 cm stroke; a 16 mm rod.
A_A = np.pi * 0.0254**2
A_B = A_A - np.pi * 0.008**2
STROKE = 0.0762
L_RETRACTED = 0.20
V_DEAD_A, V_DEAD_B = 8.0e-5, 1.1e-4  # m^3: 157 and 182 cm^3 near the paper's rod position


def _vols(l_m: np.ndarray, ldot: np.ndarray):
    n = l_m.size
    return chamber_volumes(
        l_m, ldot, np.full(n, L_RETRACTED), np.full(n, STROKE), np.full(n, A_A), np.full(n, A_B),
        np.full(n, V_DEAD_A), np.full(n, V_DEAD_B),
    )  # fmt: skip


def test_volumes_grow_on_the_cap_side_with_extension() -> None:
    l_m = np.array([0.19, 0.20, 0.23, 0.2762, 0.30])
    V_A, V_B, Vd_A, Vd_B = _vols(l_m, np.full(5, 0.1))
    x_p = np.clip(l_m - L_RETRACTED, 0.0, STROKE)
    assert V_A == pytest.approx(V_DEAD_A + A_A * x_p)
    assert V_B == pytest.approx(V_DEAD_B + A_B * (STROKE - x_p))
    assert V_A[0] == pytest.approx(V_DEAD_A) and V_B[-1] == pytest.approx(V_DEAD_B)
    assert Vd_A == pytest.approx(np.full(5, A_A * 0.1))
    assert Vd_B == pytest.approx(np.full(5, -A_B * 0.1))
    # The rates are the time derivatives of the volumes (inside the stroke).
    h = 1e-6
    Vp = _vols(np.array([0.23 + h]), np.zeros(1))
    Vm = _vols(np.array([0.23 - h]), np.zeros(1))
    assert (Vp[0] - Vm[0]) / (2 * h) == pytest.approx(Vd_A[2] / 0.1)
    assert (Vp[1] - Vm[1]) / (2 * h) == pytest.approx(Vd_B[2] / 0.1)


def test_pressure_to_force_and_channel_order() -> None:
    p = np.array([2e5, 1.5e5, 3e5, 1.2e5])
    a_A = np.array([2e-3, 1e-3])
    a_B = np.array([1.8e-3, 0.9e-3])
    f_A, f_B = chamber_forces_from_pressure(p, a_A, a_B)
    assert f_A == pytest.approx([400.0, 300.0]) and f_B == pytest.approx([270.0, 108.0])
    assert interleave(f_A, f_B) == pytest.approx([400.0, 270.0, 300.0, 108.0])
    ft_A, ft_B = force_errors(f_A, f_B, f_A - 1.0, f_B + 2.0)
    assert ft_A == pytest.approx([1.0, 1.0]) and ft_B == pytest.approx([-2.0, -2.0])


def test_closed_chamber_compresses_adiabatically() -> None:
    """With no flow eq. (14) keeps p V^k constant: f V^k = const for f = p a."""
    f0 = np.array([P_ATM_PA * 2.0 * A_A])

    def rhs(t, y):
        l_m = np.array([0.21 + 0.05 * np.sin(3.0 * t)])
        ldot = np.array([0.15 * np.cos(3.0 * t)])
        V_A, _, Vd_A, _ = _vols(l_m, ldot)
        return chamber_force_rate(y, np.zeros(1), np.zeros(1), np.full(1, A_A), V_A, Vd_A, K, R, T)

    sol = scipy.integrate.solve_ivp(rhs, (0.0, 1.0), f0, rtol=1e-10, atol=1e-10, dense_output=True)
    V0 = _vols(np.array([0.21]), np.zeros(1))[0][0]
    for t in np.linspace(0.0, 1.0, 11):
        V_A = _vols(np.array([0.21 + 0.05 * np.sin(3.0 * t)]), np.zeros(1))[0][0]
        assert sol.sol(t)[0] * V_A**K == pytest.approx(f0[0] * V0**K, rel=1e-7)


def test_filling_a_fixed_chamber_matches_the_gas_law() -> None:
    """Fixed volume: f_dot = k R T a mdot / V (dp/dt = k R T mdot / V times the area)."""
    V = np.array([1.6e-4])
    out = chamber_force_rate(
        np.array([300.0]), np.array([1e-3]), np.array([2e-4]), np.array([A_A]), V,
        np.zeros(1), K, R, T,
    )  # fmt: skip
    assert out[0] == pytest.approx(K * R * T * 1.2e-3 / V[0] * A_A)


def test_mass_flow_law_gives_first_order_error_dynamics() -> None:
    """Eq. (17) in eqs. (14, 16) with l_hat = l: f~_dot = -Omega f~ -/+ Psi^-1 J_c J_e^-1 s."""
    rng = np.random.default_rng(11)
    n = 4
    for _ in range(50):
        l_m = L_RETRACTED + rng.uniform(0.0, STROKE, n)
        ldot = rng.normal(scale=0.2, size=n)
        V_A, V_B, Vd_A, Vd_B = _vols(l_m, ldot)
        f_A = rng.uniform(200.0, 900.0, n)
        f_B = rng.uniform(200.0, 900.0, n)
        f_A_d = f_A + rng.normal(scale=20.0, size=n)
        f_B_d = f_B + rng.normal(scale=20.0, size=n)
        fd_A_d = rng.normal(scale=300.0, size=n)
        fd_B_d = rng.normal(scale=300.0, size=n)
        leak_A = rng.normal(scale=3e-4, size=n)
        leak_B = rng.normal(scale=3e-4, size=n)
        c = rng.normal(scale=0.05, size=n)
        Psi = rng.uniform(1e-3, 1e-1, n)
        Omega = rng.uniform(20.0, 300.0, n)
        a_A = np.full(n, A_A)
        a_B = np.full(n, A_B)
        mdot_A, mdot_B = mass_flows(
            f_A, f_B, f_A_d, f_B_d, fd_A_d, fd_B_d, V_A, V_B, Vd_A, Vd_B, a_A, a_B,
            leak_A, leak_B, c, Psi, Omega, K, R, T,
        )  # fmt: skip
        fdot_A = chamber_force_rate(f_A, mdot_A, leak_A, a_A, V_A, Vd_A, K, R, T)
        fdot_B = chamber_force_rate(f_B, mdot_B, leak_B, a_B, V_B, Vd_B, K, R, T)
        assert fdot_A - fd_A_d == pytest.approx(-Omega * (f_A - f_A_d) - c / Psi, rel=1e-8)
        assert fdot_B - fd_B_d == pytest.approx(-Omega * (f_B - f_B_d) + c / Psi, rel=1e-8)


def test_force_error_decays_exponentially_in_continuous_time() -> None:
    """A moving piston tracking a 2 Hz, 50 N peak-to-peak net force: f~(t) from closed form."""
    Omega = np.array([80.0])
    Psi = np.array([0.02])
    c = np.array([0.03])  # constant J_c J_e^-1 s, m/s
    leak = np.array([2e-4]), np.array([-1e-4])
    f_0 = np.array([P_ATM_PA * A_B * 1.1])
    f_atm = np.array([P_ATM_PA * (A_A - A_B)])

    def desired(t):
        fn = np.array([25.0 * np.sin(4 * np.pi * t)])
        fdn = np.array([100.0 * np.pi * np.cos(4 * np.pi * t)])
        return desired_chamber_forces(fn, fdn, f_0, f_atm, 0.05)

    def piston(t):
        l_m = np.array([L_RETRACTED + 0.04 + 0.02 * np.sin(3 * np.pi * t)])
        ldot = np.array([0.06 * np.pi * np.cos(3 * np.pi * t)])
        return _vols(l_m, ldot)

    def rhs(t, y):
        f_A, f_B = y[:1], y[1:]
        f_A_d, f_B_d, fd_A, fd_B = desired(t)
        V_A, V_B, Vd_A, Vd_B = piston(t)
        a_A, a_B = np.full(1, A_A), np.full(1, A_B)
        m_A, m_B = mass_flows(
            f_A, f_B, f_A_d, f_B_d, fd_A, fd_B, V_A, V_B, Vd_A, Vd_B, a_A, a_B,
            leak[0], leak[1], c, Psi, Omega, K, R, T,
        )  # fmt: skip
        return np.concatenate([
            chamber_force_rate(f_A, m_A, leak[0], a_A, V_A, Vd_A, K, R, T),
            chamber_force_rate(f_B, m_B, leak[1], a_B, V_B, Vd_B, K, R, T),
        ])  # fmt: skip

    d0 = desired(0.0)
    e0 = np.array([8.0, -5.0])
    sol = scipy.integrate.solve_ivp(
        rhs, (0.0, 0.1), np.array([d0[0][0], d0[1][0]]) + e0, rtol=1e-10, atol=1e-8,
        dense_output=True,
    )  # fmt: skip
    bias = np.array([-1.0, 1.0]) * c[0] / Psi[0] / Omega[0]  # steady error from the coupling
    for t in np.linspace(0.0, 0.1, 21):
        d = desired(t)
        err = sol.sol(t) - np.array([d[0][0], d[1][0]])
        expect = bias + (e0 - bias) * np.exp(-Omega[0] * t)
        assert err == pytest.approx(expect, abs=1e-5)


def _leak_run(Phi_scale: float, T_s: float = 4.0, l_bound: float = np.inf):
    """1 kHz controller on two cylinders with unknown constant leaks; plant at 0.1 ms."""
    n = 2
    dt, sub = 1e-3, 10
    a_A, a_B = np.full(n, A_A), np.full(n, A_B)
    leak_A = np.array([3e-4, -2e-4])  # kg/s into each chamber
    leak_B = np.array([-1e-4, 2.5e-4])
    Omega = np.full(n, 100.0)
    Psi = np.full(n, 0.01)
    # Phi from the leak loop's natural frequency (control.params.gains): 20 rad/s.
    Phi = np.full(n, leak_phi_for_bandwidth(20.0, Omega[0], A_A / 1.6e-4) * Phi_scale)
    f_0 = np.full(n, P_ATM_PA * A_B * 1.1)
    f_atm = np.full(n, P_ATM_PA * (A_A - A_B))
    c = np.zeros(n)
    l_hat_A = np.zeros(n)
    l_hat_B = np.zeros(n)

    def desired(t):
        fn = np.array([25.0 * np.sin(2 * np.pi * t), -15.0 + 10.0 * np.cos(3 * np.pi * t)])
        fdn = np.array(
            [50.0 * np.pi * np.cos(2 * np.pi * t), -30.0 * np.pi * np.sin(3 * np.pi * t)]
        )
        return desired_chamber_forces(fn, fdn, f_0, f_atm, 0.05)

    def piston(t):
        l_m = L_RETRACTED + 0.035 + 0.02 * np.array([np.sin(np.pi * t), np.cos(1.3 * np.pi * t)])
        ldot = 0.02 * np.pi * np.array([np.cos(np.pi * t), -1.3 * np.sin(1.3 * np.pi * t)])
        return _vols(l_m, ldot)

    d0 = desired(0.0)
    f_A, f_B = d0[0].copy(), d0[1].copy()
    steps = round(T_s / dt)
    log_ft = np.empty((steps, 2 * n))
    log_l = np.empty((steps, 2 * n))
    log_aV = np.empty((steps, 2 * n))
    for k in range(steps):
        t = k * dt
        f_A_d, f_B_d, fd_A, fd_B = desired(t)
        V_A, V_B, Vd_A, Vd_B = piston(t)
        ft_A, ft_B = force_errors(f_A, f_B, f_A_d, f_B_d)
        log_ft[k] = np.concatenate([ft_A, ft_B])
        log_l[k] = np.concatenate([l_hat_A, l_hat_B])
        log_aV[k] = np.concatenate([a_A / V_A, a_B / V_B])
        m_A, m_B = mass_flows(
            f_A, f_B, f_A_d, f_B_d, fd_A, fd_B, V_A, V_B, Vd_A, Vd_B, a_A, a_B,
            l_hat_A, l_hat_B, c, Psi, Omega, K, R, T,
        )  # fmt: skip
        l_hat_A, l_hat_B = leak_update(
            l_hat_A, l_hat_B, ft_A, ft_B, V_A, V_B, a_A, a_B, Phi, Omega, K, R, T,
            -l_bound, l_bound, dt,
        )  # fmt: skip
        for j in range(sub):  # ideal valves: the commanded flow, held over the tick
            V_A, V_B, Vd_A, Vd_B = piston(t + j * dt / sub)
            f_A = f_A + dt / sub * chamber_force_rate(f_A, m_A, leak_A, a_A, V_A, Vd_A, K, R, T)
            f_B = f_B + dt / sub * chamber_force_rate(f_B, m_B, leak_B, a_B, V_B, Vd_B, K, R, T)
    return log_ft, log_l, np.concatenate([leak_A, leak_B]), log_aV


def test_leak_estimate_converges_and_mean_force_error_vanishes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    ft, l_hat, l_true, aV = _leak_run(1.0)
    ft_off, *_ = _leak_run(1e12, T_s=2.0)  # Phi huge: l_hat stays at zero
    last = slice(-1000, None)
    bias_off = np.mean(ft_off[last], axis=0)
    mean_on = np.mean(ft[last], axis=0)
    with capsys.disabled():
        print(
            "\n  mean force error, last 1 s (N): no leak adaptation "
            + np.array2string(bias_off, precision=2)
            + ", with eq. (18) "
            + np.array2string(mean_on, precision=4)
            + "\n  l_hat / l_true at 4 s: "
            + np.array2string(l_hat[-1] / l_true, precision=4)
        )
    # Without adaptation each leak leaves a steady error near +(k R T a / V) l / Omega.
    assert np.all(np.abs(bias_off) > 1.0)
    assert np.all(np.sign(bias_off) == np.sign(l_true))
    assert l_hat[-1] == pytest.approx(l_true, rel=0.02)
    # The leak error decays at the slow pole Phi was designed for (gains: 20 rad/s at
    # a / V = 12.5 1/m), scaled to each chamber's own mean a / V: omega_l ~ a / V.
    t = np.arange(len(l_hat)) * 1e-3
    sel = (t > 0.4) & (t < 1.6)
    Omega = 100.0
    for j in range(4):
        slope = np.polyfit(t[sel], np.log(np.abs(l_hat[sel, j] - l_true[j])), 1)[0]
        w_l = 20.0 * np.mean(aV[sel, j]) / (A_A / 1.6e-4)
        slow = Omega / 2 - np.sqrt(Omega**2 / 4 - w_l**2)
        assert -slope == pytest.approx(slow, rel=0.15)
    assert np.all(np.abs(mean_on) < 0.02 * np.abs(bias_off))


def test_leak_estimate_respects_its_bound() -> None:
    bound = 1.5e-4  # below two of the true leaks
    _, l_hat, l_true, _ = _leak_run(1.0, T_s=2.0, l_bound=bound)
    assert np.all(np.abs(l_hat) <= bound)
    saturated = np.abs(l_true) > bound
    assert l_hat[-1][saturated] == pytest.approx(np.sign(l_true[saturated]) * bound)
    assert l_hat[-1][~saturated] == pytest.approx(l_true[~saturated], rel=0.05)


def test_bench_cases_run() -> None:
    for name, fn in bench_cases():
        assert name.startswith("force.")
        fn()


def _still(n: int = 1):
    """Volumes of ``n`` cylinders at rest: the pre-filter is a plain low-pass."""
    return np.full(n, 2e-4), np.full(n, 2e-4), np.zeros(n), np.zeros(n)


def test_pressure_prefilter_is_a_first_order_low_pass_when_nothing_moves():
    dt, fc = 1e-3, 50.0
    p0, p1 = np.full(2, 1.1e5), np.full(2, 2.1e5)
    vols = _still()
    # a fresh state (zeros, or NaN after a fault) starts at the reading; 0 Hz is raw
    assert np.array_equal(pressure_prefilter(np.zeros(2), p1, *vols, K_AIR, fc, dt), p1)
    assert np.array_equal(pressure_prefilter(np.full(2, np.nan), p1, *vols, K_AIR, fc, dt),
                          p1)
    assert np.array_equal(pressure_prefilter(p0, p1, *vols, K_AIR, 0.0, dt), p1)
    # a step reaches 1 - 1/e of its height one time constant, 1 / (2 pi fc), later
    y = p0
    n = round(1.0 / (2 * np.pi * fc * dt))
    for _ in range(n):
        y = pressure_prefilter(y, p1, *vols, K_AIR, fc, dt)
    frac = (y - p0) / (p1 - p0)
    assert np.allclose(frac, 1.0 - np.exp(-2 * np.pi * fc * dt * n))
    assert 0.55 < frac[0] < 0.7


def test_pressure_prefilter_gain_and_lag_at_20_hz_and_on_white_noise():
    dt, fc, f = 1e-3, 50.0, 20.0
    t = np.arange(0.0, 2.0, dt)
    x = 2e5 + 1e4 * np.sin(2 * np.pi * f * t)
    rng = np.random.default_rng(3)
    noise = 700.0 * rng.standard_normal(t.size)
    y, yn = np.empty_like(t), np.empty_like(t)
    prev, prevn = np.zeros(2), np.zeros(2)
    vols = _still()
    for i in range(t.size):
        prev = pressure_prefilter(prev, np.array([x[i], x[i]]), *vols, K_AIR, fc, dt)
        prevn = pressure_prefilter(prevn, np.full(2, 2e5 + noise[i]), *vols, K_AIR, fc, dt)
        y[i], yn[i] = prev[0], prevn[1]
    keep = t > 0.5
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t),
                             np.ones_like(t)])[keep]
    a, b, _ = np.linalg.lstsq(basis, y[keep], rcond=None)[0]
    lag_deg = np.degrees(np.arctan2(-b, a))
    # one pole: gain 1 / sqrt(1 + (f / fc)^2), lag atan(f / fc), plus half a sample
    # of the discrete filter
    assert np.hypot(a, b) / 1e4 == pytest.approx(1 / np.hypot(1, f / fc), rel=0.03)
    assert lag_deg == pytest.approx(np.degrees(np.arctan(f / fc)), abs=4.0)
    # white noise: std falls to sqrt(beta / (2 - beta)) of its own
    beta = 1 - np.exp(-2 * np.pi * fc * dt)
    assert np.std(yn[keep]) / 700.0 == pytest.approx(np.sqrt(beta / (2 - beta)), rel=0.1)


def test_pressure_prefilter_follows_the_pistons_compression_without_lag():
    # a closed cap-side chamber squeezed at 0.1 m/s on a 5 cm bore, the rod side
    # expanding: adiabatic, p V^k constant, about 0.5 kPa/ms on the cap side at the end
    dt, fc, speed = 1e-3, 50.0, 0.1
    a = np.pi / 4 * 0.05**2
    t = np.arange(0.0, 0.3, dt)
    V_A = 2.0e-4 - a * speed * t
    V_B = 1.0e-4 + a * speed * t
    p_true = 1.5e5 * np.array([(V_A[0] / V_A) ** K_AIR, (V_B[0] / V_B) ** K_AIR])
    est, plain = np.zeros(2), np.zeros(2)
    for i in range(t.size):
        vols = (V_A[i : i + 1], V_B[i : i + 1], np.array([-a * speed]), np.array([a * speed]))
        est = pressure_prefilter(est, p_true[:, i], *vols, K_AIR, fc, dt)
        plain = pressure_prefilter(plain, p_true[:, i], *_still(), K_AIR, fc, dt)
    rate = np.gradient(p_true, dt, axis=1)[:, -1]
    # a plain low-pass trails a ramp by rate * tau (tau = 1 / (2 pi fc), less half a
    # sample for the discrete filter); the prediction follows it
    lag_plain = rate * (1 / (2 * np.pi * fc) - dt / 2)
    assert plain - p_true[:, -1] == pytest.approx(-lag_plain, rel=0.1)
    assert np.all(np.abs(est - p_true[:, -1]) < 0.05 * np.abs(lag_plain))
