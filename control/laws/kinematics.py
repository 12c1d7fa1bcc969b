"""Pneu-WREX kinematics (Appendix B) and the force maps of eqs. (11) and (41).

Product-of-exponentials forward kinematics (Murray, Li and Sastry 1994, ch. 3) from the
home points and axes of Appendix B (:mod:`control.params.geometry`). The reading of
Appendix B, the frames and the sign conventions are in ``docs/kinematics.md``; in short:

- Actuated joint coordinates ``q = [theta_1, theta_2, theta_3, theta_4]``, rad, each a
  rotation about its Appendix B axis relative to the previous link (right-hand rule
  about omega_k as printed in eq. 32). Cylinder ``k`` spans joint ``k``: its base sits on
  the body before the joint (ground for cylinder 1), its rod end on the body after it.
- Passive joints: the hand point q_arm = q5 + hand (eq. 30) rides on the forearm bar,
  and the forearm parallelogram holds the hand body level. We write that as a passive
  rotation of ``-(theta_3 + theta_4)`` about an axis parallel to omega_4 through q_arm
  (the parallelogram's distal pivot, which Appendix B does not print); the vertical
  swivels 5 and 5b are held at zero (``theta_5 = theta_5b = 0``), so the hand body
  turns only about z, by ``theta_z = theta_1 + theta_2``.
- Task coordinates ``x = [x, y, z, theta_z]``: the hand point q_arm in the shoulder
  frame, m, and the hand body's rotation about z, rad.

Moving rigid bodies (index, name, frame origin at home; every body frame is parallel to
the shoulder frame at home)::

    0  link1      the link after axis 1 (carries axis 2)         origin q1
    1  link2      the shoulder block after axis 2 (axis 3)       origin q2
    2  upper_arm  the upper-arm bar after axis 3 (axis 4)        origin q3
    3  forearm    the forearm bar after axis 4 (q5b, q5, grip)   origin q4
    4  hand       the level cuff-and-grip block, accelerometers  origin q_arm

Cylinder ends: cylinder 1 base on ground, rod on link1; cylinder 2 base on link1, rod
on link2; cylinder 3 base on link2, rod on upper_arm; cylinder 4 base on upper_arm, rod
on forearm.

Hot functions are compiled with numba (``@njit(cache=True, error_model="numpy")``:
division by zero gives inf or NaN as in NumPy instead of raising, which keeps the
checks out of hot loops) and take the packed geometry ``g = ArmGeometry.packed()``
(a float64 ``(21, 3)`` array). Run ``python -m control.laws.kinematics`` for the
workspace report of ``docs/kinematics.md``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from control.laws.position import RBF_CENTRES_M
from control.params import geometry as geo

__all__ = [
    "BODY_NAMES",
    "CYL_BASE_BODY",
    "CYL_ROD_BODY",
    "N_BODIES",
    "arm_kinematics",
    "body_jacobians",
    "cylinder_forces",
    "cylinder_jacobian",
    "cylinder_lengths",
    "cylinder_rates",
    "forward_kinematics",
    "holding_forces",
    "inverse_kinematics",
    "joint_rates",
    "link_transforms",
    "plot_arm",
    "point_jacobian",
    "reach_posture",
    "scene_points",
    "solve",
    "task_forces",
    "task_jacobian",
    "workspace_report",
]

#: Names of the moving bodies, in the order of :func:`link_transforms`.
BODY_NAMES = ("link1", "link2", "upper_arm", "forearm", "hand")
N_BODIES = 5
#: Body carrying each cylinder's base point (-1: ground) and rod point.
CYL_BASE_BODY = (-1, 0, 1, 2)
CYL_ROD_BODY = (0, 1, 2, 3)

# Row indices of the packed geometry (control.params.geometry.G_ROW).
_Q0 = 0  # q1..q5b: rows 0..5
_W0 = 6  # w1..w5b: rows 6..11
_CB0 = 12  # qc1b..qc4b
_CR0 = 16  # qc1r..qc4r
_HAND = 20
# Number of twists acting on body b: bodies 0..3 see joints 1..b+1; the hand also sees
# the passive parallelogram twist (index 4).
_N_TWISTS = (1, 2, 3, 4, 5)


# --------------------------------------------------------------------------------------
# Small numba helpers
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _rot(w, th, R):
    """Rodrigues: rotation by ``th`` about the unit vector ``w``, into ``R[:3, :3]``."""
    c = math.cos(th)
    s = math.sin(th)
    v = 1.0 - c
    x, y, z = w[0], w[1], w[2]
    R[0, 0] = c + x * x * v
    R[0, 1] = x * y * v - z * s
    R[0, 2] = x * z * v + y * s
    R[1, 0] = y * x * v + z * s
    R[1, 1] = c + y * y * v
    R[1, 2] = y * z * v - x * s
    R[2, 0] = z * x * v - y * s
    R[2, 1] = z * y * v + x * s
    R[2, 2] = c + z * z * v


@numba.njit(cache=True, error_model="numpy")
def _twist_exp(w, p, th, out):
    """exp(xi th) for a revolute twist of axis ``w`` through ``p``: out = [R, (I - R) p]."""
    _rot(w, th, out)
    for i in range(3):
        out[i, 3] = p[i] - (out[i, 0] * p[0] + out[i, 1] * p[1] + out[i, 2] * p[2])
        out[3, i] = 0.0
    out[3, 3] = 1.0


@numba.njit(cache=True, error_model="numpy")
def _mul4(A, B, out):
    """out = A B for homogeneous 4x4 transforms (out must not alias A or B)."""
    for i in range(3):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
        out[i, 3] += A[i, 3]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@numba.njit(cache=True, error_model="numpy")
def _apply(T, p, out):
    """out = T p for a point p (3,)."""
    for i in range(3):
        out[i] = T[i, 0] * p[0] + T[i, 1] * p[1] + T[i, 2] * p[2] + T[i, 3]


@numba.njit(cache=True, error_model="numpy")
def _poe(q, g):
    """Product of exponentials of every body, and the spatial twists acting on them.

    Returns
    -------
    E : (5, 4, 4)
        ``E[b] = exp(xi_1 th_1) ... `` up to body b, the transform that carries a point
        fixed to body b from its home position to its current one.
    ws, ps : (5, 3)
        Current direction and a current point of each of the five twists (joints 1-4 and
        the passive parallelogram twist).
    C : (5, 4)
        Rate of each twist per actuated joint rate: rows 0-3 the identity, row 4
        ``[0, 0, -1, -1]`` (passive: -(theta_3 + theta_4)).
    """
    # One allocation, carved into views (an allocation costs as much as a twist here).
    buf = np.empty(80 + 15 + 15 + 20 + 16 + 5 + 3)
    E = buf[0:80].reshape((5, 4, 4))
    ws = buf[80:95].reshape((5, 3))
    ps = buf[95:110].reshape((5, 3))
    C = buf[110:130].reshape((5, 4))
    tmp = buf[130:146].reshape((4, 4))
    th = buf[146:151]
    hand_home = buf[151:154]
    th[0] = q[0]
    th[1] = q[1]
    th[2] = q[2]
    th[3] = q[3]
    # Forearm parallelogram: the hand body counter-rotates about an axis parallel to
    # omega_4 through the hand point q_arm, so it stays level (Appendix B prints no such
    # axis; it is the parallelogram's distal pivot, see docs/kinematics.md).
    th[4] = -(q[2] + q[3])
    for i in range(3):
        hand_home[i] = g[_Q0 + 4, i] + g[_HAND, i]  # q_arm = q5 + hand (eq. 30)
    for k in range(5):
        if k < 4:
            w_home = g[_W0 + k]
            p_home = g[_Q0 + k]
        else:
            w_home = g[_W0 + 3]
            p_home = hand_home
        if k == 0:
            for i in range(3):
                ws[k, i] = w_home[i]
                ps[k, i] = p_home[i]
            _twist_exp(w_home, p_home, th[k], E[0])
        else:
            P = E[k - 1]
            for i in range(3):
                ws[k, i] = P[i, 0] * w_home[0] + P[i, 1] * w_home[1] + P[i, 2] * w_home[2]
            _apply(P, p_home, ps[k])
            _twist_exp(w_home, p_home, th[k], tmp)
            _mul4(P, tmp, E[k])
    C[:] = 0.0
    for k in range(4):
        C[k, k] = 1.0
    C[4, 2] = -1.0
    C[4, 3] = -1.0
    return E, ws, ps, C


@numba.njit(cache=True, error_model="numpy")
def _point_jac(ws, ps, C, body, p, out):
    """Linear-velocity Jacobian (3, 4) of the current point ``p`` fixed to ``body``."""
    for i in range(3):
        for j in range(4):
            out[i, j] = 0.0
    if body < 0:
        return
    for k in range(_N_TWISTS[body]):
        r0 = p[0] - ps[k, 0]
        r1 = p[1] - ps[k, 1]
        r2 = p[2] - ps[k, 2]
        v0 = ws[k, 1] * r2 - ws[k, 2] * r1
        v1 = ws[k, 2] * r0 - ws[k, 0] * r2
        v2 = ws[k, 0] * r1 - ws[k, 1] * r0
        for j in range(4):
            c = C[k, j]
            if c != 0.0:
                out[0, j] += v0 * c
                out[1, j] += v1 * c
                out[2, j] += v2 * c


@numba.njit(cache=True, error_model="numpy")
def _origin_home(g, body, out):
    """Home position of a body frame's origin: q1..q4 for bodies 0-3, q_arm for the hand."""
    for i in range(3):
        out[i] = g[_Q0 + body, i] if body < 4 else g[_Q0 + 4, i] + g[_HAND, i]


@numba.njit(cache=True, error_model="numpy")
def _body_point(E, body, p_home, out):
    """Current position of a point whose home position is ``p_home``, fixed to ``body``."""
    if body < 0:
        for i in range(3):
            out[i] = p_home[i]
    else:
        _apply(E[body], p_home, out)


@numba.njit(cache=True, error_model="numpy")
def solve(A, b):
    """Solve ``A x = b`` for a small square ``A`` by Gaussian elimination with pivoting.

    Parameters
    ----------
    A : (n, n) float64
    b : (n,) float64

    Returns
    -------
    x : (n,) float64
        NaN everywhere if ``A`` is singular to working precision.
    """
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for c in range(n):
        piv = c
        big = abs(M[c, c])
        for r in range(c + 1, n):
            if abs(M[r, c]) > big:
                big = abs(M[r, c])
                piv = r
        if big == 0.0:
            x[:] = np.nan
            return x
        if piv != c:
            for j in range(n):
                t = M[c, j]
                M[c, j] = M[piv, j]
                M[piv, j] = t
            t = x[c]
            x[c] = x[piv]
            x[piv] = t
        inv = 1.0 / M[c, c]
        for r in range(c + 1, n):
            f = M[r, c] * inv
            if f != 0.0:
                for j in range(c, n):
                    M[r, j] -= f * M[c, j]
                x[r] -= f * x[c]
    for c in range(n - 1, -1, -1):
        s = x[c]
        for j in range(c + 1, n):
            s -= M[c, j] * x[j]
        x[c] = s / M[c, c]
    return x


# --------------------------------------------------------------------------------------
# Forward kinematics, Jacobians
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def arm_kinematics(q, g):
    """Appendix B: task pose, J_e, cylinder lengths and J_c in one pass (hot path).

    Parameters
    ----------
    q : (4,) float64
        Actuated joint angles ``[theta_1 .. theta_4]``, rad.
    g : (21, 3) float64
        Packed geometry, :meth:`control.params.geometry.ArmGeometry.packed`.

    Returns
    -------
    x : (4,) float64
        ``[x, y, z, theta_z]`` of the hand, m and rad.
    J_e : (4, 4) float64
        ``dx/dq``.
    l : (4,) float64
        Pivot-to-pivot cylinder lengths, m.
    J_c : (4, 4) float64
        ``dl/dq``, m/rad.
    """
    E, ws, ps, C = _poe(q, g)
    # The outputs and the scratch share one allocation (views into it).
    buf = np.empty(40 + 3 + 3 + 12 + 3 + 3 + 12 + 12 + 3)
    x = buf[0:4]
    J_e = buf[4:20].reshape((4, 4))
    l = buf[20:24]  # noqa: E741 (the paper's symbol)
    J_c = buf[24:40].reshape((4, 4))
    hand_home = buf[40:43]
    p = buf[43:46]
    Jp = buf[46:58].reshape((3, 4))
    pb = buf[58:61]
    pr = buf[61:64]
    Jb = buf[64:76].reshape((3, 4))
    Jr = buf[76:88].reshape((3, 4))
    d = buf[88:91]
    J_e[:] = 0.0
    for i in range(3):
        hand_home[i] = g[_Q0 + 4, i] + g[_HAND, i]  # q_arm = q5 + hand (eq. 30)
    _apply(E[4], hand_home, p)
    _point_jac(ws, ps, C, 4, p, Jp)
    for i in range(3):
        x[i] = p[i]
        for j in range(4):
            J_e[i, j] = Jp[i, j]
    # theta_z: rotation of the hand body about z; the hand's angular velocity about z is
    # sum_k (omega_k . z) * rate_k over its five twists.
    x[3] = q[0] + q[1]
    for k in range(5):
        for j in range(4):
            J_e[3, j] += ws[k, 2] * C[k, j]
    for k in range(4):
        _body_point(E, CYL_BASE_BODY[k], g[_CB0 + k], pb)
        _body_point(E, CYL_ROD_BODY[k], g[_CR0 + k], pr)
        for i in range(3):
            d[i] = pr[i] - pb[i]
        lk = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        l[k] = lk
        _point_jac(ws, ps, C, CYL_BASE_BODY[k], pb, Jb)
        _point_jac(ws, ps, C, CYL_ROD_BODY[k], pr, Jr)
        for j in range(4):
            s = 0.0
            for i in range(3):
                s += d[i] * (Jr[i, j] - Jb[i, j])
            J_c[k, j] = s / lk
    return x, J_e, l, J_c


@numba.njit(cache=True, error_model="numpy")
def forward_kinematics(q, g):
    """Appendix B: task coordinates ``x = [x, y, z, theta_z]`` of the hand (m, rad)."""
    return arm_kinematics(q, g)[0]


@numba.njit(cache=True, error_model="numpy")
def task_jacobian(q, g):
    """Appendix B: end-effector Jacobian ``J_e = dx/dq``, (4, 4)."""
    return arm_kinematics(q, g)[1]


@numba.njit(cache=True, error_model="numpy")
def cylinder_lengths(q, g):
    """Appendix B: pivot-to-pivot cylinder lengths ``l(q)``, m, (4,)."""
    return arm_kinematics(q, g)[2]


@numba.njit(cache=True, error_model="numpy")
def cylinder_jacobian(q, g):
    """Appendix B: cylinder Jacobian ``J_c = dl/dq``, m/rad, (4, 4)."""
    return arm_kinematics(q, g)[3]


@numba.njit(cache=True, error_model="numpy")
def link_transforms(q, g):
    """Appendix B: world poses of the moving bodies, (5, 4, 4).

    ``T[b]`` maps body-b coordinates to the shoulder frame; body frames are parallel to
    the shoulder frame at home and sit at the origins listed in the module docstring.
    """
    E, _, _, _ = _poe(q, g)
    T = np.empty((N_BODIES, 4, 4))
    o = np.empty(3)
    oh = np.empty(3)
    for b in range(N_BODIES):
        for i in range(4):
            for j in range(4):
                T[b, i, j] = E[b, i, j]
        _origin_home(g, b, oh)
        _apply(E[b], oh, o)
        for i in range(3):
            T[b, i, 3] = o[i]
    return T


@numba.njit(cache=True, error_model="numpy")
def body_jacobians(q, g):
    """Appendix B: velocity Jacobians of every body w.r.t. the actuated q, (5, 6, 4).

    Rows 0-2: angular velocity of the body (shoulder frame), rad/s per rad/s. Rows 3-5:
    linear velocity of the body frame's origin (shoulder frame), m/s per rad/s. Passive
    couplings (the forearm parallelogram) are included.
    """
    E, ws, ps, C = _poe(q, g)
    J = np.zeros((N_BODIES, 6, 4))
    o = np.empty(3)
    oh = np.empty(3)
    Jp = np.empty((3, 4))
    for b in range(N_BODIES):
        for k in range(_N_TWISTS[b]):
            for j in range(4):
                c = C[k, j]
                if c != 0.0:
                    for i in range(3):
                        J[b, i, j] += ws[k, i] * c
        _origin_home(g, b, oh)
        _apply(E[b], oh, o)
        _point_jac(ws, ps, C, b, o, Jp)
        for i in range(3):
            for j in range(4):
                J[b, 3 + i, j] = Jp[i, j]
    return J


@numba.njit(cache=True, error_model="numpy")
def point_jacobian(q, g, body, p_body_m):
    """Appendix B: linear-velocity Jacobian (3, 4) of a point fixed to a body.

    Parameters
    ----------
    q : (4,) float64
        Actuated joint angles, rad.
    g : (21, 3) float64
        Packed geometry.
    body : int
        Body index (0-4, see the module docstring); -1 (ground) gives zeros.
    p_body_m : (3,) float64
        The point in the body's frame, m.
    """
    out = np.zeros((3, 4))
    if body < 0:
        return out
    E, ws, ps, C = _poe(q, g)
    # The point's home position: body frame origin + offset (frames are parallel to the
    # shoulder frame at home).
    p_home = np.empty(3)
    _origin_home(g, body, p_home)
    for i in range(3):
        p_home[i] += p_body_m[i]
    p = np.empty(3)
    _apply(E[body], p_home, p)
    _point_jac(ws, ps, C, body, p, out)
    return out


# --------------------------------------------------------------------------------------
# Force and velocity maps
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _matvec(A, x):
    """``A x`` for a small matrix (a loop: BLAS costs more than the arithmetic here)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out


@numba.njit(cache=True, error_model="numpy")
def cylinder_forces(J_e, J_c, F_r):
    """Eq. (11): cylinder forces from task forces, ``f = J_c^-T J_e^T F_r``.

    Parameters
    ----------
    J_e, J_c : (4, 4) float64
        Task and cylinder Jacobians at the current q.
    F_r : (4,) float64
        Task force ``[F_x, F_y, F_z, tau_z]`` at the hand, N and N m.

    Returns
    -------
    f : (4,) float64
        Cylinder forces, N, positive extending (so ``f . l_dot = F_r . x_dot``).
    """
    return solve(J_c.T, _matvec(J_e.T, F_r))


@numba.njit(cache=True, error_model="numpy")
def task_forces(J_e, J_c, f):
    """Eq. (41): task forces from cylinder forces, ``F_r = J_e^-T J_c^T f``."""
    return solve(J_e.T, _matvec(J_c.T, f))


@numba.njit(cache=True, error_model="numpy")
def joint_rates(J_e, xd):
    """Appendix B velocity map (section 2.3): joint rates ``q_dot = J_e^-1 x_dot``, rad/s."""
    return solve(J_e, xd)


@numba.njit(cache=True, error_model="numpy")
def cylinder_rates(J_e, J_c, xd):
    """Appendix B velocity map (section 2.3): cylinder rates ``l_dot = J_c J_e^-1 x_dot``, m/s."""
    return _matvec(J_c, solve(J_e, xd))


# --------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _ik(x_des, g, q0, q_min, q_max, tol, max_iter, damping):
    q = q0.copy()
    lam = damping
    x, J, _, _ = arm_kinematics(q, g)
    e = x_des - x
    err = math.sqrt(np.sum(e * e))
    for _ in range(max_iter):
        if err < tol:
            return q, True
        # Damped Newton (Levenberg-Marquardt): (J^T J + lam I) dq = J^T e.
        A = J.T @ J
        for i in range(4):
            A[i, i] += lam
        dq = solve(A, J.T @ e)
        q_new = np.minimum(np.maximum(q + dq, q_min), q_max)
        x_new, J_new, _, _ = arm_kinematics(q_new, g)
        e_new = x_des - x_new
        err_new = math.sqrt(np.sum(e_new * e_new))
        if err_new < err:
            q, J, e, err = q_new, J_new, e_new, err_new
            lam = max(lam * 0.1, 1e-12)
        else:
            lam = lam * 10.0
            if lam > 1e6:
                break
    return q, err < tol


def inverse_kinematics(
    x_des: np.ndarray,
    g: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    q_min: np.ndarray | None = None,
    q_max: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
    damping: float = 1e-6,
) -> tuple[np.ndarray, bool]:
    """Appendix B inverted: joint angles that put the hand at ``x_des``.

    Damped Newton (Levenberg-Marquardt) on ``x(q) = x_des`` with the iterate clipped to
    the joint limits.

    Parameters
    ----------
    x_des : (4,)
        Target ``[x, y, z, theta_z]``, m and rad.
    g : (21, 3)
        Packed geometry.
    q0 : (4,), optional
        Start, default :data:`control.params.geometry.Q_WORK`.
    q_min, q_max : (4,), optional
        Joint limits, default ``JOINT_MIN_RAD`` / ``JOINT_MAX_RAD``; pass +/- inf to lift.
    tol
        Stop when ``|x(q) - x_des| < tol`` (mixed m and rad).
    max_iter
        Iteration cap.
    damping
        Initial Levenberg-Marquardt damping.

    Returns
    -------
    q : (4,) ndarray
        The last iterate.
    converged : bool
        Whether the tolerance was met within the limits.
    """
    f8 = np.float64
    q0 = geo.Q_WORK if q0 is None else q0
    q_min = geo.JOINT_MIN_RAD if q_min is None else q_min
    q_max = geo.JOINT_MAX_RAD if q_max is None else q_max
    q, ok = _ik(
        np.ascontiguousarray(x_des, dtype=f8),
        np.ascontiguousarray(g, dtype=f8),
        np.ascontiguousarray(q0, dtype=f8),
        np.ascontiguousarray(q_min, dtype=f8),
        np.ascontiguousarray(q_max, dtype=f8),
        float(tol),
        int(max_iter),
        float(damping),
    )
    return q, bool(ok)


@numba.njit(cache=True, error_model="numpy")
def _cond(A):
    sv = np.linalg.svd(A)[1]
    return sv[0] / sv[-1] if sv[-1] > 0.0 else np.inf


@numba.njit(cache=True, error_model="numpy")
def _reach(p_des, g, q0, q_min, q_max, n_scan, cond_je_max, cond_jc_max):
    best_q = q0.copy()
    best = np.inf
    tz_lo = q_min[0] + q_min[1]
    tz_hi = q_max[0] + q_max[1]
    x_des = np.empty(4)
    for i in range(3):
        x_des[i] = p_des[i]
    for n in range(n_scan):
        x_des[3] = tz_lo + (tz_hi - tz_lo) * n / (n_scan - 1)
        q, ok = _ik(x_des, g, q0, q_min, q_max, 1e-10, 60, 1e-6)
        if not ok:
            continue
        _, J_e, _, J_c = arm_kinematics(q, g)
        score = max(_cond(J_e) / cond_je_max, _cond(J_c) / cond_jc_max)
        if score < best:
            best = score
            best_q = q
    return best_q, best


def reach_posture(
    p_des_m: np.ndarray,
    g: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    q_min: np.ndarray | None = None,
    q_max: np.ndarray | None = None,
    n_scan: int = 25,
) -> tuple[np.ndarray, float]:
    """Appendix B inverted for a 3-D hand position, choosing theta_z for conditioning.

    The arm has four joints for a 3-D target, so ``theta_z`` is free. This scans
    ``n_scan`` values of ``theta_z`` across the joint limits, solves
    :func:`inverse_kinematics` for each from ``q0`` and keeps the solution with the best
    score ``max(cond(J_e) / COND_JE_MAX, cond(J_c) / COND_JC_MAX)``. Used to place the
    RBF grid, for scenario targets and by the simulated patient.

    Returns
    -------
    q : (4,) ndarray
        Best posture found (``q0`` if none converged).
    score : float
        Its score; ``<= 1`` means both condition numbers are within their bounds,
        ``inf`` that no theta_z converged within the limits.
    """
    f8 = np.float64
    q0 = geo.Q_WORK if q0 is None else q0
    q_min = geo.JOINT_MIN_RAD if q_min is None else q_min
    q_max = geo.JOINT_MAX_RAD if q_max is None else q_max
    q, score = _reach(
        np.ascontiguousarray(p_des_m, dtype=f8),
        np.ascontiguousarray(g, dtype=f8),
        np.ascontiguousarray(q0, dtype=f8),
        np.ascontiguousarray(q_min, dtype=f8),
        np.ascontiguousarray(q_max, dtype=f8),
        int(n_scan),
        float(geo.COND_JE_MAX),
        float(geo.COND_JC_MAX),
    )
    return q, float(score)


# --------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------


def scene_points(q: np.ndarray, g: np.ndarray) -> dict[str, np.ndarray]:
    """Named current points of the mechanism for drawing (shoulder frame, m).

    Keys: ``shoulder`` (origin), ``q1 .. q5, q5b`` (points on the joint axes),
    ``elbow`` (q4, the orthosis elbow axis), ``cuff`` (q5b, forearm cuff swivel),
    ``wrist`` (q5, the last axis), ``hand`` (q_arm, the grip), ``accel3`` (the
    second accelerometer, ``ACCEL_BASELINE_M`` behind the hand along the hand's own y),
    ``cyl1_base .. cyl4_base`` and ``cyl1_rod .. cyl4_rod``.
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    g = np.ascontiguousarray(g, dtype=np.float64)
    E, _, _, _ = _poe(q, g)

    def at(body: int, p_home: np.ndarray) -> np.ndarray:
        if body < 0:
            return np.array(p_home, dtype=np.float64)
        return E[body, :3, :3] @ p_home + E[body, :3, 3]

    # Body carrying each joint point: q1 on ground (and link1), q2 on link1, q3 on
    # link2, q4 on upper_arm, q5 and q5b on forearm.
    carrier = (-1, 0, 1, 2, 3, 3)
    names = ("q1", "q2", "q3", "q4", "q5", "q5b")
    pts: dict[str, np.ndarray] = {"shoulder": np.zeros(3)}
    for k, name in enumerate(names):
        pts[name] = at(carrier[k], g[_Q0 + k])
    pts["elbow"] = pts["q4"]
    pts["cuff"] = pts["q5b"]
    pts["wrist"] = pts["q5"]
    hand_home = g[_Q0 + 4] + g[_HAND]
    pts["hand"] = at(4, hand_home)
    pts["accel3"] = at(4, hand_home - np.array([0.0, geo.ACCEL_BASELINE_M, 0.0]))
    for k in range(4):
        pts[f"cyl{k + 1}_base"] = at(CYL_BASE_BODY[k], g[_CB0 + k])
        pts[f"cyl{k + 1}_rod"] = at(CYL_ROD_BODY[k], g[_CR0 + k])
    return pts


# --------------------------------------------------------------------------------------
# Workspace report (python -m control.laws.kinematics)
# --------------------------------------------------------------------------------------


def holding_forces(q: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Cylinder forces (N) that hold the sizing load of geometry.SIZING_* still at ``q``.

    Offline sizing aid (not a model of the plant): point masses at mid upper arm (q3 to
    q4), mid forearm (q4 to the hand point) and the hand, plus ``SIZING_HAND_LOAD_N`` at
    the hand; returns ``f`` with ``J_c^T f = tau`` and ``tau`` the joint torques that
    balance gravity.
    """
    from control.params.physical import G_M_S2

    q = np.ascontiguousarray(q, dtype=np.float64)
    pts = scene_points(q, g)
    T = link_transforms(q, g)
    tau = np.zeros(4)
    loads = (
        (2, 0.5 * (pts["q3"] + pts["q4"]), geo.SIZING_UPPER_ARM_KG * G_M_S2),
        (3, 0.5 * (pts["q4"] + pts["hand"]), geo.SIZING_FOREARM_KG * G_M_S2),
        (4, pts["hand"], geo.SIZING_HAND_KG * G_M_S2 + geo.SIZING_HAND_LOAD_N),
    )
    for body, p_world, weight_n in loads:
        p_body = T[body, :3, :3].T @ (p_world - T[body, :3, 3])
        J = point_jacobian(q, g, body, p_body)
        tau += J.T @ np.array([0.0, 0.0, weight_n])  # balance = lift the weight
    _, _, _, J_c = arm_kinematics(q, g)
    return solve(J_c.T.copy(), tau)


def workspace_report(g: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Postures, condition numbers, lengths and holding pressures over the RBF grid.

    Returns a dict of arrays over the 120 centres: ``q`` (4), ``score``, ``cond_je``,
    ``cond_jc``, ``l`` (4), ``f_hold`` (4), ``p_hold_gauge_pa`` (4, gauge pressure of the
    chamber that holds ``f_hold`` with the other chamber vented), ``reachable`` (bool).
    """
    g = geo.DEFAULT_ARM.packed() if g is None else g
    C = RBF_CENTRES_M
    n = C.shape[0]
    out = {
        "q": np.zeros((n, 4)), "score": np.zeros(n), "cond_je": np.zeros(n),
        "cond_jc": np.zeros(n), "l": np.zeros((n, 4)), "f_hold": np.zeros((n, 4)),
        "p_hold_gauge_pa": np.zeros((n, 4)),
    }  # fmt: skip
    a_a = np.array([c.area_a_m2 for c in geo.CYLINDERS])
    a_b = np.array([c.area_b_m2 for c in geo.CYLINDERS])
    for i, p in enumerate(C):
        q, score = reach_posture(p, g, geo.Q_WORK)
        _, J_e, l, J_c = arm_kinematics(q, g)  # noqa: E741 (the paper's symbol)
        f = holding_forces(q, g)
        out["q"][i] = q
        out["score"][i] = score
        out["cond_je"][i] = np.linalg.cond(J_e)
        out["cond_jc"][i] = np.linalg.cond(J_c)
        out["l"][i] = l
        out["f_hold"][i] = f
        out["p_hold_gauge_pa"][i] = np.where(f >= 0.0, f / a_a, -f / a_b)
    out["reachable"] = out["score"] <= 1.0
    return out


def plot_arm(path: str, g: np.ndarray | None = None) -> None:
    """Draw the arm at home and at Q_WORK with the RBF grid (top and side views) to a file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = geo.DEFAULT_ARM.packed() if g is None else g
    r = workspace_report(g)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    chain = ("q1", "q2", "q3", "q4", "q5", "hand")
    for ax, (i, j), title in zip(
        axes,
        ((0, 1), (1, 2)),
        ("top view (x right, y forward)", "side view (y, z up)"),
        strict=True,
    ):
        c = RBF_CENTRES_M
        ok = r["reachable"]
        ax.scatter(c[ok, i], c[ok, j], s=8, c="tab:green", label="RBF centre, reachable")
        ax.scatter(c[~ok, i], c[~ok, j], s=8, c="tab:red", marker="x", label="not reachable")
        for q, style, lab in ((np.zeros(4), "--", "home q = 0"), (geo.Q_WORK, "-", "Q_WORK")):
            pts = scene_points(q, g)
            P = np.array([pts[n] for n in chain])
            ax.plot(P[:, i], P[:, j], style, c="k", marker="o", ms=3, label=lab)
            for k in range(4):
                b, e = pts[f"cyl{k + 1}_base"], pts[f"cyl{k + 1}_rod"]
                ax.plot(
                    [b[i], e[i]],
                    [b[j], e[j]],
                    style,
                    c=f"C{k}",
                    lw=2.5,
                    label=f"cylinder {k + 1}" if lab == "Q_WORK" else None,
                )
        ax.plot(0, 0, "k*", ms=10)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _main() -> None:
    import sys

    if len(sys.argv) > 2 and sys.argv[1] == "--plot":
        plot_arm(sys.argv[2])
        return
    g = geo.DEFAULT_ARM.packed()
    r = workspace_report(g)
    ok = r["reachable"]
    print(f"RBF grid: {geo.RBF_GRID_SHAPE} centres, centre {geo.RBF_GRID_CENTRE_M} m")
    print(f"reachable (cond(J_e) <= {geo.COND_JE_MAX}, cond(J_c) <= {geo.COND_JC_MAX},")
    print(f"  inside the joint limits): {ok.sum()} of {ok.size} = {ok.mean():.3f}")
    for key in ("cond_je", "cond_jc"):
        v = r[key][ok]
        print(
            f"{key} over reachable centres: min {v.min():.1f} median {np.median(v):.1f}"
            f" max {v.max():.1f}"
        )
    print("joint   q range over reachable centres (rad)   limits")
    for j in range(4):
        qs = r["q"][ok, j]
        print(
            f"  {j + 1}     [{qs.min():+.3f}, {qs.max():+.3f}]"
            f"                  [{geo.JOINT_MIN_RAD[j]:+.2f}, {geo.JOINT_MAX_RAD[j]:+.2f}]"
        )
    print("cyl  l over reachable (m)   spec [retracted, extended] (m)   stroke used / stroke")
    for k, c in enumerate(geo.CYLINDERS):
        ls = r["l"][ok, k]
        used = ls.max() - ls.min()
        print(
            f"  {k + 1}  [{ls.min():.4f}, {ls.max():.4f}]   [{c.l_retracted_m:.4f},"
            f" {c.l_extended_m:.4f}]   {used * 1e3:.0f} / {c.stroke_m * 1e3:.0f} mm"
        )
    print("cyl  bore/rod (mm)  max |f_hold| (N)  max holding pressure (kPa gauge)")
    for k, c in enumerate(geo.CYLINDERS):
        f = np.abs(r["f_hold"][ok, k]).max()
        p = r["p_hold_gauge_pa"][ok, k].max()
        print(
            f"  {k + 1}   {c.bore_m * 1e3:.0f}/{c.rod_m * 1e3:.0f}         {f:7.1f}"
            f"          {p / 1e3:6.1f}"
        )
    q = np.zeros(4)
    _, J_e, _, J_c = arm_kinematics(q, g)
    print(
        f"home pose q = 0: cond(J_e) = {np.linalg.cond(J_e):.3g} (singular),"
        f" cond(J_c) = {np.linalg.cond(J_c):.2f}"
    )


if __name__ == "__main__":
    _main()
