"""The pneumatic force law: chamber dynamics (14, 16), mass flows (17), leakage (18), errors (19).

Per cylinder ``n`` (vectors of length ``n``, one entry per cylinder): ``f_A``/``f_B`` are
the cap-side/rod-side chamber forces on the piston (``p a``, N), ``a_A``/``a_B`` the piston
areas (m^2), ``V_A``/``V_B`` the chamber volumes (m^3), ``mdot`` mass flow *into* a chamber
through its valve and ``l`` through leakage (kg/s). Diagonal gain matrices are passed by
their diagonals.

``R`` is the specific gas constant of air (J/(kg K), ``control.params.physical.R_AIR_J_KG_K``):
the paper calls it universal, but eq. (14) is only right in these units with the
specific constant. ``k`` is the ratio of specific heats, ``T`` the air temperature (K).

The valves take channel order (chamber ``2n`` = cylinder ``n``'s cap side, ``2n + 1`` its rod
side); :func:`interleave` and :func:`chamber_forces_from_pressure` convert.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

__all__ = [
    "bench_cases",
    "chamber_force_rate",
    "chamber_forces_from_pressure",
    "chamber_volumes",
    "force_errors",
    "interleave",
    "leak_update",
    "mass_flows",
    "pressure_prefilter",
]


@numba.njit(cache=True, error_model="numpy")
def chamber_force_rate(
    f: np.ndarray,
    mdot_kg_s: np.ndarray,
    l_kg_s: np.ndarray,
    a_m2: np.ndarray,
    V_m3: np.ndarray,
    Vdot_m3_s: np.ndarray,
    k: float,
    R: float,
    T: float,
) -> np.ndarray:
    """Eqs. (14), (16): ``f_dot = V^-1 k (R T a (mdot + l) - V_dot f)`` for either side, N/s.

    The adiabatic chamber-pressure equation written in force units (``f = p a``). The
    same function serves cap and rod sides (pass that side's area, volume and rates), and
    the simulated plant may use it too.

    Parameters
    ----------
    f
        Chamber forces, (n,), N.
    mdot_kg_s
        Valve mass flow into each chamber, (n,).
    l_kg_s
        Leakage flow into each chamber, (n,).
    a_m2
        Piston areas on this side, (n,).
    V_m3, Vdot_m3_s
        Chamber volumes and their rates, (n,).
    k, R, T
        Ratio of specific heats, specific gas constant J/(kg K), temperature K.
    """
    n = f.shape[0]
    out = np.empty(n)
    RT = R * T
    for i in range(n):
        out[i] = k * (RT * a_m2[i] * (mdot_kg_s[i] + l_kg_s[i]) - Vdot_m3_s[i] * f[i]) / V_m3[i]
    return out


@numba.njit(cache=True, error_model="numpy")
def chamber_volumes(
    l_m: np.ndarray,
    ldot_m_s: np.ndarray,
    l_retracted_m: np.ndarray,
    stroke_m: np.ndarray,
    a_A_m2: np.ndarray,
    a_B_m2: np.ndarray,
    V_dead_A_m3: np.ndarray,
    V_dead_B_m3: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (15)'s ``V_A``, ``V_B`` and their rates from cylinder length ``l`` and ``l_dot``.

    The piston travel is ``x_p = l - l_retracted`` (0 fully retracted, ``stroke``
    fully extended). The cap side grows with extension, the rod side shrinks:
    ``V_A = V_dead_A + a_A x_p``, ``V_B = V_dead_B + a_B (stroke - x_p)``,
    ``V_dot_A = a_A l_dot``, ``V_dot_B = -a_B l_dot``. ``x_p`` is clipped to the stroke
    so that a kinematic estimate past an end stop cannot give a volume below the dead
    volume (the paper does not say how it handles this).

    Returns
    -------
    V_A, V_B, Vdot_A, Vdot_B
        (n,) each, m^3 and m^3/s.
    """
    n = l_m.shape[0]
    V_A = np.empty(n)
    V_B = np.empty(n)
    Vd_A = np.empty(n)
    Vd_B = np.empty(n)
    for i in range(n):
        x_p = min(max(l_m[i] - l_retracted_m[i], 0.0), stroke_m[i])
        V_A[i] = V_dead_A_m3[i] + a_A_m2[i] * x_p
        V_B[i] = V_dead_B_m3[i] + a_B_m2[i] * (stroke_m[i] - x_p)
        Vd_A[i] = a_A_m2[i] * ldot_m_s[i]
        Vd_B[i] = -a_B_m2[i] * ldot_m_s[i]
    return V_A, V_B, Vd_A, Vd_B


@numba.njit(cache=True, error_model="numpy")
def pressure_prefilter(
    p_prev_pa: np.ndarray,
    p_pa: np.ndarray,
    V_A_m3: np.ndarray,
    V_B_m3: np.ndarray,
    Vdot_A_m3_s: np.ndarray,
    Vdot_B_m3_s: np.ndarray,
    k: float,
    cutoff_hz: float,
    dt: float,
) -> np.ndarray:
    """Chamber pressures for the force law: the readings low-passed, the piston's
    compression predicted (not in the paper).

    Eqs. (17)-(19) act on every sample's measured pressure. Near atmosphere the inverse
    valve map of eq. (24) has a large gain (little exhaust flow per volt), so a chamber
    at its floor ``f_0`` turns transducer noise into spool chatter. Each channel is
    therefore predicted one sample ahead by eq. (14) without valve or leak flow,
    ``p' = -k (V' / V) p`` (the compression the piston's own motion causes, from the
    estimated cylinder velocity), and corrected towards the new reading by
    ``beta = 1 - exp(-2 pi cutoff_hz dt)``. Noise and the valve's effect pass as through
    a first-order low-pass at ``cutoff_hz`` (lag ``atan(f / cutoff_hz)``); the
    compression, which a plain low-pass would also delay, is followed without lag.

    Parameters
    ----------
    p_prev_pa
        The previous output, Pa absolute, channel order (``2i`` cap side, ``2i + 1`` rod
        side of cylinder ``i``); an entry that is not a positive number (a fresh or
        faulted state) starts that channel at its reading.
    p_pa
        The new readings, Pa absolute, channel order.
    V_A_m3, V_B_m3, Vdot_A_m3_s, Vdot_B_m3_s
        Chamber volumes and their rates per cylinder (:func:`chamber_volumes`).
    k
        Ratio of specific heats.
    cutoff_hz
        Cut-off of the correction, Hz; 0 passes ``p_pa`` through (the paper's law).
    dt
        Sample period, s.

    Returns
    -------
    numpy.ndarray
        The pressures the force law uses, Pa absolute, shape of ``p_pa``.
    """
    out = p_pa.copy()
    if cutoff_hz <= 0.0:
        return out
    beta = 1.0 - np.exp(-2.0 * np.pi * cutoff_hz * dt)
    for i in range(p_pa.shape[0]):
        prev = p_prev_pa[i]
        if prev > 0.0:  # false for NaN too
            c = i // 2
            if i % 2 == 0:
                pred = prev * (1.0 - dt * k * Vdot_A_m3_s[c] / V_A_m3[c])
            else:
                pred = prev * (1.0 - dt * k * Vdot_B_m3_s[c] / V_B_m3[c])
            out[i] = pred + beta * (p_pa[i] - pred)
    return out


@numba.njit(cache=True, error_model="numpy")
def chamber_forces_from_pressure(
    p_chamber_pa: np.ndarray, a_A_m2: np.ndarray, a_B_m2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Actual chamber forces of eq. (19), ``f = p a``, from pressures in channel order.

    Parameters
    ----------
    p_chamber_pa
        Absolute pressures, (2n,): chamber ``2i`` cap side, ``2i + 1`` rod side.
    a_A_m2, a_B_m2
        Piston areas, (n,).

    Returns
    -------
    f_A, f_B
        (n,) each, N.
    """
    n = a_A_m2.shape[0]
    f_A = np.empty(n)
    f_B = np.empty(n)
    for i in range(n):
        f_A[i] = p_chamber_pa[2 * i] * a_A_m2[i]
        f_B[i] = p_chamber_pa[2 * i + 1] * a_B_m2[i]
    return f_A, f_B


@numba.njit(cache=True, error_model="numpy")
def interleave(x_A: np.ndarray, x_B: np.ndarray) -> np.ndarray:
    """Cap-side and rod-side vectors (n,) into channel order (2n,): ``[A0, B0, A1, B1, ...]``."""
    n = x_A.shape[0]
    out = np.empty(2 * n)
    for i in range(n):
        out[2 * i] = x_A[i]
        out[2 * i + 1] = x_B[i]
    return out


@numba.njit(cache=True, error_model="numpy")
def force_errors(
    f_A: np.ndarray, f_B: np.ndarray, f_A_d: np.ndarray, f_B_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (19): ``f_tilde_A = f_A - f_A^d`` and ``f_tilde_B = f_B - f_B^d``, N."""
    n = f_A.shape[0]
    ft_A = np.empty(n)
    ft_B = np.empty(n)
    for i in range(n):
        ft_A[i] = f_A[i] - f_A_d[i]
        ft_B[i] = f_B[i] - f_B_d[i]
    return ft_A, ft_B


@numba.njit(cache=True, error_model="numpy")
def mass_flows(
    f_A: np.ndarray,
    f_B: np.ndarray,
    f_A_d: np.ndarray,
    f_B_d: np.ndarray,
    fdot_A_d: np.ndarray,
    fdot_B_d: np.ndarray,
    V_A: np.ndarray,
    V_B: np.ndarray,
    Vdot_A: np.ndarray,
    Vdot_B: np.ndarray,
    a_A: np.ndarray,
    a_B: np.ndarray,
    l_hat_A: np.ndarray,
    l_hat_B: np.ndarray,
    JcJe_inv_s: np.ndarray,
    Psi: np.ndarray,
    Omega: np.ndarray,
    k: float,
    R: float,
    T: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (17): the mass flows that make each chamber force follow its desired force.

    .. math::

        \\dot m_A = -\\hat l_A + \\frac{1}{RT} A_A^{-1} \\left(\\dot V_A f_A
            + \\frac{1}{k} V_A \\left(\\dot f_A^d - \\Psi^{-1} J_c J_e^{-1} s
            - \\Omega \\tilde f_A\\right)\\right)

    and for the rod side the same with ``+ Psi^-1 J_c J_e^-1 s``. Substituted into
    eqs. (14), (16) with ``l_hat = l`` this gives
    ``f_tilde_dot_A = -Omega f_tilde_A - Psi^-1 J_c J_e^-1 s`` (and ``+`` on the rod side):
    the force error decays at rate ``Omega``, pushed only by the coupling term that
    Appendix C needs to cancel ``f_tilde^T J_c J_e^-1 s`` in ``V_dot``.

    Parameters
    ----------
    f_A, f_B
        Actual chamber forces, (n,), N.
    f_A_d, f_B_d, fdot_A_d, fdot_B_d
        Desired chamber forces and rates (from eq. 13), (n,), N and N/s.
    V_A, V_B, Vdot_A, Vdot_B
        Chamber volumes and rates, (n,), m^3 and m^3/s.
    a_A, a_B
        Piston areas, (n,), m^2.
    l_hat_A, l_hat_B
        Leakage estimates, (n,), kg/s.
    JcJe_inv_s
        ``J_c J_e^-1 s``, (n,), m/s: the caller computes it with a linear solve.
    Psi
        Diagonal of Psi, (n,), m/N (> 0).
    Omega
        Diagonal of Omega, (n,), 1/s (> 0).
    k, R, T
        Ratio of specific heats, specific gas constant J/(kg K), temperature K.

    Returns
    -------
    mdot_A, mdot_B
        Valve mass flows into each chamber, (n,), kg/s.
    """
    n = f_A.shape[0]
    mdot_A = np.empty(n)
    mdot_B = np.empty(n)
    inv_RT = 1.0 / (R * T)
    inv_k = 1.0 / k
    for i in range(n):
        c = JcJe_inv_s[i] / Psi[i]
        ft_A = f_A[i] - f_A_d[i]
        ft_B = f_B[i] - f_B_d[i]
        mdot_A[i] = -l_hat_A[i] + inv_RT / a_A[i] * (
            Vdot_A[i] * f_A[i] + inv_k * V_A[i] * (fdot_A_d[i] - c - Omega[i] * ft_A)
        )
        mdot_B[i] = -l_hat_B[i] + inv_RT / a_B[i] * (
            Vdot_B[i] * f_B[i] + inv_k * V_B[i] * (fdot_B_d[i] + c - Omega[i] * ft_B)
        )
    return mdot_A, mdot_B


@numba.njit(cache=True, error_model="numpy")
def leak_update(
    l_hat_A: np.ndarray,
    l_hat_B: np.ndarray,
    ft_A: np.ndarray,
    ft_B: np.ndarray,
    V_A: np.ndarray,
    V_B: np.ndarray,
    a_A: np.ndarray,
    a_B: np.ndarray,
    Phi: np.ndarray,
    Omega: np.ndarray,
    k: float,
    R: float,
    T: float,
    l_min_kg_s: float,
    l_max_kg_s: float,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (18): ``l_hat_dot = k R T Phi^-1 A V^-1 Omega f_tilde``, one Euler step, bounded.

    As printed, eq. (18) carries ``Omega``; Appendix C's eq. (44) needs ``Psi`` there to
    cancel the leakage cross term exactly. With diagonal gains the printed law is the
    Lyapunov law with ``Phi`` replaced by ``Phi Psi Omega^-1`` (still positive definite),
    so it is just as stable; we keep the printed form. Not in the paper: the estimate
    is held within ``[l_min, l_max]`` by projection (no update pushes it further out),
    so that a saturated valve or a sensor fault cannot wind it up without bound.

    Parameters
    ----------
    l_hat_A, l_hat_B
        Leakage estimates, (n,), kg/s.
    ft_A, ft_B
        Force errors of eq. (19), (n,), N.
    V_A, V_B, a_A, a_B
        Volumes (m^3) and areas (m^2), (n,).
    Phi
        Diagonal of Phi, (n,), N^2 s / kg^2 (> 0).
    Omega
        Diagonal of Omega, (n,), 1/s.
    k, R, T
        Ratio of specific heats, specific gas constant J/(kg K), temperature K.
    l_min_kg_s, l_max_kg_s
        Bounds of the estimate (``-inf``/``inf`` for none).
    dt
        Step, s.

    Returns
    -------
    l_hat_A, l_hat_B
        New estimates, (n,), kg/s.
    """
    n = l_hat_A.shape[0]
    new_A = np.empty(n)
    new_B = np.empty(n)
    kRT = k * R * T
    for i in range(n):
        rate_A = kRT / Phi[i] * a_A[i] / V_A[i] * Omega[i] * ft_A[i]
        rate_B = kRT / Phi[i] * a_B[i] / V_B[i] * Omega[i] * ft_B[i]
        new_A[i] = _bounded_step(l_hat_A[i], rate_A, l_min_kg_s, l_max_kg_s, dt)
        new_B[i] = _bounded_step(l_hat_B[i], rate_B, l_min_kg_s, l_max_kg_s, dt)
    return new_A, new_B


@numba.njit(cache=True, error_model="numpy")
def _bounded_step(x: float, rate: float, lo: float, hi: float, dt: float) -> float:
    if (x >= hi and rate > 0.0) or (x <= lo and rate < 0.0):
        return min(max(x, lo), hi)
    return min(max(x + dt * rate, lo), hi)


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """Hot-path calls with realistic inputs, for ``pneuwrex bench``."""
    n = 4
    a_A = np.full(n, np.pi * 0.0254**2)
    a_B = a_A - np.pi * 0.008**2
    l_m, ldot = np.full(n, 0.20), np.full(n, 0.05)
    l_ret, stroke, V_dead = np.full(n, 0.17), np.full(n, 0.0762), np.full(n, 8e-5)
    V_A, V_B, Vd_A, Vd_B = chamber_volumes(l_m, ldot, l_ret, stroke, a_A, a_B, V_dead, V_dead)
    p = np.array([2.1e5, 1.6e5, 1.9e5, 1.7e5, 1.5e5, 1.5e5, 2.4e5, 1.3e5])
    f_A, f_B = chamber_forces_from_pressure(p, a_A, a_B)
    f_A_d = f_A + 3.0
    f_B_d = f_B - 2.0
    fd = np.full(n, 50.0)
    l_hat = np.full(n, 1e-4)
    c = np.array([0.01, -0.02, 0.0, 0.03])
    Psi = np.full(n, 0.01)
    Omega = np.full(n, 100.0)
    Phi = np.full(n, 6e11)
    k, R, T = 1.4, 287.05, 293.15
    ft_A, ft_B = force_errors(f_A, f_B, f_A_d, f_B_d)
    return [
        (
            "force.chamber_volumes",
            lambda: chamber_volumes(l_m, ldot, l_ret, stroke, a_A, a_B, V_dead, V_dead),
        ),
        (
            "force.mass_flows",
            lambda: mass_flows(
                f_A, f_B, f_A_d, f_B_d, fd, fd, V_A, V_B, Vd_A, Vd_B, a_A, a_B,
                l_hat, l_hat, c, Psi, Omega, k, R, T,
            ),
        ),
        (
            "force.leak_update",
            lambda: leak_update(
                l_hat, l_hat, ft_A, ft_B, V_A, V_B, a_A, a_B, Phi, Omega, k, R, T,
                -1e-3, 1e-3, 1e-3,
            ),
        ),
        (
            "force.chamber_force_rate",
            lambda: chamber_force_rate(f_A, l_hat, l_hat, a_A, V_A, Vd_A, k, R, T),
        ),
        (
            "force.pressure_prefilter",
            lambda: pressure_prefilter(p, p + 300.0, V_A, V_B, Vd_A, Vd_B, k, 50.0, 1e-3),
        ),
    ]
