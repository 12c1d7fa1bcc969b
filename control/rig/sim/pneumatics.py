"""Valves, spools, tubes and chambers of the simulated rig, compiled with numba.

The model, per valve ``i`` feeding chamber ``c = valve_ch[i]``:

- spool: second order, ``x'' = wn^2 (x_cmd - x) - 2 zeta wn x'``, ``x`` the spool position
  as a fraction of half stroke (``x = (u - 5 V) / 5 V`` at rest), hard-limited to +/-1;
- overlap: the supply path opens for ``x > overlap``, the exhaust path for
  ``x < -overlap``, each with a C1 rounded edge (:func:`opening`);
- two ISO 6358 restrictions per valve (supply -> chamber, chamber -> exhaust), each the
  sum of the metering edge and a small leakage conductance (:func:`restriction_flow`);
- tube: a transport delay ``L / c`` on the spool position seen by the flow (so a command
  reaches the chamber ``L / c`` later) and its volume added to the chamber;
- chamber: ``dp/dt = (R T / V) sum(k_j mdot_j) - k_c p V' / V`` with ``k_j`` the filling
  exponent for inflow and the exhaust exponent for outflow, integrated by a linearly
  implicit Euler step (the flow's slope in ``p`` makes the loop stiff).

Every function here is ``@njit(cache=True, error_model="numpy")`` (NumPy semantics for
a division by zero: no check in the hot loop) and callable from Python.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "PP_B",
    "PP_C",
    "PP_K_COMP",
    "PP_K_EXH",
    "PP_K_FILL",
    "PP_OVERLAP",
    "PP_P_ATM",
    "PP_P_MIN",
    "PP_R",
    "PP_RAMP",
    "PP_RHO0",
    "PP_R_LAM",
    "PP_SIZE",
    "PP_T",
    "PP_T0",
    "PP_WN",
    "PP_ZETA",
    "chamber_step",
    "iso6358_flow",
    "opening",
    "pack_pneumatic_params",
    "pneumatic_substep",
    "restriction_flow",
    "run_fixed_volume",
    "spool_step",
]

# Indices of the packed pneumatic parameter vector ``pp`` (module-level ints are
# compile-time constants for numba).
PP_R = 0
PP_T = 1
PP_P_ATM = 2
PP_K_FILL = 3
PP_K_EXH = 4
PP_K_COMP = 5
PP_RHO0 = 6
PP_T0 = 7
PP_P_MIN = 8
PP_C = 9
PP_B = 10
PP_R_LAM = 11
PP_WN = 12
PP_ZETA = 13
PP_OVERLAP = 14
PP_RAMP = 15
# Derived, precomputed once (the hot path avoids repeated sqrt and division):
PP_KFAC = 16  # rho0 * sqrt(T0 / T), kg/m^3
PP_INV_1MB = 17  # 1 / (1 - b)
PP_G_LAM = 18  # phi(r_lam)
PP_SIZE = 19


def pack_pneumatic_params(gas, valve) -> np.ndarray:
    """Pack a :class:`GasConfig` and a :class:`ValveConfig` into the vector ``pp``."""
    pp = np.zeros(PP_SIZE)
    pp[PP_R] = gas.R_j_kg_k
    pp[PP_T] = gas.T_k
    pp[PP_P_ATM] = gas.p_atm_pa
    pp[PP_K_FILL] = gas.k_fill
    pp[PP_K_EXH] = gas.k_exhaust
    pp[PP_K_COMP] = gas.k_compress
    pp[PP_RHO0] = gas.rho0_kg_m3
    pp[PP_T0] = gas.T0_k
    pp[PP_P_MIN] = gas.p_min_pa
    pp[PP_C] = valve.C_m3_s_pa
    pp[PP_B] = valve.b
    pp[PP_R_LAM] = valve.r_laminar
    pp[PP_WN] = 2.0 * np.pi * valve.spool_hz
    pp[PP_ZETA] = valve.spool_zeta
    pp[PP_OVERLAP] = valve.overlap
    pp[PP_RAMP] = valve.ramp
    pp[PP_KFAC] = gas.rho0_kg_m3 * np.sqrt(gas.T0_k / gas.T_k)
    pp[PP_INV_1MB] = 1.0 / (1.0 - valve.b)
    y = (valve.r_laminar - valve.b) / (1.0 - valve.b)
    pp[PP_G_LAM] = np.sqrt(1.0 - y * y)
    return pp


@numba.njit(cache=True, error_model="numpy")
def iso6358_flow(C, b, r_lam, p_up, p_dn, T_up, rho0, T0):
    """ISO 6358 mass flow through a restriction, with a laminar segment near r -> 1.

    ``mdot = C rho0 p_up sqrt(T0 / T_up) * phi(r)``, ``r = p_dn / p_up``, with
    ``phi = 1`` for ``r <= b`` (choked), ``phi = sqrt(1 - ((r - b) / (1 - b))^2)`` for
    ``b < r <= r_lam`` (subsonic) and, for ``r > r_lam``, the straight line from
    ``phi(r_lam)`` to zero at ``r = 1`` (physics.md: bounded slope near equal pressures).

    Parameters
    ----------
    C : float
        Sonic conductance, m^3/(s Pa).
    b : float
        Critical pressure ratio.
    r_lam : float
        Pressure ratio where the laminar segment starts.
    p_up, p_dn : float
        Upstream and downstream absolute pressures, Pa; needs ``p_up >= p_dn > 0``.
    T_up : float
        Upstream temperature, K.
    rho0, T0 : float
        ISO 6358 reference density (kg/m^3) and temperature (K).

    Returns
    -------
    mdot_kg_s, dm_dp_up, dm_dp_dn : float
        Flow (>= 0) and its partial derivatives with respect to both pressures.
    """
    if p_up <= 0.0 or C <= 0.0:
        return 0.0, 0.0, 0.0
    y = (r_lam - b) / (1.0 - b)
    return _iso_flow_fast(C * rho0 * np.sqrt(T0 / T_up), b, 1.0 / (1.0 - b), r_lam,
                          np.sqrt(1.0 - y * y), p_up, p_dn)


@numba.njit(cache=True, error_model="numpy")
def _iso_flow_fast(K, b, inv_1mb, r_lam, g_lam, p_up, p_dn):
    """:func:`iso6358_flow` with ``K = C rho0 sqrt(T0/T)`` and the constants precomputed."""
    if K <= 0.0:
        return 0.0, 0.0, 0.0
    r = p_dn / p_up
    if r <= b:
        return K * p_up, K, 0.0
    if r <= r_lam:
        y = (r - b) * inv_1mb
        g = np.sqrt(1.0 - y * y)
        dg_dr = -y * inv_1mb / g
        return K * p_up * g, K * (g - r * dg_dr), K * dg_dr
    slope = K * g_lam / (1.0 - r_lam)  # mdot = slope * (p_up - p_dn)
    return slope * (p_up - p_dn), slope, -slope


@numba.njit(cache=True, error_model="numpy")
def restriction_flow(C, b, r_lam, p1, p2, T, rho0, T0):
    """Signed ISO 6358 flow from node 1 to node 2 and its derivatives.

    Returns
    -------
    mdot_12_kg_s, dm_dp1, dm_dp2 : float
        Flow, positive when air goes from 1 to 2, and its slopes in both pressures.
    """
    if p1 >= p2:
        m, d_up, d_dn = iso6358_flow(C, b, r_lam, p1, p2, T, rho0, T0)
        return m, d_up, d_dn
    m, d_up, d_dn = iso6358_flow(C, b, r_lam, p2, p1, T, rho0, T0)
    return -m, -d_dn, -d_up


@numba.njit(cache=True, error_model="numpy")
def _restriction_fast(K, pp, p1, p2):
    """:func:`restriction_flow` for ``K = C rho0 sqrt(T0/T)`` with constants from ``pp``."""
    b = pp[PP_B]
    inv = pp[PP_INV_1MB]
    r_lam = pp[PP_R_LAM]
    g_lam = pp[PP_G_LAM]
    if p1 >= p2:
        m, d_up, d_dn = _iso_flow_fast(K, b, inv, r_lam, g_lam, p1, p2)
        return m, d_up, d_dn
    m, d_up, d_dn = _iso_flow_fast(K, b, inv, r_lam, g_lam, p2, p1)
    return -m, -d_dn, -d_up


@numba.njit(cache=True, error_model="numpy")
def _ramp(z, w):
    """C1 ramp: 0 for z <= 0, z^2 / (2 w) up to w, then z - w / 2."""
    if z <= 0.0:
        return 0.0
    if z < w:
        return z * z / (2.0 * w)
    return z - 0.5 * w


@numba.njit(cache=True, error_model="numpy")
def opening(x_spool, overlap, ramp):
    """Open fractions of the supply and exhaust paths for a spool position.

    The overlap is a dead band of ``+/-overlap`` (fraction of half stroke) where both
    metering edges are closed; beyond it the opening grows linearly to 1 at full stroke,
    with the corner rounded over ``ramp`` so the flow is C1 in the spool position.

    Returns
    -------
    a_supply, a_exhaust : float
        Fractions of full opening, 0..1.
    """
    span = 1.0 - overlap - 0.5 * ramp
    a_s = _ramp(x_spool - overlap, ramp) / span
    a_e = _ramp(-x_spool - overlap, ramp) / span
    return min(a_s, 1.0), min(a_e, 1.0)


@numba.njit(cache=True, error_model="numpy")
def spool_step(dt, u_v, x, v, wn, zeta):
    """One semi-implicit Euler step of the spool: returns the new (x, v).

    ``x`` is in fractions of half stroke; the command ``u_v`` (0-10 V) is clipped and the
    spool stops at its ends.
    """
    u = min(max(u_v, 0.0), 10.0)
    x_cmd = (u - 5.0) / 5.0
    a = wn * wn * (x_cmd - x) - 2.0 * zeta * wn * v
    v = v + dt * a
    x = x + dt * v
    # Settled: snap to the command. The decaying error would otherwise sink into
    # subnormal numbers, which cost the CPU a hundred times more per operation.
    if abs(x - x_cmd) < 1e-12 and abs(v) < 1e-9:
        x = x_cmd
        v = 0.0
    if x > 1.0:
        x = 1.0
        v = min(v, 0.0)
    elif x < -1.0:
        x = -1.0
        v = max(v, 0.0)
    return x, v


@numba.njit(cache=True, error_model="numpy")
def chamber_step(dt, p, V, Vdot, sum_km, sum_kdm, pp):
    """One step of a chamber's pressure: flow, then volume change (operator splitting).

    ``dp/dt = (R T / V) * sum_km - k_c p V' / V``. The flow part is a linearly implicit
    Euler step, ``p + dt f / (1 - dt J)`` with ``J`` the flow's slope in ``p`` (stable for
    the stiff flow-pressure loop). The volume part is the polytropic law itself,
    ``p (V / (V + dt V'))^k_c``, to second order in ``dt V' / V``: an Euler step of it
    would sit below the polytrope by ``O(dt^2)`` every step, which adds up to a steady
    loss of the pneumatic spring's energy. Clamped above ``p_min``.

    Parameters
    ----------
    sum_km : float
        Sum over the paths into the chamber of ``k_j * mdot_j``, kg/s.
    sum_kdm : float
        Sum of ``k_j * d mdot_j / d p``, kg/(s Pa).
    """
    RT_V = pp[PP_R] * pp[PP_T] / V
    f = RT_V * sum_km
    den = 1.0 - dt * RT_V * sum_kdm
    if den < 1.0:
        den = 1.0  # an unstable linearization: fall back to explicit Euler
    p_new = p + dt * f / den
    eps = dt * Vdot / V
    k = pp[PP_K_COMP]
    if abs(eps) < 1e-3:
        p_new *= 1.0 - k * eps + 0.5 * k * (k + 1.0) * eps * eps
    elif eps > -1.0:
        p_new *= (1.0 + eps) ** (-k)
    else:
        p_new = pp[PP_P_MIN]
    if p_new < pp[PP_P_MIN]:
        p_new = pp[PP_P_MIN]
    return p_new


@numba.njit(cache=True, error_model="numpy")
def pneumatic_substep(dt, u_v, spool, delay_buf, k_buf, n_delay, p, V, Vdot, p_sup,
                      sup_scale, C_leak_s, C_leak_e, leak_mult, valve_ch, pp,
                      m_leak_out, m_exh_out, work):
    """One substep of every valve, tube and chamber.

    Parameters
    ----------
    dt : float
        Substep, s.
    u_v : (n_valves,) float
        Held spool voltages, V.
    spool : (n_valves, 2) float
        Spool position (fraction of half stroke) and velocity; updated in place.
    delay_buf : (n_valves, n_buf) float
        Ring buffer of past spool positions (the tube's transport delay); updated.
    k_buf : int
        Index of the current slot in ``delay_buf``.
    n_delay : int
        Delay in substeps (``< n_buf``).
    p : (n_chambers,) float
        Chamber pressures, Pa abs; updated in place.
    V, Vdot : (n_chambers,) float
        Chamber volumes (tube included), m^3, and their rates, m^3/s.
    p_sup : float
        Supply pressure, Pa abs.
    sup_scale : (n_valves,) float
        1 for a valve on the supply, 0 for a plugged supply port.
    C_leak_s, C_leak_e : (n_valves,) float
        Leakage conductances supply -> chamber and chamber -> exhaust, m^3/(s Pa).
    leak_mult : float
        Multiplies both leakages (``rig.leak_scale`` times wear).
    valve_ch : (n_valves,) int
        Chamber each valve feeds.
    pp : (PP_SIZE,) float
        Packed gas and valve parameters.
    m_leak_out : (n_chambers,) float
        Output: leakage mass flow into each chamber, kg/s (negative: leaking out).
    m_exh_out : (n_valves,) float
        Output: flow from each valve's chamber port to the exhaust, kg/s.
    work : (2, n_chambers) float
        Scratch space (no allocation on the hot path).

    Returns
    -------
    m_supply_kg_s : float
        Total flow drawn from the supply during this substep.
    """
    nv = u_v.shape[0]
    nc = p.shape[0]
    n_buf = delay_buf.shape[1]
    KC = pp[PP_C] * pp[PP_KFAC]
    kfac = pp[PP_KFAC]
    p_atm = pp[PP_P_ATM]
    k_f = pp[PP_K_FILL]
    k_e = pp[PP_K_EXH]
    # Scratch: sums over the paths into each chamber (rows 0 and 1 of ``work``).
    sum_km = work[0]
    sum_kdm = work[1]
    for c in range(nc):
        m_leak_out[c] = 0.0
        sum_km[c] = 0.0
        sum_kdm[c] = 0.0
    m_supply = 0.0
    k_old = k_buf - n_delay
    if k_old < 0:
        k_old += n_buf
    for i in range(nv):
        x, v = spool_step(dt, u_v[i], spool[i, 0], spool[i, 1], pp[PP_WN], pp[PP_ZETA])
        spool[i, 0] = x
        spool[i, 1] = v
        delay_buf[i, k_buf] = x
        x_d = delay_buf[i, k_old]
        a_s, a_e = opening(x_d, pp[PP_OVERLAP], pp[PP_RAMP])
        c = valve_ch[i]
        pc = p[c]
        Cls = C_leak_s[i] * leak_mult * sup_scale[i]
        Cle = C_leak_e[i] * leak_mult
        Ks = KC * a_s * sup_scale[i] + kfac * Cls
        Ke = KC * a_e + kfac * Cle
        m_s, _, dms = _restriction_fast(Ks, pp, p_sup, pc)
        m_e, dme, _ = _restriction_fast(Ke, pp, pc, p_atm)
        k_s = k_f if m_s > 0.0 else k_e
        k_x = k_f if m_e < 0.0 else k_e
        sum_km[c] += k_s * m_s - k_x * m_e
        sum_kdm[c] += k_s * dms - k_x * dme
        if Ks > 0.0:
            m_leak_out[c] += m_s * (kfac * Cls / Ks)
        if Ke > 0.0:
            m_leak_out[c] -= m_e * (kfac * Cle / Ke)
        m_exh_out[i] = m_e
        if m_s > 0.0:
            m_supply += m_s
    for c in range(nc):
        p[c] = chamber_step(dt, p[c], V[c], Vdot[c], sum_km[c], sum_kdm[c], pp)
    return m_supply


@numba.njit(cache=True, error_model="numpy")
def run_fixed_volume(n_sub, dt, u_v, spool, delay_buf, k_buf, n_delay, p, V, p_sup,
                     sup_scale, C_leak_s, C_leak_e, leak_mult, valve_ch, pp,
                     m_leak_out, m_exh_out, m_exh_avg):
    """Run ``n_sub`` substeps of a network with fixed chamber volumes (the benches).

    ``m_exh_avg`` receives the mean exhaust flow per valve over the run.

    Returns
    -------
    k_buf : int
        The ring-buffer index after the run.
    m_supply_kg : float
        Mass drawn from the supply during the run, kg.
    """
    nv = u_v.shape[0]
    Vdot = np.zeros(p.shape[0])
    work = np.zeros((2, p.shape[0]))
    m_used = 0.0
    for i in range(nv):
        m_exh_avg[i] = 0.0
    n_buf = delay_buf.shape[1]
    for _ in range(n_sub):
        k_buf = (k_buf + 1) % n_buf
        m_used += dt * pneumatic_substep(dt, u_v, spool, delay_buf, k_buf, n_delay, p, V,
                                         Vdot, p_sup, sup_scale, C_leak_s, C_leak_e,
                                         leak_mult, valve_ch, pp, m_leak_out, m_exh_out,
                                         work)
        for i in range(nv):
            m_exh_avg[i] += m_exh_out[i]
    if n_sub > 0:
        for i in range(nv):
            m_exh_avg[i] /= n_sub
    return k_buf, m_used
