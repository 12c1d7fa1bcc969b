"""Chamber-force selection: eqs. (12), (13) and (26), and the rates of eq. (13).

Per cylinder ``n``: ``f_A`` is the force of the cap-side (non-rod) chamber on the piston,
``f_B`` that of the rod-side chamber, ``f_atm`` the force of the atmosphere on the exposed
rod (``P_ATM_PA * a_rod``). All in N. A positive net force extends the rod.

Correction of the printed eq. (13) (and (26))
---------------------------------------------
The paper prints ``f_B^d = E + f_0 + min(-f_n^d, 0)``. With it,
``f_A^d - f_B^d - f_atm = max(f, 0) - min(-f, 0)``, which is ``2 f`` for ``f > 0`` and
``0`` for ``f < 0``: not the requested net force. The rod side must take the negative
part, ``f_B^d = E + f_0 + max(-f_n^d, 0)`` (equivalently ``f_0 - min(f_n^d, 0)``); then
``f_A^d - f_B^d - f_atm = max(f, 0) - max(-f, 0) = f`` for every ``f``, as eq. (12)
requires. That is what this module computes, with and without the smoothing term
``E = exp(-delta |f|) / (2 delta)``.

Choice of ``f_0``: the lowest force air can make is atmospheric pressure on a piston
face. If ``f_0`` is slightly above ``P_ATM_PA * a_B`` (the rod-side face), then
``f_A^d >= f_0 + f_atm >= P_ATM_PA * a_A`` as well, so one ``f_0`` serves both chambers.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

__all__ = [
    "bench_cases",
    "desired_chamber_forces",
    "desired_chamber_forces_unsmoothed",
    "hand_over_pinned_exhaust",
    "net_force",
]


@numba.njit(cache=True, error_model="numpy")
def net_force(f_A: np.ndarray, f_B: np.ndarray, f_atm: np.ndarray) -> np.ndarray:
    """Eq. (12): net cylinder force ``f_n = f_A - f_B - f_atm``, N, (n,)."""
    n = f_A.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = f_A[i] - f_B[i] - f_atm[i]
    return out


@numba.njit(cache=True, error_model="numpy")
def desired_chamber_forces(
    f_n_d: np.ndarray,
    fdot_n_d: np.ndarray,
    f_0: np.ndarray,
    f_atm: np.ndarray,
    delta: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (13) (sign-corrected, see the module docstring): smoothed chamber forces.

    .. math::

        f_A^d = \\frac{e^{-\\delta |f|}}{2 \\delta} + f_0 + f_{atm} + \\max(f, 0), \\qquad
        f_B^d = \\frac{e^{-\\delta |f|}}{2 \\delta} + f_0 + \\max(-f, 0)

    with ``f = f_n^d``, and their time derivatives by the chain rule,
    ``fdot_A^d = (H(f) - sgn(f) e^{-delta |f|} / 2) fdot_n^d`` and
    ``fdot_B^d = (-H(-f) - sgn(f) e^{-delta |f|} / 2) fdot_n^d``. Both slopes tend to
    ``+1/2`` and ``-1/2`` from either side of ``f = 0`` (continuous first derivative,
    the point of the smoothing term), and ``fdot_A^d - fdot_B^d = fdot_n^d`` always.

    Parameters
    ----------
    f_n_d
        Desired net cylinder forces, (n,), N.
    fdot_n_d
        Their time derivatives, (n,), N/s.
    f_0
        Minimum chamber force per cylinder, (n,), N.
    f_atm
        Atmospheric force on each exposed rod, (n,), N.
    delta
        Smoothing constant, 1/N, > 0 (the term adds ``1 / (2 delta)`` at zero force).

    Returns
    -------
    f_A_d, f_B_d, fdot_A_d, fdot_B_d
        (n,) each: N, N, N/s, N/s.
    """
    n = f_n_d.shape[0]
    f_A = np.empty(n)
    f_B = np.empty(n)
    fd_A = np.empty(n)
    fd_B = np.empty(n)
    half_inv = 0.5 / delta
    for i in range(n):
        f = f_n_d[i]
        e = np.exp(-delta * abs(f))
        E = half_inv * e
        if f > 0.0:
            f_A[i] = E + f_0[i] + f_atm[i] + f
            f_B[i] = E + f_0[i]
            dA = 1.0 - 0.5 * e
            dB = -0.5 * e
        elif f < 0.0:
            f_A[i] = E + f_0[i] + f_atm[i]
            f_B[i] = E + f_0[i] - f
            dA = 0.5 * e
            dB = 0.5 * e - 1.0
        else:
            f_A[i] = E + f_0[i] + f_atm[i]
            f_B[i] = E + f_0[i]
            dA = 0.5
            dB = -0.5
        fd_A[i] = dA * fdot_n_d[i]
        fd_B[i] = dB * fdot_n_d[i]
    return f_A, f_B, fd_A, fd_B


@numba.njit(cache=True, error_model="numpy")
def desired_chamber_forces_unsmoothed(
    f_n_d: np.ndarray,
    fdot_n_d: np.ndarray,
    f_0: np.ndarray,
    f_atm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (26) (sign-corrected like eq. 13): chamber forces without smoothing.

    ``f_A^d = f_0 + f_atm + max(f, 0)``, ``f_B^d = f_0 + max(-f, 0)``; the slopes jump
    from (0, -1) to (1, 0) as ``f_n^d`` crosses zero (the paper's comparison case, Fig. 12).
    At exactly zero the one-sided mean (1/2, -1/2) is used.

    Returns
    -------
    f_A_d, f_B_d, fdot_A_d, fdot_B_d
        (n,) each: N, N, N/s, N/s.
    """
    n = f_n_d.shape[0]
    f_A = np.empty(n)
    f_B = np.empty(n)
    fd_A = np.empty(n)
    fd_B = np.empty(n)
    for i in range(n):
        f = f_n_d[i]
        f_A[i] = f_0[i] + f_atm[i] + max(f, 0.0)
        f_B[i] = f_0[i] + max(-f, 0.0)
        if f > 0.0:
            dA, dB = 1.0, 0.0
        elif f < 0.0:
            dA, dB = 0.0, -1.0
        else:
            dA, dB = 0.5, -0.5
        fd_A[i] = dA * fdot_n_d[i]
        fd_B[i] = dB * fdot_n_d[i]
    return f_A, f_B, fd_A, fd_B


@numba.njit(cache=True, error_model="numpy")
def hand_over_pinned_exhaust(
    f_A: np.ndarray,
    f_B: np.ndarray,
    f_A_d: np.ndarray,
    f_B_d: np.ndarray,
    pinned: np.ndarray,
    share: float,
    e_max_pa: float,
    a_B_m2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Raise both chamber targets by what a chamber pinned at full exhaust falls short
    (not in the paper).

    A chamber near atmosphere exhausts slowly, however far its spool opens. When its
    valve was at the exhaust limit on the last tick and its force is still above its
    target, eq. (13)'s net force can only be made by the other chamber: both targets
    rise by ``share`` times that shortfall (at most ``e_max_pa a_B``), so ``f_A^d - f_B^d``
    (the net force of eq. 12) is unchanged and the other chamber, which fills from the
    supply, makes the change. Nothing moves while no valve is pinned, so eq. (13) and
    the low chamber forces it chooses hold whenever the valves can follow.

    Parameters
    ----------
    f_A, f_B
        Measured chamber forces, (n,), N.
    f_A_d, f_B_d
        Desired chamber forces of eq. (13), (n,), N.
    pinned
        The last tick's valve states in channel order (``2i`` cap side, ``2i + 1`` rod
        side of cylinder ``i``), (2n,): -1 at the exhaust limit, +1 at the supply limit,
        0 between.
    share
        Fraction of the shortfall handed over, 0-1; 0 gives eq. (13) as printed.
    e_max_pa
        Most either target may rise, as a pressure on the rod face, Pa: a bound on what a
        transducer that reads falsely high (its valve then pinned at exhaust) can push
        into the other chamber.
    a_B_m2
        Rod-side piston areas, (n,), m^2.

    Returns
    -------
    f_A_d, f_B_d
        The targets the force law tracks, (n,) each, N.
    """
    out_A = f_A_d.copy()
    out_B = f_B_d.copy()
    for c in range(f_A.shape[0]):
        e = 0.0
        if pinned[2 * c] < 0.0 and f_A[c] > f_A_d[c]:
            e = f_A[c] - f_A_d[c]
        if pinned[2 * c + 1] < 0.0 and f_B[c] > f_B_d[c]:
            e = max(e, f_B[c] - f_B_d[c])
        e = min(share * e, e_max_pa * a_B_m2[c])
        out_A[c] += e
        out_B[c] += e
    return out_A, out_B


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """Hot-path calls with realistic inputs, for ``pneuwrex bench``."""
    f_n_d = np.array([12.0, -30.0, 0.5, 45.0])
    fdot_n_d = np.array([100.0, -50.0, 20.0, 0.0])
    f_atm = np.full(4, 101_325.0 * 2.0e-4)
    f_0 = np.full(4, 111_000.0 * 1.8e-3)
    f_A = f_0 + f_atm + 20.0
    f_B = f_0 + 10.0
    pinned = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0])
    a_B = np.full(4, 8e-4)
    return [
        (
            "chambers.desired_chamber_forces",
            lambda: desired_chamber_forces(f_n_d, fdot_n_d, f_0, f_atm, 0.05),
        ),
        ("chambers.net_force", lambda: net_force(f_A, f_B, f_atm)),
        (
            "chambers.hand_over_pinned_exhaust",
            lambda: hand_over_pinned_exhaust(f_A + 3.0, f_B, f_A, f_B, pinned, 1.0, 20e3,
                                             a_B),
        ),
    ]
