"""State estimation: the accelerometer-aided observer of eqs. (6)-(10) and two baselines.

Per task axis the observer tracks ``r = [delta, x, x_dot]``: the accelerometer offset
``delta`` (V), the position ``x`` (m, or rad for theta_z) and the velocity. The model of
eq. (6) is

.. math::

    \\dot r = A r + B a_m, \\qquad x_m = C r,

    A = \\begin{bmatrix} 0 & 0 & 0 \\\\ 0 & 0 & 1 \\\\ -\\alpha & 0 & 0 \\end{bmatrix},\\;
    B = \\begin{bmatrix} 0 \\\\ 0 \\\\ \\alpha \\end{bmatrix},\\;
    C = \\begin{bmatrix} 0 & 1 & 0 \\end{bmatrix}

with ``a_m`` the accelerometer reading in volts and ``alpha`` its scale (m/s^2 per V;
rad/s^2 per V for theta_z, where ``alpha_theta = alpha / ACCEL_BASELINE_M``). The paper
prints the ``a_m`` input column as ``[0, 0, a]``: read ``a`` as ``alpha``, the only
reading that makes ``x_ddot = alpha (a_m - delta)``.

Offline (plain NumPy/SciPy): :func:`observer_matrices`, :func:`lqr_observer_gain`,
:func:`axis_observer_gains`, :func:`discretize_observer`,
:func:`discretize_observer_axes`, :func:`butterworth_coefficients`.
Hot path (numba): :func:`observer_step`, :func:`butterworth_step`, :func:`raw_step`.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
import scipy.linalg
import scipy.signal

from control.params.gains import ALPHA_PAPER_M_S2_V as _ALPHA_PAPER
from control.params.gains import K_E_PAPER

__all__ = [
    "ALPHA_PAPER_M_S2_V",
    "KE_PAPER",
    "axis_observer_gains",
    "bench_cases",
    "butterworth_coefficients",
    "butterworth_init",
    "butterworth_step",
    "discretize_observer",
    "discretize_observer_axes",
    "lqr_observer_gain",
    "observer_init",
    "observer_matrices",
    "observer_step",
    "raw_step",
]

#: The paper's estimator gain K_e = [-316, 101, 5050]^T (section 2.3), for r = [delta, x,
#: x_dot] in V, m, m/s; units V/m, 1/s, 1/s^2 (value kept in control.params.gains).
KE_PAPER = np.array(K_E_PAPER)
#: ADXL320 sensitivity at 3 V supply (174 mV/g) as an acceleration scale, m/s^2 per V.
#: The paper's K_e places its poles near -48 +/- 48j and -3.8 1/s at this value.
ALPHA_PAPER_M_S2_V = _ALPHA_PAPER


def observer_matrices(alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (6)-(7): the per-axis measurement model ``A`` (3x3), ``B`` (3,), ``C`` (3,).

    Parameters
    ----------
    alpha
        Accelerometer scale, m/s^2 per V (rad/s^2 per V for theta_z).

    Returns
    -------
    A, B, C
        ``A = [[0,0,0],[0,0,1],[-alpha,0,0]]``, ``B = [0,0,alpha]``, ``C = [0,1,0]``.
    """
    A = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-alpha, 0.0, 0.0]])
    B = np.array([0.0, 0.0, alpha])
    C = np.array([0.0, 1.0, 0.0])
    return A, B, C


def lqr_observer_gain(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Eq. (8)-(10): observer gain ``K`` from the dual LQR problem (the paper's method).

    The paper solves the LQR problem for ``q_dot = A' q + B' u'`` with ``A' = A^T`` and
    ``B' = C^T``; the observer gain is the transpose of that LQR gain,
    ``K = (R^-1 B'^T P)^T = P C^T R^-1``, with ``P`` the stabilizing solution of
    ``A P + P A^T - P C^T R^-1 C P + Q = 0``.

    Parameters
    ----------
    A
        State matrix, (n, n).
    C
        Output matrix, (n,) for one measurement or (p, n).
    Q
        State weight, (n, n), symmetric positive semi-definite.
    R
        Measurement weight, scalar or (p, p), symmetric positive definite.

    Returns
    -------
    numpy.ndarray
        ``K``, shape (n,) for a single measurement, else (n, p).
    """
    A = np.asarray(A, dtype=float)
    C2 = np.atleast_2d(np.asarray(C, dtype=float))
    R2 = np.atleast_2d(np.asarray(R, dtype=float))
    P = scipy.linalg.solve_continuous_are(A.T, C2.T, np.asarray(Q, dtype=float), R2)
    K_lqr = np.linalg.solve(R2, C2 @ P)  # LQR gain of the dual problem, (p, n)
    K = K_lqr.T
    return K[:, 0].copy() if K.shape[1] == 1 else K


def axis_observer_gains(
    alphas: np.ndarray, K_ref: np.ndarray = KE_PAPER, alpha_ref: float = ALPHA_PAPER_M_S2_V
) -> np.ndarray:
    """Per-axis gains that give every axis the poles ``K_ref`` has at ``alpha_ref``.

    The characteristic polynomial of ``A - K C`` is
    ``s^3 + k_2 s^2 + k_3 s - k_1 alpha`` (``k_1`` is negative in the paper's gain), so
    the poles depend on ``alpha`` only through ``k_1 alpha``. Scaling ``k_1`` by
    ``alpha_ref / alpha`` keeps them. The paper says only that "a similar estimator"
    serves the other axes; theta_z's alpha is about ten times larger, and reusing
    ``K_ref`` unchanged would move its offset pole.

    Parameters
    ----------
    alphas
        Scale of each axis, (n_axes,).
    K_ref
        Reference gain, (3,).
    alpha_ref
        The scale ``K_ref`` was designed for.

    Returns
    -------
    numpy.ndarray
        Gains, (n_axes, 3).
    """
    alphas = np.asarray(alphas, dtype=float)
    K = np.tile(np.asarray(K_ref, dtype=float), (alphas.size, 1))
    K[:, 0] *= alpha_ref / alphas
    return K


def discretize_observer(alpha: float, K: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (8) sampled exactly at the loop period with zero-order-hold inputs.

    Eq. (8) is ``r_hat_dot = (A - K C) r_hat + K x_m + B a_m``: a linear system driven by
    the two measurements. Holding both constant over one period ``dt``, the exact
    solution is ``r_hat[k] = Phi r_hat[k-1] + G [x_m, a_m]`` with

    .. math::

        \\exp\\left(\\begin{bmatrix} A - K C & [K\\;B] \\\\ 0 & 0 \\end{bmatrix} dt\\right)
        = \\begin{bmatrix} \\Phi & G \\\\ 0 & I \\end{bmatrix}.

    Parameters
    ----------
    alpha
        Accelerometer scale of the axis.
    K
        Observer gain, (3,).
    dt
        Loop period, s.

    Returns
    -------
    Phi, G
        Transition matrix (3, 3) and input matrix (3, 2) for inputs ``[x_m, a_m]``.
    """
    A, B, C = observer_matrices(alpha)
    K = np.asarray(K, dtype=float).reshape(3)
    M = np.zeros((5, 5))
    M[:3, :3] = A - np.outer(K, C)
    M[:3, 3] = K
    M[:3, 4] = B
    E = scipy.linalg.expm(M * dt)
    return E[:3, :3].copy(), E[:3, 3:].copy()


def discretize_observer_axes(
    alphas: np.ndarray, K: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`discretize_observer` for every axis: ``Phi`` (n, 3, 3) and ``G`` (n, 3, 2).

    Parameters
    ----------
    alphas
        Scale of each axis, (n,): for the arm ``[alpha, alpha, alpha,
        alpha / ACCEL_BASELINE_M]``.
    K
        Gains, (n, 3) (e.g. from :func:`axis_observer_gains`) or one (3,) for all.
    dt
        Loop period, s.
    """
    alphas = np.asarray(alphas, dtype=float)
    K = np.asarray(K, dtype=float)
    if K.ndim == 1:
        K = np.tile(K, (alphas.size, 1))
    Phi = np.empty((alphas.size, 3, 3))
    G = np.empty((alphas.size, 3, 2))
    for j in range(alphas.size):
        Phi[j], G[j] = discretize_observer(float(alphas[j]), K[j], dt)
    return Phi, G


def observer_init(x_m: np.ndarray, a_m_v: np.ndarray) -> np.ndarray:
    """A starting estimate ``r_hat`` (n, 3): at rest where measured, offset = reading.

    Taking the first accelerometer reading as the offset assumes the arm starts at rest,
    which is how a session starts; any error decays with the slow observer pole.
    """
    x_m = np.asarray(x_m, dtype=float)
    r_hat = np.zeros((x_m.size, 3))
    r_hat[:, 0] = np.asarray(a_m_v, dtype=float)
    r_hat[:, 1] = x_m
    return r_hat


@numba.njit(cache=True, error_model="numpy")
def observer_step(
    r_hat: np.ndarray, x_m: np.ndarray, a_m_v: np.ndarray, Phi: np.ndarray, G: np.ndarray
) -> np.ndarray:
    """Eq. (8), one sampled step for every axis: ``r_hat[k] = Phi r_hat[k-1] + G u[k]``.

    The samples ``u[k] = [x_m[k], a_m[k]]`` taken at this tick are held over the period
    that ends at this tick, so the returned estimate belongs to the time of the samples.
    Holding them forward instead would make the estimate lag by half a period; this
    choice makes it lead by about half a period (0.5 ms at 1 kHz) instead.

    Parameters
    ----------
    r_hat
        Previous estimate, (n, 3): ``[delta (V), x, x_dot]`` per axis.
    x_m
        Positions from the potentiometers' forward kinematics, (n,).
    a_m_v
        Accelerometer voltages per axis, (n,).
    Phi, G
        From :func:`discretize_observer_axes`, (n, 3, 3) and (n, 3, 2).

    Returns
    -------
    numpy.ndarray
        New estimate, (n, 3).
    """
    n = r_hat.shape[0]
    out = np.empty((n, 3))
    for j in range(n):
        for i in range(3):
            acc = G[j, i, 0] * x_m[j] + G[j, i, 1] * a_m_v[j]
            for m in range(3):
                acc += Phi[j, i, m] * r_hat[j, m]
            out[j, i] = acc
    return out


def butterworth_coefficients(
    cutoff_hz: float = 50.0, dt: float = 1e-3, order: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's baseline (section 4.1): a low-pass Butterworth filter, ``(b, a)``.

    Computed offline with :func:`scipy.signal.butter` (bilinear transform, digital
    cutoff at ``cutoff_hz``). Only ``order=2`` runs on the biquad of
    :func:`butterworth_step`.

    Returns
    -------
    b, a
        Numerator and denominator, (3,) each for order 2, ``a[0] == 1``.
    """
    b, a = scipy.signal.butter(order, cutoff_hz, btype="low", fs=1.0 / dt)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def butterworth_init(x0: np.ndarray, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Filter state (n, 3) at rest at ``x0``: ``[z1, z2, x_f_prev]`` per axis.

    ``z1, z2`` are the direct form II transposed delay states for a constant input
    ``x0`` (unit DC gain, so the output is ``x0``); the third column is the previous
    filtered position for the velocity difference.
    """
    x0 = np.asarray(x0, dtype=float)
    z = np.empty((x0.size, 3))
    z[:, 1] = (b[2] - a[2]) * x0
    z[:, 0] = (b[1] - a[1]) * x0 + z[:, 1]
    z[:, 2] = x0
    return z


@numba.njit(cache=True, error_model="numpy")
def butterworth_step(
    z: np.ndarray, x_m: np.ndarray, b: np.ndarray, a: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Baseline: 2nd-order low-pass of position, velocity by backward difference.

    Direct form II transposed, per axis:
    ``y = b0 x + z1; z1 <- b1 x - a1 y + z2; z2 <- b2 x - a2 y``, then
    ``v = (y - y_prev) / dt``.

    Parameters
    ----------
    z
        State from :func:`butterworth_init` or the previous call, (n, 3).
    x_m
        Measured positions, (n,).
    b, a
        From :func:`butterworth_coefficients`.
    dt
        Sample period, s.

    Returns
    -------
    x_f, v, z_new
        Filtered positions (n,), velocities (n,), new state (n, 3).
    """
    n = x_m.shape[0]
    x_f = np.empty(n)
    v = np.empty(n)
    z_new = np.empty((n, 3))
    for j in range(n):
        y = b[0] * x_m[j] + z[j, 0]
        z_new[j, 0] = b[1] * x_m[j] - a[1] * y + z[j, 1]
        z_new[j, 1] = b[2] * x_m[j] - a[2] * y
        z_new[j, 2] = y
        x_f[j] = y
        v[j] = (y - z[j, 2]) / dt
    return x_f, v, z_new


@numba.njit(cache=True, error_model="numpy")
def raw_step(x_m: np.ndarray, x_prev: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Raw baseline: position as measured, velocity ``(x_m - x_prev) / dt``.

    Returns
    -------
    x, v
        Copies of the positions (n,) and the backward-difference velocities (n,).
    """
    n = x_m.shape[0]
    x = np.empty(n)
    v = np.empty(n)
    for j in range(n):
        x[j] = x_m[j]
        v[j] = (x_m[j] - x_prev[j]) / dt
    return x, v


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """Hot-path calls with realistic inputs, for ``pneuwrex bench``."""
    dt = 1e-3
    alphas = np.array([56.4, 56.4, 56.4, 56.4 / 0.1])
    Phi, G = discretize_observer_axes(alphas, axis_observer_gains(alphas), dt)
    x_m = np.array([0.05, 0.40, -0.10, 0.3])
    a_m = np.array([1.51, 1.49, 1.32, 0.01])
    r_hat = observer_init(x_m, a_m)
    b, a = butterworth_coefficients(50.0, dt)
    z = butterworth_init(x_m, b, a)
    x_prev = x_m - 1e-4
    return [
        ("estimator.observer_step", lambda: observer_step(r_hat, x_m, a_m, Phi, G)),
        ("estimator.butterworth_step", lambda: butterworth_step(z, x_m, b, a, dt)),
        ("estimator.raw_step", lambda: raw_step(x_m, x_prev, dt)),
    ]
