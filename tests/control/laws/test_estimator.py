"""Tests of the accelerometer-aided observer (eqs. 6-10) and its Butterworth baseline."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal

from control.laws.estimator import (
    ALPHA_PAPER_M_S2_V,
    KE_PAPER,
    axis_observer_gains,
    bench_cases,
    butterworth_coefficients,
    butterworth_init,
    butterworth_step,
    discretize_observer,
    discretize_observer_axes,
    lqr_observer_gain,
    observer_init,
    observer_matrices,
    observer_step,
    raw_step,
)

ALPHA = ALPHA_PAPER_M_S2_V
DT = 1e-3


def _observer_poles(alpha: float, K: np.ndarray) -> np.ndarray:
    A, _, C = observer_matrices(alpha)
    return np.linalg.eigvals(A - np.outer(K, C))


def test_paper_gain_poles_match_physics_notes() -> None:
    poles = _observer_poles(ALPHA, KE_PAPER)
    real = np.sort(poles[np.abs(poles.imag) < 1e-9].real)
    cplx = poles[np.abs(poles.imag) > 1e-9]
    assert real.size == 1 and cplx.size == 2
    assert real[0] == pytest.approx(-3.8, abs=0.1)
    assert cplx.real == pytest.approx([-48.0, -48.0], abs=1.5)
    assert np.abs(cplx.imag) == pytest.approx([48.0, 48.0], abs=1.5)
    # Closed form: the characteristic polynomial is s^3 + k2 s^2 + k3 s - k1 alpha.
    expected = np.roots([1.0, KE_PAPER[1], KE_PAPER[2], -KE_PAPER[0] * ALPHA])
    assert np.sort_complex(poles) == pytest.approx(np.sort_complex(expected), rel=1e-9)


def test_axis_gains_keep_poles_for_theta_z() -> None:
    alphas = np.array([ALPHA, ALPHA, ALPHA, ALPHA / 0.1])
    K = axis_observer_gains(alphas)
    ref = np.sort_complex(_observer_poles(ALPHA, KE_PAPER))
    for j in range(4):
        assert np.sort_complex(_observer_poles(alphas[j], K[j])) == pytest.approx(ref, rel=1e-9)
    # Unscaled, theta_z's offset pole would move (sanity check that scaling matters).
    moved = np.sort_complex(_observer_poles(alphas[3], KE_PAPER))
    assert not np.allclose(moved, ref, rtol=1e-2)


def test_lqr_gain_is_stabilizing_and_poles_move_with_weights() -> None:
    A, _, C = observer_matrices(ALPHA)
    Q = np.diag([1e-2, 1.0, 1e2])
    fastest = []
    for R in [1e-2, 1e-4, 1e-6]:
        K = lqr_observer_gain(A, C, Q, np.array([[R]]))
        assert K.shape == (3,)
        poles = _observer_poles(ALPHA, K)
        assert np.all(poles.real < 0.0)
        fastest.append(np.max(np.abs(poles)))
        # The gain solves the filter Riccati equation, checked independently.
        P = _riccati_from_gain(A, C, Q, R, K)
        assert P @ C / R == pytest.approx(K, rel=1e-6)
        resid = A @ P + P @ A.T - P @ np.outer(C, C) @ P / R + Q
        assert np.max(np.abs(resid)) < 1e-6 * max(1.0, np.max(np.abs(P)))
    # Trusting the position measurement more (smaller R) makes the observer faster.
    assert fastest[0] < fastest[1] < fastest[2]


def _riccati_from_gain(A, C, Q, R, K):
    # P C^T / R = K fixes P's middle column; solve the Lyapunov equation of the closed
    # loop, (A - K C) P + P (A - K C)^T + Q + R K K^T = 0, which the optimal P satisfies.
    F = A - np.outer(K, C)
    return scipy.linalg.solve_continuous_lyapunov(F, -(Q + R * np.outer(K, K)))


def test_discretization_is_exact() -> None:
    K = KE_PAPER
    Phi, G = discretize_observer(ALPHA, K, DT)
    A, B, C = observer_matrices(ALPHA)
    F = A - np.outer(K, C)
    assert Phi == pytest.approx(scipy.linalg.expm(F * DT), rel=1e-12, abs=1e-14)
    r0 = np.array([1.4, 0.12, -0.3])
    u = np.array([0.125, 1.7])  # x_m (m), a_m (V), held over the period

    def rhs(_t, r):
        return F @ r + K * u[0] + B * u[1]

    sol = scipy.integrate.solve_ivp(rhs, (0.0, DT), r0, rtol=1e-12, atol=1e-14, method="DOP853")
    assert Phi @ r0 + G @ u == pytest.approx(sol.y[:, -1], rel=1e-9, abs=1e-12)


def test_observer_step_matches_per_axis_matrices() -> None:
    rng = np.random.default_rng(3)
    alphas = np.array([ALPHA, 50.0, 60.0, ALPHA / 0.1])
    Phi, G = discretize_observer_axes(alphas, axis_observer_gains(alphas), DT)
    r_hat = rng.normal(size=(4, 3))
    x_m = rng.normal(size=4)
    a_m = rng.normal(size=4)
    out = observer_step(r_hat, x_m, a_m, Phi, G)
    for j in range(4):
        expect = Phi[j] @ r_hat[j] + G[j] @ np.array([x_m[j], a_m[j]])
        assert out[j] == pytest.approx(expect, rel=1e-12)


def test_butterworth_matches_scipy_lfilter_and_rests_at_init() -> None:
    b, a = butterworth_coefficients(50.0, DT)
    b_ref, a_ref = scipy.signal.butter(2, 50.0 / 500.0)
    assert b == pytest.approx(b_ref) and a == pytest.approx(a_ref)
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.normal(size=(300, 2)) * 1e-3, axis=0) + 0.2
    z = butterworth_init(x[0], b, a)
    y = np.empty_like(x)
    v = np.empty_like(x)
    for k in range(x.shape[0]):
        y[k], v[k], z = butterworth_step(z, x[k], b, a, DT)
    zi = scipy.signal.lfilter_zi(b, a)
    for j in range(2):
        y_ref, _ = scipy.signal.lfilter(b, a, x[:, j], zi=zi * x[0, j])
        assert y[:, j] == pytest.approx(y_ref, rel=1e-10, abs=1e-12)
    assert v[1:] == pytest.approx(np.diff(y, axis=0) / DT, rel=1e-9, abs=1e-9)
    # At rest at the initial value, the filter stays there with zero velocity.
    z = butterworth_init(np.array([0.3]), b, a)
    for _ in range(5):
        yy, vv, z = butterworth_step(z, np.array([0.3]), b, a, DT)
        assert yy[0] == pytest.approx(0.3, abs=1e-14) and vv[0] == pytest.approx(0.0, abs=1e-9)


def test_raw_baseline_is_backward_difference() -> None:
    x, v = raw_step(np.array([1.0, 2.0]), np.array([0.9, 2.1]), 0.01)
    assert x == pytest.approx([1.0, 2.0])
    assert v == pytest.approx([10.0, -10.0])


def _phase_fit(t: np.ndarray, sig: np.ndarray, freqs: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares fit of a constant plus sines at ``freqs``: complex amplitudes, residual."""
    cols = [np.ones_like(t)]
    for f in freqs:
        cols += [np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)]
    M = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(M, sig, rcond=None)
    amps = np.array([coef[1 + 2 * i] - 1j * coef[2 + 2 * i] for i in range(len(freqs))])
    return amps, sig - M @ coef


def test_kalman_beats_butterworth_on_noise_and_lag(capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(2026)
    T = 6.0
    n = round(T / DT)
    t = np.arange(n) * DT
    freqs = [1.0, 2.0]
    amp = [0.03, 0.015]
    ph = [0.0, 0.7]
    x = sum(A * np.sin(2 * np.pi * f * t + p) for A, f, p in zip(amp, freqs, ph, strict=True))
    v = sum(
        A * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p)
        for A, f, p in zip(amp, freqs, ph, strict=True)
    )
    acc = sum(
        -A * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t + p)
        for A, f, p in zip(amp, freqs, ph, strict=True)
    )
    delta_true = 1.62  # V: zero-g output plus bias
    x_m = x + rng.normal(scale=3e-4, size=n)  # potentiometer-like, 0.3 mm rms
    a_m = acc / ALPHA + delta_true + rng.normal(scale=1e-3, size=n)  # ~0.056 m/s^2 rms

    Phi, G = discretize_observer_axes(np.array([ALPHA]), KE_PAPER, DT)
    r_hat = observer_init(x_m[:1], np.array([1.5]))  # offset starts 0.12 V wrong
    b, a = butterworth_coefficients(50.0, DT)
    z = butterworth_init(x_m[:1], b, a)
    v_kf = np.empty(n)
    d_kf = np.empty(n)
    v_bw = np.empty(n)
    for k in range(n):
        r_hat = observer_step(r_hat, x_m[k : k + 1], a_m[k : k + 1], Phi, G)
        v_kf[k] = r_hat[0, 2]
        d_kf[k] = r_hat[0, 0]
        _, vb, z = butterworth_step(z, x_m[k : k + 1], b, a, DT)
        v_bw[k] = vb[0]

    keep = t >= 2.0  # well past the offset transient (slow pole 3.8 1/s)
    amps_true, _ = _phase_fit(t[keep], v[keep], freqs)
    result = {}
    for name, sig in (("kalman", v_kf), ("butterworth", v_bw)):
        amps, resid = _phase_fit(t[keep], sig[keep], freqs)
        lag_s = [
            -np.angle(amps[i] / amps_true[i]) / (2 * np.pi * freqs[i]) for i in range(len(freqs))
        ]
        result[name] = (float(np.std(resid)), lag_s)
    with capsys.disabled():
        for name, (noise, lags) in result.items():
            print(
                f"\n  {name:11s} velocity noise {noise * 1e3:7.2f} mm/s rms, lag "
                + ", ".join(
                    f"{lg * 1e3:+.2f} ms @ {f:.0f} Hz" for lg, f in zip(lags, freqs, strict=True)
                )
            )
    noise_kf, lag_kf = result["kalman"]
    noise_bw, lag_bw = result["butterworth"]
    assert noise_kf < noise_bw
    for i in range(len(freqs)):
        assert abs(lag_kf[i]) < abs(lag_bw[i])
    # The offset estimate converges to the true offset.
    assert abs(d_kf[0] - delta_true) > 0.1
    assert abs(np.mean(d_kf[t >= 3.0]) - delta_true) < 2e-3
    # Decay of the offset error follows the slow pole: by 1.5 s (about 5.7 time constants)
    # the initial 0.12 V error is well under 1 %.
    assert abs(np.mean(d_kf[(t > 1.4) & (t < 1.6)]) - delta_true) < 0.12 * 0.02


def test_bench_cases_run() -> None:
    cases = bench_cases()
    assert cases and all(isinstance(name, str) for name, _ in cases)
    for _, fn in cases:
        fn()
