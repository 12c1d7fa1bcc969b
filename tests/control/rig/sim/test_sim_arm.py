"""The simulated arm: multibody terms, energy, gravity, sensors, seeds and safe state."""

import functools
import itertools

import numpy as np
import pytest

from control.clock import SimClock
from control.laws.kinematics import arm_kinematics, link_transforms
from control.params import geometry as geo
from control.params.physical import P_ATM_PA
from control.rig.base import Command, Rig, RigState
from control.rig.sim import mechanics as mech
from control.rig.sim.params import SimConfig
from control.rig.sim.rig import SimRig

G = 9.80665


@functools.cache
def free_pose() -> tuple[float, ...]:
    """A pose well inside the joint limits and every cylinder's stroke, with J_e well
    conditioned (found on a grid, so it follows the geometry as it evolves)."""
    cfg = SimConfig()
    lo, hi = np.array(cfg.arm.q_min_rad), np.array(cfg.arm.q_max_rad)
    g = geo.arm_geometry().packed()
    l0 = np.array([c.l_retracted_m for c in geo.CYLINDERS])
    stroke = np.array([c.stroke_m for c in geo.CYLINDERS])
    best, best_q = -np.inf, None
    for f in itertools.product(np.linspace(0.2, 0.8, 7), repeat=4):
        q = lo + np.array(f) * (hi - lo)
        _, J_e, l_m, _ = arm_kinematics(q, g)
        s = l_m - l0
        margin = min(s.min(), (stroke - s).min())
        if np.linalg.cond(J_e) < 200 and margin > best:
            best, best_q = margin, q
    assert best_q is not None and best > 0.01, "no free pose: check the geometry"
    return tuple(best_q)


def make(overrides=None, seed=0, q=None):
    clock = SimClock()
    o = {"arm": {"q0_rad": list(q if q is not None else free_pose())}}
    for k, v in (overrides or {}).items():
        o.setdefault(k, {}).update(v)
    rig = SimRig(clock, SimConfig.from_overrides(o), seed)
    rig.configure()
    rig.activate()
    return clock, rig


def run(clock, rig, seconds):
    out = []
    for _ in range(round(seconds / 1e-3)):
        clock.sleep_until(clock.now() + 1e-3)
        out.append(rig.read())
    return out


def hold_pressures(rig, q):
    """Chamber pressures whose cylinder forces balance gravity at q (no chamber < 2.5 bar)."""
    _, _, _, J_c = arm_kinematics(np.asarray(q), rig._g)
    tau_g = rig._L_tg[0]
    f = np.linalg.solve(J_c.T, -tau_g)
    cyl = rig._cyl
    a_A, a_B, a_rod = cyl[:, 0], cyl[:, 1], cyl[:, 6]
    pA = np.full(4, 2.5e5)
    pB = (pA * a_A - P_ATM_PA * a_rod - f) / a_B
    low = pB < 2.5e5
    pB[low] = 2.5e5
    pA[low] = (f[low] + pB[low] * a_B[low] + P_ATM_PA * a_rod[low]) / a_A[low]
    p = np.empty(8)
    p[0::2], p[1::2] = pA, pB
    return p


def closed_valves(clock, rig):
    rig.write(Command(1, np.full(8, 5.0)))
    rig.advance(0.05)  # spools travel to centre, the tube delay passes


def test_is_a_rig_with_the_arm_channels():
    _clock, rig = make()
    assert isinstance(rig, Rig)
    assert rig.info.kind == "arm" and rig.info.n_cylinders == 4 and rig.info.n_chambers == 8
    r = rig.read()
    assert r.pot_v.shape == (4,) and r.accel_v.shape == (4,) and r.p_chamber_pa.shape == (8,)
    assert np.isnan(r.force_n) and np.isnan(r.flow_slpm)


def test_mass_matrix_matches_kinetic_energy_of_the_bodies():
    """1/2 qd^T M qd against body velocities differentiated from link_transforms."""
    _clock, rig = make()
    q = np.array(free_pose())
    qd = np.array([0.3, -0.5, 0.7, 0.4])
    M = np.zeros((4, 4))
    mech.dynamics_terms(q, rig._g, rig._body_m, rig._body_c, rig._body_I,
                        rig.patient.arm_mass_kg, 0.1, G, M, np.zeros(4), np.zeros((3, 3, 4)),
                        np.zeros((3, 3)))
    eps = 1e-6
    Tp, Tm = link_transforms(q + eps * qd, rig._g), link_transforms(q - eps * qd, rig._g)
    ke = 0.0
    for b in range(5):
        c = np.append(rig._body_c[b], 1.0)
        v = (Tp[b] @ c - Tm[b] @ c)[:3] / (2 * eps)
        W = (Tp[b][:3, :3] @ Tm[b][:3, :3].T - np.eye(3)) / (2 * eps)  # ~ [omega]_x
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        ke += 0.5 * rig._body_m[b] * v @ v + 0.5 * rig._body_I[b] * w @ w
    v_h = (Tp[4][:3, 3] - Tm[4][:3, 3]) / (2 * eps)  # the hand body's origin: the hand point
    ke += 0.5 * rig.patient.arm_mass_kg * v_h @ v_h
    assert 0.5 * qd @ M @ qd == pytest.approx(ke, rel=1e-6)
    assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)


def test_gravity_torque_is_minus_the_gradient_of_the_potential():
    _clock, rig = make()
    q = np.array(free_pose())
    m_h = rig.patient.arm_mass_kg

    def potential(qq):
        T = link_transforms(qq, rig._g)
        V = sum(rig._body_m[b] * G * (T[b] @ np.append(rig._body_c[b], 1.0))[2]
                for b in range(5))
        return V + m_h * G * T[4][2, 3]

    tg = np.zeros(4)
    mech.dynamics_terms(q, rig._g, rig._body_m, rig._body_c, rig._body_I, m_h, 0.1, G,
                        np.zeros((4, 4)), tg, np.zeros((3, 3, 4)), np.zeros((3, 3)))
    h = 1e-6
    grad = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(4)]
    assert tg == pytest.approx(-np.array(grad), abs=1e-6)
    assert tg[0] == pytest.approx(0.0, abs=1e-9)  # axes 1 and 2 are vertical
    assert tg[1] == pytest.approx(0.0, abs=1e-9)


def test_relaxed_arm_with_vented_chambers_sinks_under_gravity():
    clock, rig = make()
    z0 = rig.true_state()["x"][2]
    run(clock, rig, 0.3)  # valves at 0 V: chambers open to the exhaust
    s = rig.true_state()
    assert s["x"][2] < z0 - 0.01
    assert np.all(s["spool"] == -1.0)  # every chamber open to the exhaust


def _energy_run(friction: bool, leak: bool, supply_kpa: float, seconds: float = 0.5):
    f = {"cylinder": {"coulomb_n": 2.0 if friction else 0.0,
                      "viscous_n_s_m": 20.0 if friction else 0.0},
         "arm": {"joint_viscous_n_m_s": 0.05 if friction else 0.0},
         "rig": {"leak_scale": 1.0 if leak else 0.0, "supply_kpa": supply_kpa}}
    clock, rig = make(f)
    closed_valves(clock, rig)
    q = np.array(free_pose())
    rig.set_state(q_rad=q, qd_rad_s=[0.05, -0.05, 0.05, 0.05],
                  p_chamber_pa=hold_pressures(rig, q))
    E0 = rig.energy()["total"]
    dE, ke = [], []
    for _ in range(round(seconds / 1e-3)):
        clock.sleep_until(clock.now() + 1e-3)
        rig.read()
        e = rig.energy()
        dE.append(e["total"] - E0)
        ke.append(e["kinetic"])
    return np.array(dE), max(ke)


def test_energy_is_conserved_without_friction_and_leakage():
    dE, ke_max = _energy_run(friction=False, leak=False, supply_kpa=690.0)
    assert ke_max > 1e-3  # something moves
    assert np.max(np.abs(dE)) < 0.02 * ke_max


def test_friction_and_leakage_take_energy_out():
    dE_free, ke_max = _energy_run(friction=False, leak=False, supply_kpa=690.0)
    # supply at atmosphere: every leakage path drains the chambers
    dE, _ = _energy_run(friction=True, leak=True, supply_kpa=0.0)
    assert dE[-1] < -10 * np.max(np.abs(dE_free))
    assert np.all(np.diff(dE) < 1e-4 * ke_max)  # never gains more than round-off
    dE_fric, _ = _energy_run(friction=True, leak=False, supply_kpa=690.0)
    assert dE_fric[-1] < -5 * np.max(np.abs(dE_free))


def test_sensors_report_the_pose_and_gravity():
    clock, rig = make({"cylinder": {"viscous_n_s_m": 200.0}, "rig": {"leak_scale": 0.0}})
    closed_valves(clock, rig)
    q = np.array(free_pose())
    rig.set_state(q_rad=q, qd_rad_s=np.zeros(4), p_chamber_pa=hold_pressures(rig, q))
    rs = run(clock, rig, 0.2)
    s = rig.true_state()
    assert np.all(np.abs(s["q_dot"]) < 0.05)  # the held arm stays (nearly) still
    pot = np.mean([r.pot_v for r in rs[-50:]], axis=0)
    expected = geo.POT_V0 + geo.POT_V_PER_RAD * s["q"]
    # offset (5 mV, 1 sigma) and gain error (0.5 %, 1 sigma), with room to 4 sigma
    tol = 0.02 + 0.02 * geo.POT_V_PER_RAD * np.abs(s["q"])
    assert np.all(np.abs(pot - expected) < tol)
    acc = np.mean([r.accel_v for r in rs[-50:]], axis=0)
    one_g_v = G / geo.ACCEL_ALPHA_M_S2_PER_V
    assert acc[[0, 1, 3]] == pytest.approx(np.full(3, geo.ACCEL_V0), abs=0.08)
    assert acc[2] == pytest.approx(geo.ACCEL_V0 + one_g_v, abs=0.08 + 0.07 * one_g_v)
    p = np.mean([r.p_chamber_pa for r in rs[-50:]], axis=0)
    assert p == pytest.approx(s["pressures_pa"], abs=6e3)
    assert s["x"] == pytest.approx(arm_kinematics(s["q"], rig._g)[0])


def test_same_seed_same_trace_different_seed_different_noise():
    def trace(seed):
        clock, rig = make(seed=seed)
        rig.write(Command(1, np.array([6.0, 4.0, 5.5, 4.5, 6.5, 3.5, 5.0, 5.0])))
        return np.array([np.r_[r.pot_v, r.accel_v, r.p_chamber_pa] for r in run(clock, rig, 0.1)])

    a, b, c = trace(3), trace(3), trace(4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize(("leak_scale", "tol_pa"), [(0.0, 1e3), (1.0, 5e3)])
def test_safe_state_vents_every_chamber(leak_scale, tol_pa):
    clock, rig = make({"rig": {"leak_scale": leak_scale}})
    rig.write(Command(1, np.full(8, 10.0)))
    run(clock, rig, 0.3)
    assert np.all(rig.true_state()["pressures_pa"] > 4e5)
    rig.safe_state()
    run(clock, rig, 0.03)
    assert np.all(rig.true_state()["spool"] == -1.0)
    run(clock, rig, 1.5)
    # with leakage, the supply's leak into each vented chamber holds a few kPa
    assert np.all(np.abs(rig.true_state()["pressures_pa"] - P_ATM_PA) < tol_pa)
    assert np.all(rig.u_held_v == 0.0)
    rig.deactivate()
    assert rig.state is RigState.INACTIVE
    rig.write(Command(2, np.full(8, 10.0)))  # ignored
    assert np.all(rig.u_held_v == 0.0)


def test_static_support_wrench_holds_a_vented_arm():
    """Pushing the hand with the rig's own static support holds the relaxed arm still."""
    drift = {}
    for hold in (False, True):
        clock, rig = make()
        x0 = rig.true_state()["x"]
        if hold:
            rig.push(rig.patient.static_support_wrench(x0), 10.0)
        run(clock, rig, 0.2)
        drift[hold] = np.linalg.norm(rig.true_state()["x"][:3] - x0[:3])
    assert drift[False] > 0.01
    assert drift[True] < 0.1 * drift[False]


def test_accelerometer_baseline_gives_angular_acceleration_about_z():
    """(a_0 - a_3) / ACCEL_BASELINE_M along the hand's own x axis is theta_z's
    acceleration, as docs/architecture.md has the controller compute it."""
    _clock, rig = make()
    q = np.array(free_pose())
    J = np.zeros((3, 3, 4))
    R = np.zeros((3, 3))
    mech.dynamics_terms(q, rig._g, rig._body_m, rig._body_c, rig._body_I, 0.0,
                        geo.ACCEL_BASELINE_M, G, np.zeros((4, 4)), np.zeros(4), J, R)
    e_x = R[:, 0]
    lhs = e_x @ (J[0] - J[2]) / geo.ACCEL_BASELINE_M  # per unit q_ddot, no q_dot
    _, J_e, _, _ = arm_kinematics(q, rig._g)
    assert lhs == pytest.approx(J_e[3], abs=1e-9)


def test_multirate_mechanics_follow_the_single_rate_solution():
    """One mechanics step per two pneumatic substeps (the default) stays on the path of
    one per substep: the arm falls and swings with chambers filling and venting."""
    traces = {}
    for every in (1, 2):
        clock, rig = make({"integration": {"mech_every": every}})
        rig.write(Command(1, np.array([7.0, 3.0, 6.0, 4.0, 2.0, 8.0, 5.5, 4.5])))
        q, p = [], []
        for _ in range(400):
            clock.sleep_until(clock.now() + 1e-3)
            rig.read()
            st = rig.true_state()
            q.append(st["q"])
            p.append(st["pressures_pa"])
        traces[every] = np.array(q), np.array(p)
    (q1, p1), (q2, p2) = traces[1], traces[2]
    travel = np.ptp(q1, axis=0).max()
    assert travel > 0.05  # the arm really moves
    assert np.abs(q2 - q1).max() < 0.01 * travel
    assert np.abs(p2 - p1).max() < 2e3  # Pa, against swings of hundreds of kPa
    assert np.ptp(p1) > 2e5
