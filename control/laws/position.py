"""The adaptive position law: eqs. (2)-(5) with the RBF regressor of eqs. (27)-(29).

Task coordinates are ``x = [x, y, z, theta_z]`` (m, m, m, rad). The learned model
``Y a_hat`` covers the three translations; theta_z has feedback only (eq. 29's ``Y`` is
3 x 360 and the paper adapts no rotational term).

Layout of the weights: ``a_hat`` is a flat (360,) vector, ``a_hat[k * N + n]`` being the
weight of basis ``n`` for task axis ``k`` (x, y, z), with ``N = 120`` bases; this is the
order of eq. (29), whose ``Y = blockdiag(g^T, g^T, g^T)``. Basis ``n`` sits at grid index
``(i, j, l)`` with ``n = (i * 5 + j) * 3 + l`` (C order of the 8 x 5 x 3 grid; ``i`` runs
along x, ``j`` along y, ``l`` along z).

``Y`` is never built on the hot path: ``Y a_hat = [g . a_x, g . a_y, g . a_z]`` and
``Y^T s = [g s_x, g s_y, g s_z]``, the outer product ``g s^T`` read column by column.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

from control.params import geometry as _geo

__all__ = [
    "N_ADAPTIVE_AXES",
    "RBF_CENTRES_M",
    "RBF_GRID_SHAPE",
    "adapt_weights",
    "bench_cases",
    "desired_task_force",
    "model_force",
    "rbf_centres",
    "rbf_vector",
    "regressor_matrix",
    "sliding_surface",
]

#: RBF grid divisions along x (left to right), y (in and out), z (down to up): App. A.
RBF_GRID_SHAPE = (8, 5, 3)
#: Task axes with a learned model (x, y, z).
N_ADAPTIVE_AXES = 3


def rbf_centres(
    grid_centre_m: np.ndarray,
    spacing_m: float = 0.10,
    shape: tuple[int, int, int] = RBF_GRID_SHAPE,
) -> np.ndarray:
    """Appendix A: centres ``mu_n`` of the RBF grid, (120, 3), evenly spaced about a centre.

    Parameters
    ----------
    grid_centre_m
        Centre of the grid in the task frame, (3,), m
        (``control.params.geometry.RBF_GRID_CENTRE_M``).
    spacing_m
        Grid spacing, m (the paper's 10 cm).
    shape
        Divisions along x, y, z.

    Returns
    -------
    numpy.ndarray
        Centres in the order described in the module docstring.
    """
    c = np.asarray(grid_centre_m, dtype=float).reshape(3)
    axes = [(np.arange(n) - 0.5 * (n - 1)) * spacing_m + c[k] for k, n in enumerate(shape)]
    X, Yg, Z = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([X.ravel(), Yg.ravel(), Z.ravel()])


#: The 120 centres of the controller's grid (control.params.geometry), m.
RBF_CENTRES_M = rbf_centres(_geo.RBF_GRID_CENTRE_M, _geo.RBF_SPACING_M, _geo.RBF_GRID_SHAPE)


@numba.njit(cache=True, error_model="numpy")
def rbf_vector(p_m: np.ndarray, centres_m: np.ndarray, sigma_m: float) -> np.ndarray:
    """Eqs. (27)-(28): ``g_n = exp(-||p - mu_n||^2 / (2 sigma^2))`` for every basis.

    Parameters
    ----------
    p_m
        Hand position, (3,) or longer (only the first three entries are used), m.
    centres_m
        Centres ``mu_n``, (N, 3), m.
    sigma_m
        Width, m (the paper's 7.62 cm).

    Returns
    -------
    numpy.ndarray
        ``g``, (N,).
    """
    n = centres_m.shape[0]
    g = np.empty(n)
    inv = 1.0 / (2.0 * sigma_m * sigma_m)
    for i in range(n):
        d0 = p_m[0] - centres_m[i, 0]
        d1 = p_m[1] - centres_m[i, 1]
        d2 = p_m[2] - centres_m[i, 2]
        g[i] = np.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv)
    return g


def regressor_matrix(g: np.ndarray) -> np.ndarray:
    """Eq. (29) built explicitly: ``Y = blockdiag(g^T, g^T, g^T)``, (3, 3N). For tests only."""
    g = np.asarray(g, dtype=float)
    n = g.size
    Y = np.zeros((N_ADAPTIVE_AXES, N_ADAPTIVE_AXES * n))
    for k in range(N_ADAPTIVE_AXES):
        Y[k, k * n : (k + 1) * n] = g
    return Y


@numba.njit(cache=True, error_model="numpy")
def sliding_surface(
    x_hat: np.ndarray,
    xdot_hat: np.ndarray,
    x_d: np.ndarray,
    xdot_d: np.ndarray,
    Lambda: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2): ``s = x_tilde_dot + Lambda x_tilde`` and ``w = xdot_d - Lambda x_tilde``.

    With ``x_tilde = x_hat - x_d``. ``Lambda`` is diagonal, given by its diagonal.

    Parameters
    ----------
    x_hat, xdot_hat
        Estimated pose and velocity, (n,).
    x_d, xdot_d
        Desired pose and velocity, (n,).
    Lambda
        Diagonal of Lambda, (n,), 1/s.

    Returns
    -------
    s, w
        (n,) each.
    """
    n = x_hat.shape[0]
    s = np.empty(n)
    w = np.empty(n)
    for j in range(n):
        x_tilde = x_hat[j] - x_d[j]
        s[j] = (xdot_hat[j] - xdot_d[j]) + Lambda[j] * x_tilde
        w[j] = xdot_d[j] - Lambda[j] * x_tilde
    return s, w


@numba.njit(cache=True, error_model="numpy")
def model_force(g: np.ndarray, a_hat: np.ndarray) -> np.ndarray:
    """Eq. (4) with the regressor of eq. (29): ``Y a_hat = [g . a_x, g . a_y, g . a_z]``, N.

    Parameters
    ----------
    g
        Basis values, (N,).
    a_hat
        Weights, (3N,), N.
    """
    n = g.shape[0]
    out = np.zeros(N_ADAPTIVE_AXES)
    for k in range(N_ADAPTIVE_AXES):
        acc = 0.0
        base = k * n
        for i in range(n):
            acc += g[i] * a_hat[base + i]
        out[k] = acc
    return out


@numba.njit(cache=True, error_model="numpy")
def desired_task_force(
    x_hat: np.ndarray,
    xdot_hat: np.ndarray,
    x_d: np.ndarray,
    xdot_d: np.ndarray,
    g: np.ndarray,
    a_hat: np.ndarray,
    K_P: np.ndarray,
    K_D: np.ndarray,
) -> np.ndarray:
    """Eq. (3): ``F_r^d = Y a_hat - K_P x_tilde - K_D x_tilde_dot`` for all four axes.

    The model term acts on x, y, z only; theta_z gets the feedback terms alone.
    ``K_P`` and ``K_D`` are diagonal, given by their diagonals.

    Parameters
    ----------
    x_hat, xdot_hat
        Estimated pose (m, m, m, rad) and velocity, (4,).
    x_d, xdot_d
        Desired pose and velocity, (4,).
    g
        ``rbf_vector(x_hat)``, (N,).
    a_hat
        Weights, (3N,), N.
    K_P
        Stiffness, (4,): N/m for x, y, z; N m/rad for theta_z.
    K_D
        Damping, (4,): N s/m; N m s/rad.

    Returns
    -------
    numpy.ndarray
        ``F_r^d``, (4,): N, N, N, N m.
    """
    Ya = model_force(g, a_hat)
    n = x_hat.shape[0]
    F = np.empty(n)
    for j in range(n):
        F[j] = -K_P[j] * (x_hat[j] - x_d[j]) - K_D[j] * (xdot_hat[j] - xdot_d[j])
        if j < N_ADAPTIVE_AXES:
            F[j] += Ya[j]
    return F


@numba.njit(cache=True, error_model="numpy")
def adapt_weights(
    a_hat: np.ndarray,
    g: np.ndarray,
    s: np.ndarray,
    Gamma_inv: np.ndarray,
    tau_f_s: float,
    a_max: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Eq. (5) with forgetting and a bound: one explicit-Euler step of ``a_hat``.

    .. math::

        \\dot{\\hat a} = -\\Gamma^{-1} Y^T s - \\hat a / \\tau_f

    The paper's law is the first term. The second is the forgetting term of Wolbrecht et
    al. (2008), which lets assistance decay when the patient does not need it
    (``tau_f_s <= 0`` turns it off). Not in the paper either: each weight is kept within
    ``+/- a_max`` by projection (an update that would push a weight at or beyond its bound
    further out is set to zero; the forgetting term points inwards and always acts),
    then the Euler step is clipped so it cannot overshoot. Without the bound, noise in
    ``s`` makes weights drift without limit, since eq. (5) is a pure integrator.

    Parameters
    ----------
    a_hat
        Weights, (3N,), N.
    g
        Basis values at the estimated hand position, (N,).
    s
        Sliding surface, (4,) or (3,): only x, y, z are used, m/s.
    Gamma_inv
        Diagonal of Gamma^-1 per task axis, (3,), N/m (all weights of an axis share it).
    tau_f_s
        Forgetting time constant, s; 0 or negative for none.
    a_max
        Bound per task axis, (3,), N; ``inf`` for none.
    dt
        Step, s.

    Returns
    -------
    numpy.ndarray
        New weights, (3N,).
    """
    n = g.shape[0]
    out = np.empty(a_hat.shape[0])
    forget = 1.0 / tau_f_s if tau_f_s > 0.0 else 0.0
    for k in range(N_ADAPTIVE_AXES):
        gain = Gamma_inv[k] * s[k]
        bound = a_max[k]
        base = k * n
        for i in range(n):
            a = a_hat[base + i]
            adapt = -gain * g[i]  # eq. (5): -Gamma^-1 Y^T s
            if (a >= bound and adapt > 0.0) or (a <= -bound and adapt < 0.0):
                adapt = 0.0  # projection: no push beyond the bound
            a_new = a + dt * (adapt - forget * a)
            if a_new > bound:
                a_new = bound
            elif a_new < -bound:
                a_new = -bound
            out[base + i] = a_new
    return out


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """Hot-path calls with realistic inputs, for ``pneuwrex bench``."""
    centres = rbf_centres(np.array([0.0, 0.45, -0.05]))
    sigma = 0.0762
    rng = np.random.default_rng(0)
    a_hat = rng.normal(scale=5.0, size=3 * centres.shape[0])
    x_hat = np.array([0.03, 0.47, -0.02, 0.2])
    xdot_hat = np.array([0.05, -0.02, 0.01, 0.1])
    x_d = np.array([0.02, 0.46, -0.03, 0.25])
    xdot_d = np.array([0.06, -0.01, 0.0, 0.0])
    Lambda = np.full(4, 10.0)
    K_P = np.array([109.0, 109.0, 109.0, 1.0])
    K_D = np.array([15.0, 15.0, 15.0, 0.05])
    g = rbf_vector(x_hat, centres, sigma)
    s, _ = sliding_surface(x_hat, xdot_hat, x_d, xdot_d, Lambda)
    Gamma_inv = np.full(3, 200.0)
    a_max = np.full(3, 50.0)
    return [
        ("position.rbf_vector", lambda: rbf_vector(x_hat, centres, sigma)),
        ("position.sliding_surface", lambda: sliding_surface(x_hat, xdot_hat, x_d, xdot_d, Lambda)),
        (
            "position.desired_task_force",
            lambda: desired_task_force(x_hat, xdot_hat, x_d, xdot_d, g, a_hat, K_P, K_D),
        ),
        (
            "position.adapt_weights",
            lambda: adapt_weights(a_hat, g, s, Gamma_inv, 0.0, a_max, 1e-3),
        ),
    ]
