"""Tests of the Appendix B kinematics and the force maps of eqs. (11) and (41)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.laws import kinematics as kin
from control.laws.position import RBF_CENTRES_M
from control.params import geometry as geo

IN = 0.0254
G = geo.DEFAULT_ARM.packed()
QMIN = geo.JOINT_MIN_RAD
QMAX = geo.JOINT_MAX_RAD


def _random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return QMIN + (QMAX - QMIN) * rng.random((n, 4))


def _rz(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# Appendix B, eq. (30), typed in from the paper for ua = 11 in and v = 6 in (inches).
PAPER_POINTS_IN = {
    "q1": (0.0, 0.0, 0.0),
    "q2": (-3.91, 0.0, 0.0),
    "q3": (-3.91, 1.4, -9.0),
    "q4": (-3.91, 12.4, -9.0),
    "q5": (0.09, 13.95, -12.375),
    "q5b": (-0.016, 12.25, -12.375),
    "cyl1_base": (-2.125, -12.9, 0.0),
    "cyl2_base": (-5.351, -20.75, 0.0),
    "cyl3_base": (-6.474, 1.4, -7.5),
    "cyl4_base": (-6.574, -6.8, -14.2),
    "cyl1_rod": (-2.15, 0.0, 0.0),
    "cyl2_rod": (-5.377, 1.467, 0.0),
    "cyl3_rod": (-6.474, 12.051, -9.0),
    "cyl4_rod": (-6.29, 14.454, -13.692),
}


# --------------------------------------------------------------------------------------
# Home configuration
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(PAPER_POINTS_IN))
def test_home_reproduces_appendix_b_points(name: str) -> None:
    pts = kin.scene_points(np.zeros(4), G)
    np.testing.assert_allclose(pts[name], np.array(PAPER_POINTS_IN[name]) * IN, atol=1e-12)


def test_home_points_follow_ua_and_v() -> None:
    # ua = 13 in, v = 4 in: q4 = (-3.91, 1.4 + 13, -4 - 3), qc4r = (-6.29, 3.454 + 13, -11.692).
    g = geo.arm_geometry(ua_m=13 * IN, v_m=4 * IN).packed()
    pts = kin.scene_points(np.zeros(4), g)
    np.testing.assert_allclose(pts["q4"], np.array([-3.91, 14.4, -7.0]) * IN, atol=1e-12)
    np.testing.assert_allclose(pts["cyl4_rod"], np.array([-6.29, 16.454, -11.692]) * IN)
    np.testing.assert_allclose(pts["q5b"], np.array([-0.016, 14.25, -10.375]) * IN)


def test_home_axes_are_eq_32() -> None:
    w = G[geo.G_ROW["w1"] : geo.G_ROW["w5b"] + 1]
    expected = np.array([[0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 1]])
    np.testing.assert_array_equal(w, expected)


def test_home_hand_is_q5_plus_hand_offset_and_bodies_sit_at_their_points() -> None:
    x = kin.forward_kinematics(np.zeros(4), G)
    q_arm = (np.array(PAPER_POINTS_IN["q5"]) + np.array(geo.HAND_IN)) * IN  # eq. (30)
    np.testing.assert_allclose(x[:3], q_arm, atol=1e-12)
    assert x[3] == 0.0
    T = kin.link_transforms(np.zeros(4), G)
    origins = [PAPER_POINTS_IN[k] for k in ("q1", "q2", "q3", "q4")]
    for b in range(4):
        np.testing.assert_allclose(T[b, :3, :3], np.eye(3), atol=1e-15)
        np.testing.assert_allclose(T[b, :3, 3], np.array(origins[b]) * IN, atol=1e-12)
    np.testing.assert_allclose(T[4, :3, 3], q_arm, atol=1e-12)
    np.testing.assert_allclose(T[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (5, 1)))


def test_home_pose_is_singular_and_theta2_zero_is_singular_everywhere() -> None:
    # docs/kinematics.md: with theta_2 = 0 link 1 is parallel to the elbow axes and the
    # x (sideways) and theta_z rows of J_e become dependent, for any theta_1.
    for q in (np.zeros(4), np.array([0.4, 0.0, -0.3, 0.2]), np.array([-0.7, 0.0, 0.5, -0.8])):
        sv = np.linalg.svd(kin.task_jacobian(q, G), compute_uv=False)
        assert sv[-1] < 1e-12 * sv[0]
    sv = np.linalg.svd(kin.task_jacobian(geo.Q_WORK, G), compute_uv=False)
    assert sv[-1] > 1e-2 * sv[0]


# --------------------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------------------


def test_theta1_turns_everything_about_the_vertical_through_the_shoulder() -> None:
    x0 = kin.forward_kinematics(np.zeros(4), G)
    for t in (-0.7, 0.3, 1.1):
        x = kin.forward_kinematics(np.array([t, 0.0, 0.0, 0.0]), G)
        np.testing.assert_allclose(x[:3], _rz(t) @ x0[:3], atol=1e-14)
        assert x[3] == pytest.approx(t)


def test_theta3_swings_the_arm_about_axis_3_with_the_hand_level() -> None:
    q3 = np.array(PAPER_POINTS_IN["q3"]) * IN
    x0 = kin.forward_kinematics(np.zeros(4), G)
    for t in (-0.9, 0.4):
        q = np.array([0.0, 0.0, t, 0.0])
        x = kin.forward_kinematics(q, G)
        np.testing.assert_allclose(x[:3], q3 + _rx(t) @ (x0[:3] - q3), atol=1e-14)
        T = kin.link_transforms(q, G)
        np.testing.assert_allclose(T[2, :3, :3], _rx(t), atol=1e-15)
        np.testing.assert_allclose(T[4, :3, :3], np.eye(3), atol=1e-15)


def test_hand_body_turns_only_about_z_by_theta1_plus_theta2() -> None:
    rng = np.random.default_rng(1)
    for q in _random_q(rng, 20):
        T = kin.link_transforms(q, G)
        np.testing.assert_allclose(T[4, :3, :3], _rz(q[0] + q[1]), atol=1e-14)
        # the forearm pitches by theta_3 + theta_4 in the arm plane
        np.testing.assert_allclose(T[3, :3, :3], _rz(q[0] + q[1]) @ _rx(q[2] + q[3]), atol=1e-14)


def test_each_cylinder_length_depends_on_its_own_joint_only() -> None:
    # cylinder k spans joint k: the base on the body before it, the rod on the body after.
    rng = np.random.default_rng(2)
    for q in _random_q(rng, 20):
        J_c = kin.cylinder_jacobian(q, G)
        np.testing.assert_allclose(J_c - np.diag(np.diag(J_c)), 0.0, atol=1e-15)
        # cylinder 1: ground point to a point on link 1, by hand
        rod = _rz(q[0]) @ (np.array(PAPER_POINTS_IN["cyl1_rod"]) * IN)
        l1 = np.linalg.norm(rod - np.array(PAPER_POINTS_IN["cyl1_base"]) * IN)
        assert kin.cylinder_lengths(q, G)[0] == pytest.approx(l1, rel=1e-14)


# --------------------------------------------------------------------------------------
# Jacobians against finite differences
# --------------------------------------------------------------------------------------


def _central(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        cols.append((np.asarray(fun(q + e)) - np.asarray(fun(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_J_e_and_J_c_equal_central_differences() -> None:
    rng = np.random.default_rng(3)
    for q in rng.uniform(-2.0, 2.0, (25, 4)):  # well beyond the limits too
        x, J_e, lengths, J_c = kin.arm_kinematics(q, G)
        np.testing.assert_allclose(J_e, _central(lambda z: kin.forward_kinematics(z, G), q),
                                   atol=1e-8)  # fmt: skip
        np.testing.assert_allclose(J_c, _central(lambda z: kin.cylinder_lengths(z, G), q),
                                   atol=1e-8)  # fmt: skip
        np.testing.assert_array_equal(x, kin.forward_kinematics(q, G))
        np.testing.assert_array_equal(lengths, kin.cylinder_lengths(q, G))


def _skew_inv(W: np.ndarray) -> np.ndarray:
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def test_body_jacobians_equal_differences_of_link_transforms() -> None:
    rng = np.random.default_rng(4)
    h = 1e-6
    for q in rng.uniform(-1.5, 1.5, (15, 4)):
        J = kin.body_jacobians(q, G)
        T = kin.link_transforms(q, G)
        assert J.shape == (kin.N_BODIES, 6, 4)
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            Tp, Tm = kin.link_transforms(q + e, G), kin.link_transforms(q - e, G)
            for b in range(kin.N_BODIES):
                dR = (Tp[b, :3, :3] - Tm[b, :3, :3]) / (2 * h)
                omega = _skew_inv(dR @ T[b, :3, :3].T)  # omega^ = R_dot R^T
                np.testing.assert_allclose(J[b, :3, j], omega, atol=1e-8)
                v = (Tp[b, :3, 3] - Tm[b, :3, 3]) / (2 * h)
                np.testing.assert_allclose(J[b, 3:, j], v, atol=1e-8)


def test_point_jacobian_equals_differences_of_the_moved_point() -> None:
    rng = np.random.default_rng(5)
    for q in _random_q(rng, 10):
        for body in range(kin.N_BODIES):
            p_body = rng.uniform(-0.2, 0.2, 3)

            def world(z, body=body, p_body=p_body):
                T = kin.link_transforms(z, G)[body]
                return T[:3, :3] @ p_body + T[:3, 3]

            np.testing.assert_allclose(
                kin.point_jacobian(q, G, body, p_body), _central(world, q), atol=1e-8
            )
    np.testing.assert_array_equal(kin.point_jacobian(geo.Q_WORK, G, -1, np.ones(3)), 0.0)


def test_J_e_rows_are_the_hand_point_jacobian_and_the_hand_yaw_rate() -> None:
    rng = np.random.default_rng(6)
    for q in _random_q(rng, 10):
        J_e = kin.task_jacobian(q, G)
        Jb = kin.body_jacobians(q, G)
        np.testing.assert_allclose(J_e[:3], Jb[4, 3:], atol=1e-14)  # hand body origin
        np.testing.assert_allclose(J_e[3], Jb[4, 2], atol=1e-14)  # omega_z of the hand
        np.testing.assert_allclose(Jb[4, :2], 0.0, atol=1e-14)  # level: no tilt rate


# --------------------------------------------------------------------------------------
# Eqs. (11) and (41)
# --------------------------------------------------------------------------------------

_q_st = st.tuples(*[st.floats(float(a), float(b)) for a, b in zip(QMIN, QMAX, strict=True)])
_v4 = st.tuples(*[st.floats(-100.0, 100.0) for _ in range(4)])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(q=_q_st, F_r=_v4, qd=_v4)
def test_virtual_work_of_eq_11(q, F_r, qd) -> None:
    q, F_r, qd = np.array(q), np.array(F_r), np.array(qd) * 0.01
    _, J_e, _, J_c = kin.arm_kinematics(q, G)
    f = kin.cylinder_forces(J_e, J_c, F_r)
    work_task = F_r @ (J_e @ qd)
    work_cyl = f @ (J_c @ qd)
    assert work_cyl == pytest.approx(work_task, rel=1e-9, abs=1e-9)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(q=_q_st, F_r=_v4)
def test_eqs_11_and_41_are_inverses(q, F_r) -> None:
    q, F_r = np.array(q), np.array(F_r)
    _, J_e, _, J_c = kin.arm_kinematics(q, G)
    f = kin.cylinder_forces(J_e, J_c, F_r)
    np.testing.assert_allclose(kin.task_forces(J_e, J_c, f), F_r, rtol=1e-9, atol=1e-9)
    # and against an independent dense solve of eq. (11)
    np.testing.assert_allclose(f, np.linalg.solve(J_c.T, J_e.T @ F_r), rtol=1e-9, atol=1e-9)


def test_rates_map_task_to_joint_and_cylinder_rates() -> None:
    rng = np.random.default_rng(7)
    for q in _random_q(rng, 10):
        qd = rng.normal(size=4)
        _, J_e, _, J_c = kin.arm_kinematics(q, G)
        np.testing.assert_allclose(kin.joint_rates(J_e, J_e @ qd), qd, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(kin.cylinder_rates(J_e, J_c, J_e @ qd), J_c @ qd,
                                   rtol=1e-9, atol=1e-12)  # fmt: skip


def test_solve_flags_a_singular_matrix_with_nan() -> None:
    assert np.isnan(kin.solve(np.zeros((4, 4)), np.ones(4))).all()
    A = np.array([[0.0, 2.0], [3.0, 1.0]])  # needs pivoting
    np.testing.assert_allclose(kin.solve(A, np.array([4.0, 5.0])), [1.0, 2.0])


# --------------------------------------------------------------------------------------
# Inverse kinematics and the workspace
# --------------------------------------------------------------------------------------


def test_inverse_kinematics_round_trips() -> None:
    rng = np.random.default_rng(8)
    for q_true in _random_q(rng, 40):
        x = kin.forward_kinematics(q_true, G)
        q0 = np.clip(q_true + rng.normal(scale=0.3, size=4), QMIN, QMAX)
        q, ok = kin.inverse_kinematics(x, G, q0)
        assert ok
        np.testing.assert_allclose(kin.forward_kinematics(q, G), x, atol=1e-9)
        assert np.all(q >= QMIN) and np.all(q <= QMAX)


def test_inverse_kinematics_reports_failure_for_an_unreachable_target() -> None:
    q, ok = kin.inverse_kinematics(np.array([3.0, 3.0, 3.0, 0.0]), G)
    assert not ok
    assert np.all(q >= QMIN) and np.all(q <= QMAX)


def test_working_posture_is_the_grid_centre() -> None:
    x = kin.forward_kinematics(geo.Q_WORK, G)
    np.testing.assert_allclose(x[:3], geo.RBF_GRID_CENTRE_M, atol=1e-12)
    assert x[3] == pytest.approx(geo.THETA_Z_WORK_RAD, abs=1e-12)
    assert np.all(geo.Q_WORK > QMIN) and np.all(geo.Q_WORK < QMAX)


def test_cylinders_span_the_joint_limits_with_margin() -> None:
    # l_k depends on theta_k alone and is monotonic between the limits, so the limits'
    # lengths bound it; sample the box anyway.
    rng = np.random.default_rng(9)
    Q = np.vstack([_random_q(rng, 400), QMIN, QMAX])
    L = np.array([kin.cylinder_lengths(q, G) for q in Q])
    for k, c in enumerate(geo.CYLINDERS):
        assert L[:, k].min() >= c.l_retracted_m + 0.005
        assert L[:, k].max() <= c.l_extended_m - 0.005
        assert c.l_retracted_m >= c.stroke_m + 0.05  # room for the barrel and the rod end


def test_rbf_grid_is_reachable_within_limits_stroke_and_condition_bounds() -> None:
    centres = RBF_CENTRES_M
    reached = 0
    for p in centres:
        q, score = kin.reach_posture(p, G, geo.Q_WORK)
        if score > 1.0:
            continue
        x, J_e, lengths, J_c = kin.arm_kinematics(q, G)
        np.testing.assert_allclose(x[:3], p, atol=1e-8)
        assert np.all(q >= QMIN) and np.all(q <= QMAX)
        assert np.linalg.cond(J_e) <= geo.COND_JE_MAX
        assert np.linalg.cond(J_c) <= geo.COND_JC_MAX
        for k, c in enumerate(geo.CYLINDERS):
            assert c.l_retracted_m <= lengths[k] <= c.l_extended_m
        reached += 1
    # The whole 70 x 40 x 20 cm grid is not reachable (docs/kinematics.md): check the
    # documented fraction, and that the 2 x 3 x 3 block of centres around the grid centre
    # is (the map in docs/kinematics.md shows which ones are not).
    assert reached / len(centres) >= geo.RBF_REACHABLE_FRACTION
    inner = np.all(np.abs(centres - geo.RBF_GRID_CENTRE_M) <= [0.051, 0.11, 0.11], axis=1)
    assert inner.sum() == 18
    for p in centres[inner]:
        assert kin.reach_posture(p, G, geo.Q_WORK)[1] <= 1.0


def test_holding_the_sizing_load_needs_at_most_350_kpa_gauge() -> None:
    r = kin.workspace_report(G)
    ok = r["reachable"]
    assert ok.mean() >= geo.RBF_REACHABLE_FRACTION
    assert r["p_hold_gauge_pa"][ok].max() <= 350e3
    # vertical axes 1 and 2 carry no weight
    np.testing.assert_allclose(r["f_hold"][:, :2], 0.0, atol=1e-9)


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


def test_dead_volume_and_bench_cylinder_volumes() -> None:
    tube = math.pi * 0.002**2 * 1.5  # 4 mm bore, 1.5 m
    assert pytest.approx(5e-6 + tube) == geo.V_DEAD_M3
    v_a, v_b = geo.BENCH_CYLINDER.chamber_volumes_m3(
        geo.BENCH_CYLINDER.l_retracted_m + geo.BENCH_ROD_EXTENSION_M
    )
    assert v_a == pytest.approx(157e-6)
    assert v_b == pytest.approx(182e-6)
    assert geo.BENCH_CYLINDER.area_a_m2 == pytest.approx(math.pi * 0.0254**2)
    c = geo.CYLINDERS[2]
    v_a0, v_b0 = c.chamber_volumes_m3(c.l_retracted_m)
    v_a1, v_b1 = c.chamber_volumes_m3(c.l_extended_m)
    assert v_a0 == pytest.approx(c.v_dead_a_m3) and v_b1 == pytest.approx(c.v_dead_b_m3)
    assert v_a1 - v_a0 == pytest.approx(math.pi / 4 * 0.063**2 * 0.080)
    assert v_b0 - v_b1 == pytest.approx(math.pi / 4 * (0.063**2 - 0.020**2) * 0.080)
    packed = geo.pack_cylinders(geo.CYLINDERS)
    assert packed.shape == (4, 6) and packed.dtype == np.float64


def test_sensor_calibration_constants() -> None:
    # 300 degrees span the 10 V range: +/-150 deg reach 0 and 10 V.
    assert geo.POT_V0 + geo.POT_V_PER_RAD * math.radians(150.0) == pytest.approx(10.0)
    assert geo.ADC_LSB_V == pytest.approx(10.0 / 65536)
    assert 0.174 * geo.ACCEL_ALPHA_M_S2_PER_V == pytest.approx(9.80665)


def test_rbf_centres_form_the_appendix_a_grid() -> None:
    c = RBF_CENTRES_M
    assert c.shape == (120, 3)
    np.testing.assert_allclose(c.mean(axis=0), geo.RBF_GRID_CENTRE_M, atol=1e-12)
    np.testing.assert_allclose(np.ptp(c, axis=0), [0.7, 0.4, 0.2], atol=1e-12)
    # z fastest, then y, then x
    np.testing.assert_allclose(c[1] - c[0], [0.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(c[3] - c[0], [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(c[15] - c[0], [0.1, 0.0, 0.0], atol=1e-12)


def test_packed_geometry_is_readonly_float64_c_contiguous() -> None:
    g = geo.DEFAULT_ARM.packed()
    assert g.shape == (21, 3) and g.dtype == np.float64 and g.flags.c_contiguous
    assert not g.flags.writeable
    np.testing.assert_allclose(g[geo.G_ROW["hand"]], np.array(geo.HAND_IN) * IN)
