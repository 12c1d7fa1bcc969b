"""Pneu-WREX kinematics (Appendix B) and the force maps of eqs. (11) and (41).

Product-of-exponentials forward kinematics (Murray, Li and Sastry 1994, ch. 3) from the
home points and axes of Appendix B (:mod:`control.params.geometry`). The reading of
Appendix B, the frames and the sign conventions are in ``docs/kinematics.md``; in short:

- Actuated joint coordinates ``q = [theta_1, theta_2, theta_3, theta_4]``, rad, each a
  rotation about its Appendix B axis relative to the previous link (right-hand rule
  about omega_k as printed in eq. 32). Cylinder ``k`` spans joint ``k``: its base sits on
  the body before the joint (ground for cylinder 1), its rod end on the body after it.
- Passive joints: the forearm parallelogram holds the hand body level, which we write
  as a passive rotation of ``-(theta_3 + theta_4)`` about an axis parallel to omega_4
  through q5; the vertical swivels 5 and 5b are held at zero (``theta_5 = theta_5b = 0``),
  so the hand body turns only about z, by ``theta_z = theta_1 + theta_2``.
- Task coordinates ``x = [x, y, z, theta_z]``: the hand point ``q_arm`` (eq. 30) in the
  shoulder frame, m, and the hand body's rotation about z, rad.

Moving rigid bodies (index, name, frame origin at home; every body frame is parallel to
the shoulder frame at home)::

    0  link1      the link after axis 1 (carries axis 2)        origin q1
    1  link2      the shoulder block after axis 2 (axis 3)      origin q2
    2  upper_arm  the upper-arm bar after axis 3 (axis 4)       origin q3
    3  forearm    the forearm bar after axis 4 (q5b, q5)        origin q4
    4  hand       the level cuff-and-grip block on q5           origin q5

Cylinder ends: cylinder 1 base on ground, rod on link1; cylinder 2 base on link1, rod
on link2; cylinder 3 base on link2, rod on upper_arm; cylinder 4 base on upper_arm, rod
on forearm.

Hot functions are compiled with numba (``@njit(cache=True)``) and take the packed
geometry ``g = ArmGeometry.packed()`` (a float64 ``(21, 3)`` array). Run
``python -m control.laws.kinematics`` for the workspace report of ``docs/kinematics.md``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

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
    "inverse_kinematics",
    "joint_rates",
    "link_transforms",
    "point_jacobian",
    "scene_points",
    "solve",
    "task_forces",
    "task_jacobian",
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
# Home-frame origin of each body: its joint point (row of g).
_BODY_ORIGIN_ROW = (0, 1, 2, 3, 4)
# Number of twists acting on body b: bodies 0..3 see joints 1..b+1; the hand also sees
# the passive parallelogram twist (index 4).
_N_TWISTS = (1, 2, 3, 4, 5)


# --------------------------------------------------------------------------------------
# Small numba helpers
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _rot(w, th):
    """Rodrigues: rotation by ``th`` about the unit vector ``w`` (3x3)."""
    c = math.cos(th)
    s = math.sin(th)
    v = 1.0 - c
    x, y, z = w[0], w[1], w[2]
    R = np.empty((3, 3))
    R[0, 0] = c + x * x * v
    R[0, 1] = x * y * v - z * s
    R[0, 2] = x * z * v + y * s
    R[1, 0] = y * x * v + z * s
    R[1, 1] = c + y * y * v
    R[1, 2] = y * z * v - x * s
    R[2, 0] = z * x * v - y * s
    R[2, 1] = z * y * v + x * s
    R[2, 2] = c + z * z * v
    return R


@numba.njit(cache=True)
def _twist_exp(w, p, th, out):
    """exp(xi th) for a revolute twist of axis ``w`` through ``p``: out = [R, (I - R) p]."""
    R = _rot(w, th)
    for i in range(3):
        for j in range(3):
            out[i, j] = R[i, j]
        out[i, 3] = p[i] - (R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2])
        out[3, i] = 0.0
    out[3, 3] = 1.0


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _apply(T, p, out):
    """out = T p for a point p (3,)."""
    for i in range(3):
        out[i] = T[i, 0] * p[0] + T[i, 1] * p[1] + T[i, 2] * p[2] + T[i, 3]


@numba.njit(cache=True)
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
    E = np.empty((5, 4, 4))
    ws = np.empty((5, 3))
    ps = np.empty((5, 3))
    tmp = np.empty((4, 4))
    th = np.empty(5)
    th[0] = q[0]
    th[1] = q[1]
    th[2] = q[2]
    th[3] = q[3]
    # Forearm parallelogram: the hand body counter-rotates about an axis parallel to
    # omega_4 through q5, so it stays level (Appendix B prints no such axis; it is the
    # parallelogram's distal pivot, see docs/kinematics.md).
    th[4] = -(q[2] + q[3])
    for k in range(5):
        if k < 4:
            w_home = g[_W0 + k]
            p_home = g[_Q0 + k]
        else:
            w_home = g[_W0 + 3]
            p_home = g[_Q0 + 4]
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
    C = np.zeros((5, 4))
    for k in range(4):
        C[k, k] = 1.0
    C[4, 2] = -1.0
    C[4, 3] = -1.0
    return E, ws, ps, C


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _body_point(E, body, p_home, out):
    """Current position of a point whose home position is ``p_home``, fixed to ``body``."""
    if body < 0:
        for i in range(3):
            out[i] = p_home[i]
    else:
        _apply(E[body], p_home, out)


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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
    x = np.empty(4)
    J_e = np.zeros((4, 4))
    hand_home = np.empty(3)
    for i in range(3):
        hand_home[i] = g[_Q0 + 4, i] + g[_HAND, i]  # q_arm = q5 + hand (eq. 30)
    p = np.empty(3)
    _apply(E[4], hand_home, p)
    Jp = np.empty((3, 4))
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
    l = np.empty(4)  # noqa: E741 (the paper's symbol)
    J_c = np.zeros((4, 4))
    pb = np.empty(3)
    pr = np.empty(3)
    Jb = np.empty((3, 4))
    Jr = np.empty((3, 4))
    d = np.empty(3)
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


@numba.njit(cache=True)
def forward_kinematics(q, g):
    """Appendix B: task coordinates ``x = [x, y, z, theta_z]`` of the hand (m, rad)."""
    return arm_kinematics(q, g)[0]


@numba.njit(cache=True)
def task_jacobian(q, g):
    """Appendix B: end-effector Jacobian ``J_e = dx/dq``, (4, 4)."""
    return arm_kinematics(q, g)[1]


@numba.njit(cache=True)
def cylinder_lengths(q, g):
    """Appendix B: pivot-to-pivot cylinder lengths ``l(q)``, m, (4,)."""
    return arm_kinematics(q, g)[2]


@numba.njit(cache=True)
def cylinder_jacobian(q, g):
    """Appendix B: cylinder Jacobian ``J_c = dl/dq``, m/rad, (4, 4)."""
    return arm_kinematics(q, g)[3]


@numba.njit(cache=True)
def link_transforms(q, g):
    """Appendix B: world poses of the moving bodies, (5, 4, 4).

    ``T[b]`` maps body-b coordinates to the shoulder frame; body frames are parallel to
    the shoulder frame at home and sit at the origins listed in the module docstring.
    """
    E, _, _, _ = _poe(q, g)
    T = np.empty((N_BODIES, 4, 4))
    o = np.empty(3)
    for b in range(N_BODIES):
        for i in range(4):
            for j in range(4):
                T[b, i, j] = E[b, i, j]
        _apply(E[b], g[_BODY_ORIGIN_ROW[b]], o)
        for i in range(3):
            T[b, i, 3] = o[i]
    return T


@numba.njit(cache=True)
def body_jacobians(q, g):
    """Appendix B: velocity Jacobians of every body w.r.t. the actuated q, (5, 6, 4).

    Rows 0-2: angular velocity of the body (shoulder frame), rad/s per rad/s. Rows 3-5:
    linear velocity of the body frame's origin (shoulder frame), m/s per rad/s. Passive
    couplings (the forearm parallelogram) are included.
    """
    E, ws, ps, C = _poe(q, g)
    J = np.zeros((N_BODIES, 6, 4))
    o = np.empty(3)
    Jp = np.empty((3, 4))
    for b in range(N_BODIES):
        for k in range(_N_TWISTS[b]):
            for j in range(4):
                c = C[k, j]
                if c != 0.0:
                    for i in range(3):
                        J[b, i, j] += ws[k, i] * c
        _apply(E[b], g[_BODY_ORIGIN_ROW[b]], o)
        _point_jac(ws, ps, C, b, o, Jp)
        for i in range(3):
            for j in range(4):
                J[b, 3 + i, j] = Jp[i, j]
    return J


@numba.njit(cache=True)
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
    for i in range(3):
        p_home[i] = g[_BODY_ORIGIN_ROW[body], i] + p_body_m[i]
    p = np.empty(3)
    _apply(E[body], p_home, p)
    _point_jac(ws, ps, C, body, p, out)
    return out


# --------------------------------------------------------------------------------------
# Force and velocity maps
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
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
    return solve(J_c.T.copy(), J_e.T @ F_r)


@numba.njit(cache=True)
def task_forces(J_e, J_c, f):
    """Eq. (41): task forces from cylinder forces, ``F_r = J_e^-T J_c^T f``."""
    return solve(J_e.T.copy(), J_c.T @ f)


@numba.njit(cache=True)
def joint_rates(J_e, xd):
    """Joint rates from task rates, ``q_dot = J_e^-1 x_dot`` (rad/s)."""
    return solve(J_e, xd)


@numba.njit(cache=True)
def cylinder_rates(J_e, J_c, xd):
    """Cylinder rates from task rates, ``l_dot = J_c J_e^-1 x_dot`` (m/s)."""
    return J_c @ solve(J_e, xd)


# --------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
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


# --------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------


def scene_points(q: np.ndarray, g: np.ndarray) -> dict[str, np.ndarray]:
    """Named current points of the mechanism for drawing (shoulder frame, m).

    Keys: ``shoulder`` (origin), ``q1 .. q5, q5b`` (points on the joint axes),
    ``elbow`` (q4, the orthosis elbow axis), ``cuff`` (q5b, forearm cuff swivel),
    ``wrist`` (q5, the hand block's pivot), ``hand`` (q_arm, the grip), ``accel3`` (the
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
