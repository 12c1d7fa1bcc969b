"""Tests of the adaptive position law (eqs. 2-5) and the RBF regressor (eqs. 27-29)."""

from __future__ import annotations

import itertools

import numba
import numpy as np
import pytest

from control.laws.position import (
    adapt_weights,
    bench_cases,
    desired_task_force,
    model_force,
    rbf_centres,
    rbf_vector,
    regressor_matrix,
    sliding_surface,
)
from control.params.gains import RBF_G2_INTERIOR, ControllerGains

SIGMA = 0.0762
CENTRE = np.array([0.02, 0.45, -0.05])
CENTRES = rbf_centres(CENTRE)
N = CENTRES.shape[0]


def test_grid_has_paper_shape_and_spacing() -> None:
    assert CENTRES.shape == (120, 3)
    assert CENTRES.mean(axis=0) == pytest.approx(CENTRE)
    for k, n in enumerate((8, 5, 3)):
        vals = np.unique(np.round(CENTRES[:, k], 12))
        assert vals.size == n
        assert np.diff(vals) == pytest.approx(np.full(n - 1, 0.10))
    # Index order n = (i * 5 + j) * 3 + l: neighbours along z differ by 1, along x by 15.
    assert CENTRES[1] - CENTRES[0] == pytest.approx([0.0, 0.0, 0.10])
    assert CENTRES[15] - CENTRES[0] == pytest.approx([0.10, 0.0, 0.0])


def test_rbf_vector_is_gaussian() -> None:
    rng = np.random.default_rng(1)
    p = CENTRE + rng.uniform(-0.3, 0.3, size=3)
    g = rbf_vector(np.append(p, 0.3), CENTRES, SIGMA)  # theta_z entry ignored
    d2 = np.sum((CENTRES - p) ** 2, axis=1)
    assert g == pytest.approx(np.exp(-d2 / (2 * SIGMA**2)), rel=1e-12)
    assert rbf_vector(CENTRES[37], CENTRES, SIGMA)[37] == pytest.approx(1.0)


def test_fast_regressor_products_equal_explicit_matrix() -> None:
    rng = np.random.default_rng(2)
    g = rbf_vector(CENTRE + rng.uniform(-0.2, 0.2, 3), CENTRES, SIGMA)
    a_hat = rng.normal(size=3 * N)
    Y = regressor_matrix(g)
    assert Y.shape == (3, 360)
    assert model_force(g, a_hat) == pytest.approx(Y @ a_hat, rel=1e-12)
    # The update equals -dt Gamma^-1 Y^T s with Y explicit (no forgetting, no bound).
    s = rng.normal(size=4)
    Gamma_inv = np.array([50.0, 80.0, 120.0])
    dt = 1e-3
    new = adapt_weights(a_hat, g, s, Gamma_inv, 0.0, np.full(3, np.inf), dt)
    Gi = np.repeat(Gamma_inv, N)
    assert new - a_hat == pytest.approx(-dt * Gi * (Y.T @ s[:3]), rel=1e-10, abs=1e-15)


def test_sliding_surface_and_force_law_closed_forms() -> None:
    rng = np.random.default_rng(3)
    x_hat, xdot_hat, x_d, xdot_d = rng.normal(size=(4, 4))
    Lambda = np.array([8.0, 9.0, 10.0, 11.0])
    s, w = sliding_surface(x_hat, xdot_hat, x_d, xdot_d, Lambda)
    xt = x_hat - x_d
    assert s == pytest.approx(xdot_hat - xdot_d + Lambda * xt)
    assert w == pytest.approx(xdot_d - Lambda * xt)
    # s is the velocity error relative to w: s = x_hat_dot - w.
    assert s == pytest.approx(xdot_hat - w)
    g = rbf_vector(x_hat, CENTRES, SIGMA)
    a_hat = rng.normal(size=3 * N)
    K_P = np.array([109.0, 100.0, 90.0, 2.0])
    K_D = np.array([15.0, 14.0, 13.0, 0.1])
    F = desired_task_force(x_hat, xdot_hat, x_d, xdot_d, g, a_hat, K_P, K_D)
    fb = -K_P * xt - K_D * (xdot_hat - xdot_d)
    Ya = regressor_matrix(g) @ a_hat
    assert F[:3] == pytest.approx(Ya + fb[:3])
    assert F[3] == pytest.approx(fb[3])  # theta_z: feedback only


@numba.njit(cache=False)
def _simulate_one_axis(
    T: float, Gamma_x: float, a_true_x: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 1-D mass along x through the grid, pushed by an unknown RBF-built force field.

    Plant: m x_ddot + N(x) = F_r (eq. 36 with C = 0, one axis). Controller: the known
    inertia term m w_dot plus eqs. (3) and (5), so the Lyapunov argument of Appendix C
    applies exactly; the unknown N(x) = g(x) . a_true is what a_hat must learn. Returns
    the tracking error, the model Y a_hat and the true N along the path, the Lyapunov
    function V and its dissipation rate Lambda K_P x_tilde^2 + K_D x_tilde_dot^2.
    """
    m = 3.0
    Lambda = np.array([10.0, 10.0, 10.0, 10.0])
    K_P = np.array([109.0, 109.0, 109.0, 1.0])
    K_D = np.array([15.0, 15.0, 15.0, 0.05])
    Gamma_inv = np.array([Gamma_x, 0.0, 0.0])
    a_max = np.full(3, np.inf)
    a_hat = np.zeros(3 * N)
    A, om = 0.15, 2.0 * np.pi * 0.2
    n_steps = round(T / dt)
    x, v = CENTRE[0], A * om
    err = np.empty(n_steps)
    model = np.empty(n_steps)
    true = np.empty(n_steps)
    V = np.empty(n_steps)
    diss = np.empty(n_steps)
    for k in range(n_steps):
        t = k * dt
        xd = CENTRE[0] + A * np.sin(om * t)
        vd = A * om * np.cos(om * t)
        ad = -A * om**2 * np.sin(om * t)
        x_hat = np.array([x, CENTRE[1], CENTRE[2], 0.0])
        xdot_hat = np.array([v, 0.0, 0.0, 0.0])
        x_d = np.array([xd, CENTRE[1], CENTRE[2], 0.0])
        xdot_d = np.array([vd, 0.0, 0.0, 0.0])
        g = rbf_vector(x_hat, CENTRES, SIGMA)
        s, _ = sliding_surface(x_hat, xdot_hat, x_d, xdot_d, Lambda)
        F = desired_task_force(x_hat, xdot_hat, x_d, xdot_d, g, a_hat, K_P, K_D)
        w_dot = ad - Lambda[0] * (v - vd)
        F_r = m * w_dot + F[0]
        N_x = np.dot(g, a_true_x)
        a_tilde = a_hat[:N] - a_true_x
        err[k] = x - xd
        model[k] = model_force(g, a_hat)[0]
        true[k] = N_x
        V[k] = 0.5 * m * s[0] ** 2 + 0.5 * (K_P[0] + Lambda[0] * K_D[0]) * (x - xd) ** 2
        if Gamma_x > 0.0:
            V[k] += 0.5 * np.dot(a_tilde, a_tilde) / Gamma_x
        diss[k] = Lambda[0] * K_P[0] * (x - xd) ** 2 + K_D[0] * (v - vd) ** 2
        a_hat = adapt_weights(a_hat, g, s, Gamma_inv, 0.0, a_max, dt)
        # Semi-implicit Euler for the plant.
        v += dt * (F_r - N_x) / m
        x += dt * v
    return err, model, true, V, diss


def test_adaptation_learns_the_field_and_tracking_error_vanishes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    T, dt = 60.0, 1e-3
    # A gravity-like field: about 27 N upwards-needed force, varying gently along x.
    a_true_x = 4.0 + 1.5 * np.sin(np.pi * (CENTRES[:, 0] - CENTRE[0]) / 0.5)
    err, model, true, V, _ = _simulate_one_axis(T, 3000.0, a_true_x, dt)
    err0, *_ = _simulate_one_axis(10.0, 0.0, a_true_x, dt)  # same plant, no learning
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    windows = [rms(w) for w in err.reshape(6, -1)]
    e_fixed = rms(err0[5000:])
    last = slice(len(err) - 10000, None)
    model_err = rms(model[last] - true[last])
    scale = rms(true[last])
    with capsys.disabled():
        print(
            f"\n  tracking rms: no learning {e_fixed * 1e3:.1f} mm; with eq. (5), per 10 s: "
            + ", ".join(f"{w * 1e3:.3f}" for w in windows)
            + f" mm; |Y a_hat - N| rms {model_err:.3f} N of {scale:.1f} N"
        )
    # Without learning, K_P alone leaves errors of order N / K_P (a quarter of a metre).
    assert e_fixed > 0.1
    # Lyapunov (Appendix C): V, sampled every 0.5 s, never increases.
    V_half = V[:: round(0.5 / dt)]
    assert np.all(np.diff(V_half) < 0.0)
    # The tracking error keeps falling and ends far below the fixed-gain error.
    assert all(b < a for a, b in itertools.pairwise(windows[1:]))
    assert windows[-1] < 0.5 * windows[0]
    assert windows[-1] < 2e-3 * e_fixed
    # Y a_hat matches the unknown force along the path.
    assert model_err < 0.01 * scale


def test_lyapunov_dissipation_identity_holds_as_dt_shrinks() -> None:
    """Continuous time: V(0) - V(T) equals the integral of Lambda K_P x~^2 + K_D x~dot^2.

    With explicit Euler the two sides differ by O(dt); halving dt must halve the gap.
    """
    a_true_x = 4.0 + 1.5 * np.sin(np.pi * (CENTRES[:, 0] - CENTRE[0]) / 0.5)
    gaps = []
    for dt in (1e-4, 5e-5):
        _, _, _, V, diss = _simulate_one_axis(10.0, 3000.0, a_true_x, dt)
        gaps.append(abs(1.0 - (V[0] - V[-1]) / (np.sum(diss[:-1]) * dt)))
    assert gaps[1] < 0.03
    assert gaps[1] == pytest.approx(0.5 * gaps[0], rel=0.15)


def test_forgetting_decays_weights_when_s_is_zero() -> None:
    rng = np.random.default_rng(4)
    a0 = rng.normal(scale=10.0, size=3 * N)
    g = rbf_vector(CENTRE, CENTRES, SIGMA)
    dt, tau = 1e-3, 0.5
    a = a0.copy()
    n = 700
    for _ in range(n):
        a = adapt_weights(a, g, np.zeros(4), np.full(3, 300.0), tau, np.full(3, 100.0), dt)
    assert a == pytest.approx(a0 * (1 - dt / tau) ** n, rel=1e-9)
    assert np.max(np.abs(a)) < np.max(np.abs(a0)) * np.exp(-n * dt / tau) * 1.01
    # tau_f = 0 means off: with s = 0 nothing moves.
    assert adapt_weights(a0, g, np.zeros(4), np.full(3, 300.0), 0.0, np.full(3, 100.0), dt) == (
        pytest.approx(a0)
    )


def test_bound_holds_under_noise_and_releases_inwards() -> None:
    rng = np.random.default_rng(5)
    a_max = np.array([20.0, 30.0, 40.0])
    Gamma_inv = np.full(3, 5e4)
    dt = 1e-3
    a = np.zeros(3 * N)
    bound = np.repeat(a_max, N)
    worst = 0.0
    for k in range(4000):
        p = CENTRE + rng.uniform(-0.3, 0.3, 3)
        g = rbf_vector(p, CENTRES, SIGMA)
        s = rng.normal(scale=0.05, size=4) + (0.02 if k < 2000 else -0.02)  # biased noise
        a = adapt_weights(a, g, s, Gamma_inv, 0.0, a_max, dt)
        worst = max(worst, float(np.max(np.abs(a) / bound)))
    assert worst <= 1.0
    assert worst == pytest.approx(1.0)  # the bound was actually reached
    # A weight sitting on its upper bound moves inwards at once when s says so.
    a = np.zeros(3 * N)
    a[0] = a_max[0]
    g = rbf_vector(CENTRES[0], CENTRES, SIGMA)
    out = adapt_weights(a, g, np.array([0.01, 0.0, 0.0, 0.0]), Gamma_inv, 0.0, a_max, dt)
    assert out[0] == pytest.approx(a_max[0] - dt * Gamma_inv[0] * 0.01)
    out = adapt_weights(a, g, np.array([-0.01, 0.0, 0.0, 0.0]), Gamma_inv, 0.0, a_max, dt)
    assert out[0] == a_max[0]


def test_bench_cases_run() -> None:
    for name, fn in bench_cases():
        assert name.startswith("position.")
        fn()


# ---- the position-law gains of control.params.gains --------------------------------------


def test_g2_constant_matches_the_grid() -> None:
    g = rbf_vector(CENTRE, CENTRES, SIGMA)
    assert np.sum(g**2) == pytest.approx(RBF_G2_INTERIOR, rel=0.005)
    rng = np.random.default_rng(8)
    for _ in range(20):  # anywhere in the inner part of the grid, within a few per cent
        p = CENTRE + rng.uniform([-0.15, -0.1, -0.02], [0.15, 0.1, 0.02])
        g = rbf_vector(p, CENTRES, SIGMA)
        assert np.sum(g**2) == pytest.approx(RBF_G2_INTERIOR, rel=0.03)


def test_default_effective_stiffness_is_the_papers() -> None:
    """40 N push -> about 37 cm (section 2.2), with K_eff = K_P + Gamma^-1 G2."""
    gains = ControllerGains()
    K_eff = gains.effective_stiffness_n_m()
    assert K_eff == pytest.approx(np.full(3, 109.0), rel=0.02)
    assert 40.0 / K_eff == pytest.approx(np.full(3, 0.37), abs=0.01)
    # The proportional part is real: a quick 1 cm displacement at a fixed place changes
    # Y a_hat by -Gamma^-1 G2 (dx + Lambda * integral of x~), by eq. (5).
    g = rbf_vector(CENTRE, CENTRES, SIGMA)
    dt, n = 1e-4, 100  # 10 ms ramp
    Gi = np.asarray(gains.Gamma_inv)
    a = np.zeros(3 * N)
    integral = 0.0
    for k in range(n):
        xt = 0.01 * (k + 0.5) / n
        s = np.array([0.01 / (n * dt) + gains.Lambda[0] * xt, 0.0, 0.0, 0.0])
        a = adapt_weights(a, g, s, Gi, 0.0, np.asarray(gains.a_max_n), dt)
        integral += xt * dt
    dF = model_force(g, a)[0]
    G2 = np.sum(g**2)
    assert dF == pytest.approx(-Gi[0] * G2 * (0.01 + gains.Lambda[0] * integral), rel=1e-9)
    assert -dF / 0.01 == pytest.approx(K_eff[0] - gains.K_P[0], rel=0.06)


def test_gains_replace_validates() -> None:
    g = ControllerGains()
    h = g.replace(K_P=[100.0, 100.0, 90.0, 2.0], Omega=150)
    assert h.K_P == (100.0, 100.0, 90.0, 2.0) and h.Omega == 150.0
    assert g.K_P == (80.0, 80.0, 80.0, 1.5)  # unchanged
    assert ControllerGains(**g.to_dict()) == g
    assert g.replace(Lambda=12.0).Lambda == (12.0,) * 4  # a scalar fills the vector
    bad = [
        {"K_P": [1.0, 1.0, -1.0, 1.0]},
        {"K_D": [1.0, 1.0, 1.0]},
        {"Gamma_inv": [0.0, 1.0, 1.0]},
        {"Omega": -5.0},
        {"Psi": 0.0},
        {"Phi": float("nan")},
        {"tau_f_s": -1.0},
        {"a_max_n": [1.0, 1.0, 0.0]},
        {"K_e": [316.0, 101.0, 5050.0]},  # wrong sign of k1: unstable offset pole
        {"K_e": [-316.0, 1.0, 50.0]},  # k2 k3 < -k1 alpha: Routh-Hurwitz fails
        {"no_such_gain": 1.0},
    ]
    for change in bad:
        with pytest.raises(ValueError):
            g.replace(**change)
    # The paper's K_e passes the stability check; it is the default.
    assert g.K_e == (-316.0, 101.0, 5050.0)
