"""Multibody mechanics of the simulated arm, coupled to its eight chambers (numba).

The arm is the five rigid bodies of :mod:`control.laws.kinematics` driven by the four
actuated joints ``q``. Its Lagrangian is

    L(q, q_dot) = 1/2 q_dot^T M(q) q_dot - V(q),
    M(q) = sum_b m_b J_com,b^T J_com,b + I_b J_w,b^T J_w,b + m_h J_h^T J_h,
    V(q) = g (sum_b m_b z_com,b + m_h z_h),

with ``J_com,b = J_v,b + J_w,b x r_b`` from the body Jacobians (``r_b`` the centre of
mass offset, in the world frame), isotropic body inertias ``I_b``, and the patient's arm
as a point mass ``m_h`` at the hand. Generalized forces are ``J_c^T f`` from the
cylinders (``f = p_A a_A - p_B a_B - p_atm a_rod`` less seal friction, plus stroke-end
stops), the patient's force at the hand ``J_h^T F_h``, joint viscosity and joint-limit
stops.

Evaluating the kinematics costs microseconds, far more than one 100 us substep may
spend, so the dynamics are linearized about a configuration ``q_lin`` (with forward
differences of the kinematics' Jacobians) and re-linearized once the arm has moved
``relin_rad`` away from it. Inside a window ``M``, the cylinder lengths, the gravity
torque and the hand Jacobians are Taylor polynomials in ``dq = q - q_lin`` (first
order; second order for ``l`` and ``V`` so that ``J_c = dl/dq`` and
``tau_g = -dV/dq`` hold exactly). The Coriolis and centrifugal terms come from the same
expansion through the momentum form, ``d/dt (M q_dot) = 1/2 q_dot^T dM/dq q_dot + tau``,
so a window conserves its own energy; switching windows changes the model by
``O(relin_rad^2)``.

Integration is symplectic (semi-implicit) Euler in the momentum: ``p = M q_dot``,
``p += h F``, ``q_dot = M^-1 p``, ``q += h q_dot``; the pneumatics follow with the new
velocity (:func:`control.rig.sim.pneumatics.pneumatic_substep`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from control.laws.kinematics import arm_kinematics, body_jacobians, link_transforms
from control.rig.sim.pneumatics import PP_SIZE, pneumatic_substep

__all__ = [
    "MP_COULOMB",
    "MP_CSTOP_C",
    "MP_CSTOP_K",
    "MP_G",
    "MP_JSTOP_C",
    "MP_JSTOP_K",
    "MP_JVISC",
    "MP_P_ATM",
    "MP_RC_W",
    "MP_SIZE",
    "MP_VISC",
    "MP_VSMOOTH",
    "PAT_SIZE",
    "arm_linearize",
    "arm_relinearize",
    "arm_run",
    "arm_tick",
    "cholesky",
    "cholesky_solve",
    "dynamics_terms",
    "views",
]

# Packed mechanical parameters ``mp``.
MP_COULOMB = 0  # cylinder Coulomb friction, N
MP_VISC = 1  # cylinder viscous friction, N s/m
MP_VSMOOTH = 2  # tanh width of the Coulomb term, m/s
MP_CSTOP_K = 3  # stroke-end stop stiffness, N/m
MP_CSTOP_C = 4  # stroke-end stop damping, N s/m
MP_JVISC = 5  # joint viscosity, N m s/rad
MP_JSTOP_K = 6  # joint-limit stiffness, N m/rad
MP_JSTOP_C = 7  # joint-limit damping, N m s/rad
MP_G = 8  # gravity, m/s^2
MP_P_ATM = 9  # atmosphere, Pa
MP_RC_W = 10  # accelerometer RC corner, rad/s
MP_SIZE = 11

# Packed patient force ``pat`` (held over one tick, evaluated every substep):
# F_h = F0 + K (x_t - x_h) + D (xd_t - xd_h) - tone * xd_h, and a moment Mz about z
PAT_F0 = 0  # 0..2
PAT_XT = 3  # 3..5
PAT_XDT = 6  # 6..8
PAT_K = 9
PAT_D = 10
PAT_TONE = 11
PAT_MZ = 12  # a moment about z at the hand (pushes only), N m
PAT_SIZE = 13

# Cylinder columns: a_A, a_B, l_retracted, stroke, V_dead_A, V_dead_B, a_rod.
CY_AA = 0
CY_AB = 1
CY_L0 = 2
CY_STROKE = 3
CY_VDA = 4
CY_VDB = 5
CY_AROD = 6


# Cached like the rest: control/__init__.py keys numba's cache folder by the source of
# the whole package, so an edit to the kinematics cannot leave a stale copy here.
@numba.njit(cache=True, error_model="numpy")
def dynamics_terms(q, g, body_m, body_c, body_I, m_hand, accel_b, grav, M, tg, J, R4):
    """Mass matrix, gravity torque, hand Jacobians and potential energy at ``q``.

    Parameters
    ----------
    q : (4,) float
        Joint angles, rad.
    g : (21, 3) float
        Packed geometry.
    body_m, body_I : (5,) float
        Body masses (kg) and isotropic inertias about the centre of mass (kg m^2).
    body_c : (5, 3) float
        Centre-of-mass offsets in each body's frame, m.
    m_hand : float
        Extra point mass at the hand (the patient's arm), kg.
    accel_b : float
        Offset of accelerometer channel 3 along the hand's own y axis, m.
    grav : float
        Gravity, m/s^2 (along -z).
    M : (4, 4) float
        Output: mass matrix, kg m^2.
    tg : (4,) float
        Output: gravity generalized force, N m.
    J : (3, 3, 4) float
        Output: hand point linear Jacobian, hand angular Jacobian, and the linear
        Jacobian of accelerometer point 3.
    R4 : (3, 3) float
        Output: hand body rotation.

    Returns
    -------
    V_j : float
        Potential energy of gravity, J.
    """
    Jb = body_jacobians(q, g)
    T = link_transforms(q, g)
    for i in range(4):
        tg[i] = 0.0
        for j in range(4):
            M[i, j] = 0.0
    V = 0.0
    Jcom = np.empty((3, 4))
    r = np.empty(3)
    for b in range(Jb.shape[0]):
        for i in range(3):
            r[i] = T[b, i, 0] * body_c[b, 0] + T[b, i, 1] * body_c[b, 1] + T[b, i, 2] * body_c[b, 2]
        for j in range(4):
            wx = Jb[b, 0, j]
            wy = Jb[b, 1, j]
            wz = Jb[b, 2, j]
            Jcom[0, j] = Jb[b, 3, j] + wy * r[2] - wz * r[1]
            Jcom[1, j] = Jb[b, 4, j] + wz * r[0] - wx * r[2]
            Jcom[2, j] = Jb[b, 5, j] + wx * r[1] - wy * r[0]
        m = body_m[b]
        inertia = body_I[b]
        for i in range(4):
            for j in range(4):
                M[i, j] += m * (Jcom[0, i] * Jcom[0, j] + Jcom[1, i] * Jcom[1, j]
                                + Jcom[2, i] * Jcom[2, j])
                M[i, j] += inertia * (Jb[b, 0, i] * Jb[b, 0, j] + Jb[b, 1, i] * Jb[b, 1, j]
                                      + Jb[b, 2, i] * Jb[b, 2, j])
            tg[i] -= m * grav * Jcom[2, i]
        V += m * grav * (T[b, 2, 3] + r[2])
    h = Jb.shape[0] - 1  # the hand body; its origin is the hand point
    for i in range(3):
        for j in range(4):
            J[0, i, j] = Jb[h, 3 + i, j]
            J[1, i, j] = Jb[h, i, j]
        for k in range(3):
            R4[i, k] = T[h, i, k]
    for i in range(4):
        for j in range(4):
            M[i, j] += m_hand * (J[0, 0, i] * J[0, 0, j] + J[0, 1, i] * J[0, 1, j]
                                 + J[0, 2, i] * J[0, 2, j])
        tg[i] -= m_hand * grav * J[0, 2, i]
    V += m_hand * grav * T[h, 2, 3]
    # accelerometer point 3: accel_b along the hand's own y axis
    c0 = accel_b * T[h, 0, 1]
    c1 = accel_b * T[h, 1, 1]
    c2 = accel_b * T[h, 2, 1]
    for j in range(4):
        wx = J[1, 0, j]
        wy = J[1, 1, j]
        wz = J[1, 2, j]
        J[2, 0, j] = J[0, 0, j] + wy * c2 - wz * c1
        J[2, 1, j] = J[0, 1, j] + wz * c0 - wx * c2
        J[2, 2, j] = J[0, 2, j] + wx * c1 - wy * c0
    return V


@numba.njit(cache=True, error_model="numpy")
def arm_linearize(q, g, body_m, body_c, body_I, m_hand, accel_b, grav, eps, L_q, L_M, L_tg,
                  L_J, L_Jc, L_l, L_x, L_R, L_V):
    """Taylor data of the arm's dynamics about ``q`` (forward differences, step ``eps``).

    Outputs (all written in place): ``L_q = q``; ``L_M[0] = M``, ``L_M[1 + k] = dM/dq_k``;
    ``L_tg[0] = tau_g``, ``L_tg[1 + k]`` column ``k`` of the symmetrized
    ``d tau_g / dq``; ``L_J[0]`` and ``L_J[1 + k]`` the hand Jacobians of
    :func:`dynamics_terms` and their derivatives; ``L_Jc[0] = J_c`` and ``L_Jc[1 + k]``
    ``dJ_c/dq_k`` (symmetrized so that ``dJ_c[i, j]/dq_k = dJ_c[i, k]/dq_j``);
    ``L_l`` the cylinder lengths; ``L_x`` the task pose; ``L_R`` the hand rotation;
    ``L_V[0]`` the potential energy.
    """
    M = np.empty((4, 4))
    tg = np.empty(4)
    J = np.empty((3, 3, 4))
    R = np.empty((3, 3))
    V0 = dynamics_terms(q, g, body_m, body_c, body_I, m_hand, accel_b, grav, L_M[0], L_tg[0],
                        L_J[0], L_R)
    L_V[0] = V0
    x, _, l, Jc = arm_kinematics(q, g)  # noqa: E741
    for i in range(4):
        L_q[i] = q[i]
        L_x[i] = x[i]
        L_l[i] = l[i]
        for j in range(4):
            L_Jc[0, i, j] = Jc[i, j]
    dtg = np.empty((4, 4))
    dJc = np.empty((4, 4, 4))
    qe = q.copy()
    for k in range(4):
        qe[k] = q[k] + eps
        dynamics_terms(qe, g, body_m, body_c, body_I, m_hand, accel_b, grav, M, tg, J, R)
        _, _, _, Jce = arm_kinematics(qe, g)
        qe[k] = q[k]
        for i in range(4):
            dtg[i, k] = (tg[i] - L_tg[0, i]) / eps
            for j in range(4):
                L_M[1 + k, i, j] = (M[i, j] - L_M[0, i, j]) / eps
                dJc[k, i, j] = (Jce[i, j] - Jc[i, j]) / eps
        for a in range(3):
            for i in range(3):
                for j in range(4):
                    L_J[1 + k, a, i, j] = (J[a, i, j] - L_J[0, a, i, j]) / eps
    for k in range(4):
        for i in range(4):
            L_tg[1 + k, i] = 0.5 * (dtg[i, k] + dtg[k, i])
            for j in range(4):
                L_Jc[1 + k, i, j] = 0.5 * (dJc[k, i, j] + dJc[j, i, k])
        for i in range(4):
            for j in range(i + 1, 4):
                s = 0.5 * (L_M[1 + k, i, j] + L_M[1 + k, j, i])
                L_M[1 + k, i, j] = s
                L_M[1 + k, j, i] = s


@numba.njit(cache=True, error_model="numpy")
def cholesky(A, Lw):
    """Cholesky factor of a symmetric positive definite ``A`` into ``Lw`` (lower), in place."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= Lw[j, k] * Lw[j, k]
        d = math.sqrt(d)
        Lw[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= Lw[i, k] * Lw[j, k]
            Lw[i, j] = v / d


@numba.njit(cache=True, error_model="numpy")
def cholesky_solve(Lw, b, out):
    """Solve ``L L^T x = b`` with the factor of :func:`cholesky`; ``out`` receives x."""
    n = Lw.shape[0]
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= Lw[i, k] * out[k]
        out[i] = v / Lw[i, i]
    for i in range(n - 1, -1, -1):
        v = out[i]
        for k in range(i + 1, n):
            v -= Lw[k, i] * out[k]
        out[i] = v / Lw[i, i]


@numba.njit(cache=True, error_model="numpy")
def arm_run(n_sub, h, mech_every, u_v, spool, delay_buf, k_buf, n_delay, p, p_sup, sup_scale,
            C_leak_s, C_leak_e, leak_mult, valve_ch, pp, q, qd, pmom, qdd, acc_filt, cyl, mp,
            q_min, q_max, pat, L_q, L_M, L_tg, L_J, L_Jc, L_l, L_x, L_R, m_leak_out, m_exh_out,
            f_out, work, tmp):
    """Integrate the arm and its pneumatics for ``n_sub`` substeps of ``h`` seconds.

    The pneumatics (spools, tube delay, chamber pressures) take every substep; the
    mechanics one step per ``mech_every`` substeps (multirate: the arm's fastest mode,
    the pneumatic spring at a few hundred rad/s, is far slower than the chambers'
    pressure loop and the spools, physics.md).

    State arrays (``spool``, ``delay_buf``, ``p``, ``q``, ``qd``, ``pmom``, ``qdd``,
    ``acc_filt``) are updated in place. The momentum ``pmom = M q_dot`` is the state;
    ``qd`` is reported (``M(q)^-1 pmom``). ``acc_filt`` (4,) holds the RC-filtered
    specific force of the four accelerometer channels (m/s^2), filtered once per call
    (one call per tick);
    ``f_out`` (4,) the last net cylinder forces (pneumatic minus friction, N); ``work``
    (4, n_chambers) and ``tmp`` (at least 108,) are scratch.

    Returns
    -------
    k_buf : int
        Ring-buffer index after the run.
    m_supply_kg : float
        Air drawn from the supply, kg.
    """
    n_buf = delay_buf.shape[1]
    V = work[2]
    Vdot = work[3]
    pw = work[0:2]
    # Temporaries live in the caller's scratch (an allocation costs as much as the
    # arithmetic of a substep here).
    dq = tmp[0:4]
    M = tmp[4:20].reshape((4, 4))
    Jc = tmp[20:36].reshape((4, 4))
    Jh = tmp[36:48].reshape((3, 4))
    tau = tmp[48:52]
    l = tmp[52:56]  # noqa: E741
    s = tmp[56:60]
    sd = tmp[60:64]
    f = tmp[64:68]
    qd_new = tmp[68:72]
    qd_old = tmp[72:76]
    pm = tmp[76:80]
    Lw = tmp[80:96].reshape((4, 4))
    v_h0 = tmp[96:99]
    v_30 = tmp[99:102]
    v_h1 = tmp[102:105]
    v_31 = tmp[105:108]
    for i in range(16):
        tmp[80 + i] = 0.0
    _point_velocities(L_J, L_q, q, qd, v_h0, v_30)
    p_atm = mp[MP_P_ATM]
    grav = mp[MP_G]
    m_used = 0.0
    i_sub = 0
    while i_sub < n_sub:
        # One mechanics step of ``mech_every`` substeps (fewer at the end of the run),
        # then that many pneumatic substeps with its volumes and volume rates.
        k_sub = min(mech_every, n_sub - i_sub)
        hm = k_sub * h
        i_sub += k_sub
        for i in range(4):
            dq[i] = q[i] - L_q[i]
        # --- Taylor model of the window
        for i in range(4):
            for j in range(4):
                mij = L_M[0, i, j]
                cij = L_Jc[0, i, j]
                for k in range(4):
                    mij += L_M[1 + k, i, j] * dq[k]
                    cij += L_Jc[1 + k, i, j] * dq[k]
                M[i, j] = mij
                Jc[i, j] = cij
        cholesky(M, Lw)
        qd_old[:] = qd
        cholesky_solve(Lw, pmom, qd)  # q_dot_n = M(q_n)^-1 p_n
        for i in range(3):
            for j in range(4):
                v = L_J[0, 0, i, j]
                for k in range(4):
                    v += L_J[1 + k, 0, i, j] * dq[k]
                Jh[i, j] = v
        for i in range(4):
            li = L_l[i]
            for j in range(4):
                li += L_Jc[0, i, j] * dq[j]
                for k in range(4):
                    li += 0.5 * dq[k] * L_Jc[1 + k, i, j] * dq[j]
            l[i] = li
            tgi = L_tg[0, i]
            for k in range(4):
                tgi += L_tg[1 + k, i] * dq[k]
            tau[i] = tgi
        # --- cylinders: stroke, forces, chamber volumes
        for c in range(4):
            s[c] = l[c] - cyl[c, CY_L0]
            sdc = 0.0
            for j in range(4):
                sdc += Jc[c, j] * qd[j]
            sd[c] = sdc
            fc = p[2 * c] * cyl[c, CY_AA] - p[2 * c + 1] * cyl[c, CY_AB] - p_atm * cyl[c, CY_AROD]
            fc -= mp[MP_COULOMB] * math.tanh(sdc / mp[MP_VSMOOTH]) + mp[MP_VISC] * sdc
            f_out[c] = fc
            if s[c] < 0.0:
                fc += -mp[MP_CSTOP_K] * s[c] - mp[MP_CSTOP_C] * sdc
            elif s[c] > cyl[c, CY_STROKE]:
                fc += -mp[MP_CSTOP_K] * (s[c] - cyl[c, CY_STROKE]) - mp[MP_CSTOP_C] * sdc
            f[c] = fc
        for j in range(4):
            t = tau[j] - mp[MP_JVISC] * qd[j]
            for c in range(4):
                t += Jc[c, j] * f[c]
            if q[j] < q_min[j]:
                t += mp[MP_JSTOP_K] * (q_min[j] - q[j]) - mp[MP_JSTOP_C] * qd[j]
            elif q[j] > q_max[j]:
                t += mp[MP_JSTOP_K] * (q_max[j] - q[j]) - mp[MP_JSTOP_C] * qd[j]
            tau[j] = t
        # --- the patient's force at the hand
        for i in range(3):
            xh = L_x[i]
            xdh = 0.0
            for j in range(4):
                xh += L_J[0, 0, i, j] * dq[j]
                xdh += Jh[i, j] * qd[j]
            Fi = (pat[PAT_F0 + i] + pat[PAT_K] * (pat[PAT_XT + i] - xh)
                  + pat[PAT_D] * (pat[PAT_XDT + i] - xdh) - pat[PAT_TONE] * xdh)
            for j in range(4):
                tau[j] += Jh[i, j] * Fi
        if pat[PAT_MZ] != 0.0:
            for j in range(4):
                jz = L_J[0, 1, 2, j]
                for k in range(4):
                    jz += L_J[1 + k, 1, 2, j] * dq[k]
                tau[j] += jz * pat[PAT_MZ]
        # --- symplectic Euler in the momentum: p += h (tau + 1/2 qd^T dM/dq qd), then
        # q += h M(q_n)^-1 p_(n+1)
        # The kinetic gradient is taken at q_dot_(n+1) (one fixed-point pass): with it
        # at q_dot_n the scheme is not symplectic and drifts in energy.
        for i in range(4):
            gk = 0.0
            for a in range(4):
                for b in range(4):
                    gk += qd[a] * L_M[1 + i, a, b] * qd[b]
            pm[i] = pmom[i] + hm * (tau[i] + 0.5 * gk)
        cholesky_solve(Lw, pm, qd_new)
        for i in range(4):
            gk = 0.0
            for a in range(4):
                for b in range(4):
                    gk += qd_new[a] * L_M[1 + i, a, b] * qd_new[b]
            pmom[i] += hm * (tau[i] + 0.5 * gk)
        cholesky_solve(Lw, pmom, qd_new)
        for i in range(4):
            qdd[i] = (qd_new[i] - qd_old[i]) / hm
            qd[i] = qd_new[i]
            q[i] += hm * qd_new[i]
        # --- pneumatics with the new velocity
        for c in range(4):
            sdc = 0.0
            for j in range(4):
                sdc += Jc[c, j] * qd[j]
            V[2 * c] = cyl[c, CY_VDA] + cyl[c, CY_AA] * max(s[c], 0.0)
            Vdot[2 * c] = cyl[c, CY_AA] * sdc
            V[2 * c + 1] = cyl[c, CY_VDB] + cyl[c, CY_AB] * max(cyl[c, CY_STROKE] - s[c], 0.0)
            Vdot[2 * c + 1] = -cyl[c, CY_AB] * sdc
        for _ in range(k_sub):
            k_buf = (k_buf + 1) % n_buf
            m_used += h * pneumatic_substep(h, u_v, spool, delay_buf, k_buf, n_delay, p, V,
                                            Vdot, p_sup, sup_scale, C_leak_s, C_leak_e,
                                            leak_mult, valve_ch, pp, m_leak_out, m_exh_out, pw)
    # --- accelerometers: the specific force at the hand and at point 3, averaged over
    # the run (the change of the points' velocities over its duration), then the RC
    # band limit as an exact one-pole step of the run's length. Filtering the run's
    # mean instead of every substep differs only above the RC's band.
    if n_sub > 0:
        _point_velocities(L_J, L_q, q, qd, v_h1, v_31)
        T_run = n_sub * h
        dth = 0.0
        for j in range(4):
            dth += L_J[0, 1, 2, j] * (q[j] - L_q[j])
        cth = math.cos(dth)
        sth = math.sin(dth)
        # the hand's own x and y axes, turned by theta_z's change inside the window
        ex0 = cth * L_R[0, 0] - sth * L_R[1, 0]
        ex1 = sth * L_R[0, 0] + cth * L_R[1, 0]
        ex2 = L_R[2, 0]
        ey0 = cth * L_R[0, 1] - sth * L_R[1, 1]
        ey1 = sth * L_R[0, 1] + cth * L_R[1, 1]
        ey2 = L_R[2, 1]
        ah0 = (v_h1[0] - v_h0[0]) / T_run
        ah1 = (v_h1[1] - v_h0[1]) / T_run
        ah2 = (v_h1[2] - v_h0[2]) / T_run + grav  # senses a - g_vec, g_vec = (0, 0, -g)
        a30 = (v_31[0] - v_30[0]) / T_run
        a31 = (v_31[1] - v_30[1]) / T_run
        a32 = (v_31[2] - v_30[2]) / T_run + grav
        al = 1.0 - math.exp(-T_run * mp[MP_RC_W])
        acc_filt[0] += al * (ex0 * ah0 + ex1 * ah1 + ex2 * ah2 - acc_filt[0])
        acc_filt[1] += al * (ey0 * ah0 + ey1 * ah1 + ey2 * ah2 - acc_filt[1])
        acc_filt[2] += al * (ah2 - acc_filt[2])
        acc_filt[3] += al * (ex0 * a30 + ex1 * a31 + ex2 * a32 - acc_filt[3])
    return k_buf, m_used


@numba.njit(cache=True, error_model="numpy")
def _point_velocities(L_J, L_q, q, qd, v_h, v_3):
    """Velocities of the hand point and accelerometer point 3 from the window's Jacobians."""
    for i in range(3):
        vh = 0.0
        v3 = 0.0
        for j in range(4):
            jh = L_J[0, 0, i, j]
            j3 = L_J[0, 2, i, j]
            for k in range(4):
                dqk = q[k] - L_q[k]
                jh += L_J[1 + k, 0, i, j] * dqk
                j3 += L_J[1 + k, 2, i, j] * dqk
            vh += jh * qd[j]
            v3 += j3 * qd[j]
        v_h[i] = vh
        v_3[i] = v3


# --------------------------------------------------------------------------------------
# Packed buffers: one call per tick with few arguments (numba's per-argument dispatch
# cost is about 0.1 us, so the 36 arrays of arm_run would cost more than the physics).
# --------------------------------------------------------------------------------------


def _layout(parts):
    offsets = {}
    o = 0
    for name, shape in parts:
        size = int(np.prod(shape))
        offsets[name] = (o, shape)
        o += size
    return offsets, o


#: State buffer ``S``: name -> (offset, shape). ``u`` holds the voltages the valves get;
#: ``out`` what the last tick reports: ring index, supply air (kg), largest ``|q - q_lin|``.
S_LAYOUT, S_SIZE = _layout([
    ("q", (4,)), ("qd", (4,)), ("pmom", (4,)), ("qdd", (4,)), ("acc", (4,)), ("f", (4,)),
    ("p", (8,)), ("spool", (8, 2)), ("m_leak", (8,)), ("m_exh", (8,)), ("work", (4, 8)),
    ("u", (8,)), ("out", (3,)), ("tmp", (108,)),
])
#: Linearization buffer ``L``.
L_LAYOUT, L_SIZE = _layout([
    ("q", (4,)), ("M", (5, 4, 4)), ("tg", (5, 4)), ("J", (5, 3, 3, 4)), ("Jc", (5, 4, 4)),
    ("l", (4,)), ("x", (4,)), ("R", (3, 3)), ("V", (1,)),
])
#: Parameter buffer ``P``. ``scal``: substep (s), supply (Pa abs), leakage multiplier,
#: tube delay (substeps), substeps per mechanics step; ``body``: the patient's arm mass at
#: the hand (kg), the offset of accelerometer point 3 (m), gravity (m/s^2), the
#: linearization's difference step (rad).
P_LAYOUT, P_SIZE = _layout([
    ("pp", (PP_SIZE,)), ("mp", (MP_SIZE,)), ("cyl", (4, 7)), ("q_min", (4,)), ("q_max", (4,)),
    ("C_leak_s", (8,)), ("C_leak_e", (8,)), ("sup_scale", (8,)), ("pat", (PAT_SIZE,)),
    ("scal", (5,)), ("g", (21, 3)), ("body_m", (5,)), ("body_c", (5, 3)), ("body_I", (5,)),
    ("body", (4,)),
])

_S = {k: v[0] for k, v in S_LAYOUT.items()}
_L = {k: v[0] for k, v in L_LAYOUT.items()}
_P = {k: v[0] for k, v in P_LAYOUT.items()}
S_Q, S_QD, S_QDD, S_ACC, S_F, S_P = _S["q"], _S["qd"], _S["qdd"], _S["acc"], _S["f"], _S["p"]
S_PMOM, S_U, S_OUT, S_TMP = _S["pmom"], _S["u"], _S["out"], _S["tmp"]
S_SPOOL, S_MLEAK, S_MEXH, S_WORK = _S["spool"], _S["m_leak"], _S["m_exh"], _S["work"]
L_Q, L_M_, L_TG, L_J_ = _L["q"], _L["M"], _L["tg"], _L["J"]
L_JC, L_L, L_X, L_R_, L_V_ = _L["Jc"], _L["l"], _L["x"], _L["R"], _L["V"]
P_PP, P_MP, P_CYL, P_QMIN, P_QMAX = _P["pp"], _P["mp"], _P["cyl"], _P["q_min"], _P["q_max"]
P_CLS, P_CLE, P_SUP, P_PAT = _P["C_leak_s"], _P["C_leak_e"], _P["sup_scale"], _P["pat"]
P_SCAL, P_G, P_BM, P_BC, P_BI, P_BODY = (_P["scal"], _P["g"], _P["body_m"], _P["body_c"],
                                         _P["body_I"], _P["body"])
#: Indices into ``P[P_SCAL:]`` and ``P[P_BODY:]``.
SC_H, SC_P_SUP, SC_LEAK, SC_DELAY, SC_MECH = 0, 1, 2, 3, 4
BD_M_HAND, BD_ACCEL_B, BD_GRAV, BD_EPS = 0, 1, 2, 3

#: The arm's valve i feeds chamber i.
_ARM_VALVE_CH = np.arange(8, dtype=np.int64)


def views(buf: np.ndarray, layout: dict) -> dict[str, np.ndarray]:
    """Named NumPy views into a packed buffer (they share its memory)."""
    return {k: buf[o:o + int(np.prod(shape))].reshape(shape) for k, (o, shape) in
            layout.items()}


@numba.njit(cache=True, error_model="numpy")
def arm_tick(n_sub, S, delay_buf, L, P):
    """:func:`arm_run` for ``n_sub`` substeps on packed buffers (few arguments).

    ``S`` (state), ``L`` (window) and ``P`` (parameters) follow ``S_LAYOUT``,
    ``L_LAYOUT`` and ``P_LAYOUT``; the valves get ``S[u]``. Afterwards ``S[out]`` holds
    the ring-buffer index, the air drawn from the supply (kg) and the largest
    ``|q - q_lin|`` (rad; when to linearize anew).
    """
    k_buf, m_used = arm_run(
        n_sub, P[P_SCAL + SC_H], int(P[P_SCAL + SC_MECH]), S[S_U:S_U + 8],
        S[S_SPOOL:S_SPOOL + 16].reshape((8, 2)),
        delay_buf, int(S[S_OUT]), int(P[P_SCAL + SC_DELAY]), S[S_P:S_P + 8],
        P[P_SCAL + SC_P_SUP], P[P_SUP:P_SUP + 8], P[P_CLS:P_CLS + 8], P[P_CLE:P_CLE + 8],
        P[P_SCAL + SC_LEAK], _ARM_VALVE_CH, P[P_PP:P_PP + PP_SIZE], S[S_Q:S_Q + 4],
        S[S_QD:S_QD + 4], S[S_PMOM:S_PMOM + 4], S[S_QDD:S_QDD + 4], S[S_ACC:S_ACC + 4],
        P[P_CYL:P_CYL + 28].reshape((4, 7)),
        P[P_MP:P_MP + MP_SIZE], P[P_QMIN:P_QMIN + 4], P[P_QMAX:P_QMAX + 4],
        P[P_PAT:P_PAT + PAT_SIZE], L[L_Q:L_Q + 4], L[L_M_:L_M_ + 80].reshape((5, 4, 4)),
        L[L_TG:L_TG + 20].reshape((5, 4)), L[L_J_:L_J_ + 180].reshape((5, 3, 3, 4)),
        L[L_JC:L_JC + 80].reshape((5, 4, 4)), L[L_L:L_L + 4], L[L_X:L_X + 4],
        L[L_R_:L_R_ + 9].reshape((3, 3)), S[S_MLEAK:S_MLEAK + 8], S[S_MEXH:S_MEXH + 8],
        S[S_F:S_F + 4], S[S_WORK:S_WORK + 32].reshape((4, 8)), S[S_TMP:S_TMP + 108])
    dq_max = 0.0
    for i in range(4):
        dq_max = max(dq_max, abs(S[S_Q + i] - L[L_Q + i]))
    S[S_OUT] = k_buf
    S[S_OUT + 1] = m_used
    S[S_OUT + 2] = dq_max


@numba.njit(cache=True, error_model="numpy")
def arm_relinearize(S, L, P, carry_momentum):
    """Linearize the arm anew about ``S[q]`` (:func:`arm_linearize`), keeping q_dot.

    With ``carry_momentum`` the velocity is taken from the old window's momentum,
    ``q_dot = M_old(q)^-1 p`` (the state is ``p``); otherwise ``S[qd]`` is the velocity
    to keep. Then ``p = M_new(q) q_dot``, so the motion is continuous across windows.
    """
    q = S[S_Q:S_Q + 4]
    qd = S[S_QD:S_QD + 4]
    pmom = S[S_PMOM:S_PMOM + 4]
    L_q = L[L_Q:L_Q + 4]
    L_M = L[L_M_:L_M_ + 80].reshape((5, 4, 4))
    tmp = S[S_TMP:S_TMP + 108]
    if carry_momentum:
        M = tmp[4:20].reshape((4, 4))
        Lw = tmp[80:96].reshape((4, 4))
        for i in range(4):
            for j in range(4):
                m = L_M[0, i, j]
                for k in range(4):
                    m += L_M[1 + k, i, j] * (q[k] - L_q[k])
                M[i, j] = m
        cholesky(M, Lw)
        cholesky_solve(Lw, pmom, qd)
    body = P[P_BODY:P_BODY + 4]
    arm_linearize(q.copy(), P[P_G:P_G + 63].reshape((21, 3)), P[P_BM:P_BM + 5],
                  P[P_BC:P_BC + 15].reshape((5, 3)), P[P_BI:P_BI + 5], body[BD_M_HAND],
                  body[BD_ACCEL_B], body[BD_GRAV], body[BD_EPS], L_q, L_M,
                  L[L_TG:L_TG + 20].reshape((5, 4)), L[L_J_:L_J_ + 180].reshape((5, 3, 3, 4)),
                  L[L_JC:L_JC + 80].reshape((5, 4, 4)), L[L_L:L_L + 4], L[L_X:L_X + 4],
                  L[L_R_:L_R_ + 9].reshape((3, 3)), L[L_V_:L_V_ + 1])
    for i in range(4):
        v = 0.0
        for j in range(4):
            v += L_M[0, i, j] * qd[j]
        pmom[i] = v
    S[S_OUT + 2] = 0.0
