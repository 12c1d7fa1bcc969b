"""``SimRig``: the simulated Pneu-WREX arm behind the Rig interface.

Four cylinders, eight chambers and valves, four potentiometers, four accelerometer
channels, nine pressure transducers (eight chambers and the supply), a simulated patient.
Each ``read()`` integrates the plant to ``clock.now()`` with the voltages held since the
last ``write()`` and samples the sensors (``docs/architecture.md``, "Sensor channels").
"""

from __future__ import annotations

import math

import numpy as np

from control.clock import Clock
from control.laws.kinematics import arm_kinematics, body_jacobians, link_transforms
from control.params import geometry as geo
from control.params.physical import IN_TO_M
from control.rig.base import SAFE_VOLTAGE_V, Reading, RigInfo
from control.rig.sim import mechanics as mech
from control.rig.sim.lifecycle import SimRigBase, leak_conductances
from control.rig.sim.params import SimConfig
from control.rig.sim.patient import Patient
from control.rig.sim.pneumatics import pack_pneumatic_params
from control.rig.sim.sensors import AccelSensors, ArmSensors, PotSensors, PressureSensors

__all__ = ["ARM_SIM_INFO", "SimRig"]

ARM_SIM_INFO = RigInfo("arm", n_cylinders=4, n_chambers=8, n_joints=4, n_accel=4, name="sim")

#: Forward-difference step of the linearization, rad.
_EPS_RAD = 1e-6


class SimRig(SimRigBase):
    """The simulated arm.

    Parameters
    ----------
    clock
        Time source.
    config
        Plant parameters (defaults when ``None``).
    seed
        Seed of every random draw (leakage spread, sensor errors, noise, tremor).

    Notes
    -----
    Sim-only extras: :meth:`true_state`, :attr:`patient`, :meth:`push`,
    :meth:`set_leak_scale`, :meth:`set_supply`, :meth:`set_state`, :meth:`energy`, :meth:`advance`.
    """

    def __init__(self, clock: Clock, config: SimConfig | None = None, seed: int = 0) -> None:
        super().__init__(clock, config, seed, ARM_SIM_INFO)
        cfg = self.config
        # Packed buffers for the compiled tick; the attributes below are views into them.
        self._S = np.zeros(mech.S_SIZE)
        self._Lb = np.zeros(mech.L_SIZE)
        self._P = np.zeros(mech.P_SIZE)
        sv = mech.views(self._S, mech.S_LAYOUT)
        lv = mech.views(self._Lb, mech.L_LAYOUT)
        pv = mech.views(self._P, mech.P_LAYOUT)
        pc, ac = cfg.patient, cfg.arm
        self.geometry = geo.arm_geometry(pc.upper_arm_in * IN_TO_M,
                                         pc.shoulder_offset_in * IN_TO_M,
                                         np.asarray(ac.hand_in) * IN_TO_M)
        self._g = pv["g"]
        self._g[:] = self.geometry.packed()
        # bodies: masses, inertias, centre-of-mass offsets along each link
        self._body_m, self._body_I, self._body_c = pv["body_m"], pv["body_I"], pv["body_c"]
        self._body_m[:] = ac.link_mass_kg
        self._body_I[:] = ac.link_inertia_kg_m2
        q_pts = self.geometry.q
        origins = [q_pts[0], q_pts[1], q_pts[2], q_pts[3], self.geometry.q_arm_m]
        nexts = [q_pts[1], q_pts[2], q_pts[3], q_pts[4], self.geometry.q_arm_m]
        self._body_c[:] = [ac.com_fraction * (n - o) for o, n in zip(origins, nexts, strict=True)]
        self._body = pv["body"]
        self._body[mech.BD_ACCEL_B] = geo.ACCEL_BASELINE_M
        self._body[mech.BD_GRAV] = ac.gravity_m_s2
        self._body[mech.BD_EPS] = _EPS_RAD
        # cylinders: the controller's geometry, the plant's own dead volumes
        tube_v = math.pi / 4 * cfg.rig.tube_bore_m**2 * cfg.rig.tube_length_m
        vd = cfg.cylinder.dead_volume_m3 + tube_v
        self._cyl = pv["cyl"]
        self._cyl[:] = np.array([[c.area_a_m2, c.area_b_m2, c.l_retracted_m, c.stroke_m, vd, vd,
                               c.area_rod_m2] for c in geo.CYLINDERS], dtype=np.float64)
        self._mp = pv["mp"]
        self._mp[mech.MP_COULOMB] = cfg.cylinder.coulomb_n
        self._mp[mech.MP_VISC] = cfg.cylinder.viscous_n_s_m
        self._mp[mech.MP_VSMOOTH] = cfg.cylinder.v_smooth_m_s
        self._mp[mech.MP_CSTOP_K] = cfg.cylinder.stop_k_n_m
        self._mp[mech.MP_CSTOP_C] = cfg.cylinder.stop_c_n_s_m
        self._mp[mech.MP_JVISC] = ac.joint_viscous_n_m_s
        self._mp[mech.MP_JSTOP_K] = ac.stop_k_n_m_rad
        self._mp[mech.MP_JSTOP_C] = ac.stop_c_n_m_s_rad
        self._mp[mech.MP_G] = ac.gravity_m_s2
        self._mp[mech.MP_P_ATM] = cfg.gas.p_atm_pa
        self._mp[mech.MP_RC_W] = 2 * math.pi * cfg.sensor.accel_rc_hz
        self._q_min = pv["q_min"]
        self._q_min[:] = ac.q_min_rad
        self._q_max = pv["q_max"]
        self._q_max[:] = ac.q_max_rad
        # pneumatics
        self._pp = pv["pp"]
        self._pp[:] = pack_pneumatic_params(cfg.gas, cfg.valve)
        self.C_leak_s, self.C_leak_e = pv["C_leak_s"], pv["C_leak_e"]
        self.C_leak_s[:], self.C_leak_e[:] = leak_conductances(cfg, 8, self.rng)
        self._sup_scale = pv["sup_scale"]
        self._sup_scale[:] = 1.0
        self._scal = pv["scal"]
        self._scal[mech.SC_H] = self.dt_sub_s
        self._scal[mech.SC_P_SUP] = self.p_supply_pa
        n_delay = round(cfg.rig.tube_length_m / cfg.gas.c_sound_m_s / self.dt_sub_s)
        self._scal[mech.SC_DELAY] = n_delay
        self._scal[mech.SC_MECH] = cfg.integration.mech_every
        self._delay_buf = np.full((8, n_delay + 1), -1.0)
        self._out = sv["out"]  # ring index, supply air of the last run (kg), |q - q_lin|
        self._u = sv["u"]
        self._u[:] = SAFE_VOLTAGE_V
        self._spool = sv["spool"]
        self._spool[:, 0] = -1.0  # resting in the safe state (0 V)
        self._p = sv["p"]
        self._p[:] = cfg.gas.p_atm_pa
        self._m_leak = sv["m_leak"]
        self._m_exh = sv["m_exh"]
        self._f = sv["f"]
        self._air_used_kg = 0.0
        # mechanics state
        self._q = sv["q"]
        # The initial pose, inside the joint limits (the geometry's working posture can
        # sit on a limit while the workspace is being tuned).
        self._q[:] = np.clip(ac.q0_rad, np.asarray(ac.q_min_rad) + 0.02,
                             np.asarray(ac.q_max_rad) - 0.02)
        self._qd = sv["qd"]
        self._qdd = sv["qdd"]
        self._pmom = sv["pmom"]
        self._acc = sv["acc"]
        # linearization window
        self._L_q, self._L_M, self._L_tg = lv["q"], lv["M"], lv["tg"]
        self._L_J, self._L_Jc, self._L_l = lv["J"], lv["Jc"], lv["l"]
        self._L_x, self._L_R, self._L_V = lv["x"], lv["R"], lv["V"]
        self.n_linearizations = 0
        # patient and sensors
        self.patient = Patient(pc, self.rng, self._orthosis_weight_task)
        self.patient.clock_origin_fn = lambda: self._t0 if self._t0 is not None else 0.0
        self._pat = pv["pat"]
        self._pat_live = True
        # The table (a console setup): the hand rests on it when the robot lets go.
        self._table_z = (float(geo.RBF_GRID_CENTRE_M[2]) - cfg.arm.table_below_grid_m
                         if cfg.arm.table else None)
        self._on_table = False
        self._table_last_z = 0.0
        self._tick_sub = max(1, round(cfg.integration.tick_s / self.dt_sub_s))
        self._pots = PotSensors(4, cfg.sensor, cfg.rig, self.rng)
        self._accels = AccelSensors(4, cfg.sensor, cfg.rig, cfg.integration.tick_s, self.rng)
        self._p_sensors = PressureSensors(9, cfg.sensor, cfg.rig, self.rng)
        self._sensors = ArmSensors(self._pots, self._accels, self._p_sensors, self.rng)
        self._linearize()
        self._acc[2] = ac.gravity_m_s2  # at rest the vertical channel feels 1 g
        self._acc[:2] = 0.0

    # ------------------------------------------------------------------ plant
    def _linearize(self) -> None:
        """Linearize anew about the current q, keeping q_dot continuous (p = M q_dot)."""
        self._body[mech.BD_M_HAND] = self.patient.arm_mass_kg
        mech.arm_relinearize(self._S, self._Lb, self._P, self.n_linearizations > 0)
        self.n_linearizations += 1

    def _advance(self, n_sub: int) -> None:
        relin = self.config.arm.relin_rad
        out = self._out
        self._scal[mech.SC_LEAK] = self._leak_mult()
        while n_sub > 0:
            n = min(n_sub, self._tick_sub)
            if out[2] > relin:
                self._linearize()
            t = self.t_plant_s
            on_table = False
            if self._table_z is not None:
                x_h = self._L_x[:3] + self._L_J[0, 0] @ (self._q - self._L_q)
                on_table = x_h[2] < self._table_z
            if self._pat_live or self.patient.needs_update(t) or on_table or self._on_table:
                self._pat_live = self.patient.needs_update(t)
                x_h = self._L_x[:3] + self._L_J[0, 0] @ (self._q - self._L_q)
                self.patient.force_params(t, x_h, self._pat)
                if on_table:  # the table pushes up on the hand: a padded spring-damper
                    a = self.config.arm
                    vz = (x_h[2] - self._table_last_z) / (n * self.dt_sub_s)
                    self._pat[2] += max(0.0, a.table_k_n_m * (self._table_z - x_h[2])
                                        - a.table_c_n_s_m * vz)
                self._table_last_z = x_h[2]
            self._on_table = on_table
            mech.arm_tick(n, self._S, self._delay_buf, self._Lb, self._P)
            self._air_used_kg += out[1]
            n_sub -= n
            # plant time for the patient's clock inside one _advance call
            self._n_local += n

    @property
    def t_plant_s(self) -> float:
        """Plant time, s (including substeps integrated inside the current call)."""
        return (self._n_done + self._n_skipped + self._n_local) * self.dt_sub_s

    def _catch_up(self) -> None:
        self._n_local = 0
        super()._catch_up()
        self._n_local = 0

    def advance(self, duration_s: float) -> None:
        self._n_local = 0
        super().advance(duration_s)
        self._n_local = 0

    _n_local = 0

    # ------------------------------------------------------------------ sensors
    def _sample(self, seq: int, t_s: float) -> Reading:
        v = self._sensors.sample(self._q, self._acc, self._p, self.p_supply_pa)
        return Reading(seq, t_s, v[0:4], v[4:8], v[8:16], float(v[16]))

    # ------------------------------------------------------------------ sim extras
    def patient_geometry(self) -> dict[str, float]:
        """The patient's kinematic parameters for the controller (ua and v, m)."""
        return {"upper_arm_length_m": self.geometry.ua_m, "shoulder_offset_m": self.geometry.v_m}

    def set_supply(self, on: bool) -> None:
        super().set_supply(on)
        self._scal[mech.SC_P_SUP] = self.p_supply_pa

    def jig_pot_readings(self, q_rad: np.ndarray, samples: int = 200) -> np.ndarray:
        """Mean potentiometer volts with the arm held in a jig at ``q_rad`` ((K, 4) rad).

        The jig holds the joints exactly; the potentiometers are the rig's own (fixed
        errors, noise, ADC), sampled from their own noise stream. The plant is not moved.
        """
        q = np.atleast_2d(np.asarray(q_rad, dtype=float))
        return np.array([np.mean([self._pots.sample(np.ascontiguousarray(qk))
                                  for _ in range(samples)], axis=0) for qk in q])

    def push(self, force_n: np.ndarray, duration_s: float) -> None:
        """Push the hand with ``force_n`` for ``duration_s`` s from now.

        ``force_n``: (3,) N, or (4,) with a moment about z (N m) last.
        """
        self.patient.push(force_n, duration_s, self.t_plant_s)

    def set_state(self, q_rad: np.ndarray | None = None, qd_rad_s: np.ndarray | None = None,
                  p_chamber_pa: np.ndarray | None = None) -> None:
        """Set the true joint angles, rates and chamber pressures (initial conditions)."""
        if q_rad is not None:
            self._q[:] = np.asarray(q_rad, dtype=float)
        if q_rad is not None or qd_rad_s is not None:
            # the velocity is the state the caller gives: make p = M q_dot agree with it
            qd = self._qd.copy() if qd_rad_s is None else np.asarray(qd_rad_s, dtype=float)
            self.n_linearizations = 0  # no old window to carry the momentum over from
            self._qd[:] = qd
        if p_chamber_pa is not None:
            p = np.asarray(p_chamber_pa, dtype=float)
            if p.shape != (8,) or not np.all(p > 0):
                raise ValueError("expected 8 positive pressures")
            self._p[:] = p
        self._linearize()

    def cylinder_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact cylinder lengths (m) and rates (m/s) from the kinematics."""
        _, _, l_m, J_c = arm_kinematics(self._q, self._g)
        return l_m.copy(), J_c @ self._qd

    def energy(self) -> dict[str, float]:
        """Energies of the plant, J, from the exact kinematics (not the window model).

        ``kinetic`` and ``potential`` of the bodies and the patient's arm mass;
        ``pneumatic``: ``sum p V / (k_c - 1)`` over the chambers plus the atmosphere's
        ``p_atm a_rod s`` on each rod; the sum is conserved when friction, leakage, flow
        and stops are absent.
        """
        M = np.zeros((4, 4))
        tg = np.zeros(4)
        J = np.zeros((3, 3, 4))
        R = np.zeros((3, 3))
        V = mech.dynamics_terms(self._q, self._g, self._body_m, self._body_c, self._body_I,
                                self.patient.arm_mass_kg, geo.ACCEL_BASELINE_M,
                                self.config.arm.gravity_m_s2, M, tg, J, R)
        T = 0.5 * self._qd @ M @ self._qd
        l_m, _ = self.cylinder_state()
        s = l_m - self._cyl[:, mech.CY_L0]
        VA = self._cyl[:, mech.CY_VDA] + self._cyl[:, mech.CY_AA] * s
        VB = self._cyl[:, mech.CY_VDB] + self._cyl[:, mech.CY_AB] * (self._cyl[:, 3] - s)
        kc = self.config.gas.k_compress
        E_gas = float(np.sum(self._p[0::2] * VA + self._p[1::2] * VB) / (kc - 1.0))
        E_atm = float(np.sum(self.config.gas.p_atm_pa * self._cyl[:, mech.CY_AROD] * s))
        return {"kinetic": float(T), "potential": float(V), "pneumatic": E_gas + E_atm,
                "total": float(T) + float(V) + E_gas + E_atm}

    def true_state(self) -> dict[str, object]:
        """The plant's truth: q, q_dot, x, x_dot, x_ddot, pressures, spools, forces, leaks.

        Keys: ``t_s``, ``q`` (rad), ``q_dot`` (rad/s), ``q_ddot``, ``x`` (task pose,
        m/rad), ``x_dot``, ``x_ddot``, ``pressures_pa`` (8), ``spool`` (8, fraction of
        half stroke), ``cylinder_force_n`` (4, pneumatic force less seal friction),
        ``leak_kg_s`` (8, true leakage into each chamber), ``air_used_g``,
        ``u_spool_v`` (8, held), ``accel_true_m_s2`` (4, band-limited specific force per
        channel).
        """
        x, J_e, _, _ = arm_kinematics(self._q, self._g)
        dq = self._q - self._L_q
        # d/dt J_e from the window's derivatives (hand point rows and theta_z row)
        Jdot = np.zeros((4, 4))
        for k in range(4):
            Jdot[:3] += self._L_J[1 + k, 0] * self._qd[k]
            Jdot[3] += self._L_J[1 + k, 1, 2] * self._qd[k]
        J_w = self._L_J[0, 0] + np.tensordot(dq, self._L_J[1:, 0], axes=1)
        J_use = J_e.copy()
        J_use[:3] = J_w
        return {
            "t_s": self.t_plant_s,
            "q": self._q.copy(),
            "q_dot": self._qd.copy(),
            "q_ddot": self._qdd.copy(),
            "x": x.copy(),
            "x_dot": J_e @ self._qd,
            "x_ddot": J_use @ self._qdd + Jdot @ self._qd,
            "pressures_pa": self._p.copy(),
            "spool": self._spool[:, 0].copy(),
            "cylinder_force_n": self._f.copy(),
            "leak_kg_s": self._m_leak.copy(),
            "air_used_g": self._air_used_kg * 1e3,
            "u_spool_v": self._u.copy(),
            "accel_true_m_s2": self._acc.copy(),
        }

    # ------------------------------------------------------------------ statics
    def orthosis_gravity_torque(self, q_rad: np.ndarray) -> np.ndarray:
        """Generalized gravity force of the orthosis alone (no patient), N m (4,)."""
        M = np.zeros((4, 4))
        tg = np.zeros(4)
        J = np.zeros((3, 3, 4))
        R = np.zeros((3, 3))
        mech.dynamics_terms(np.asarray(q_rad, dtype=float), self._g, self._body_m,
                            self._body_c, self._body_I, 0.0, geo.ACCEL_BASELINE_M,
                            self.config.arm.gravity_m_s2, M, tg, J, R)
        return tg

    def _orthosis_weight_task(self, x_m: np.ndarray) -> np.ndarray:
        """Task force ``F_r`` (N, N m; (4,)) that holds the orthosis's own weight at x.

        Solves ``J_e^T F = -tau_g(q)`` (least squares where ``J_e`` is singular) at the
        joint angles the inverse kinematics finds for ``x`` (theta_z from the working
        posture when ``x`` has three entries).
        """
        from control.laws.kinematics import inverse_kinematics

        x = np.asarray(x_m, dtype=float)
        x4 = np.append(x[:3], geo.THETA_Z_WORK_RAD) if x.shape[0] == 3 else x[:4]
        inf = np.full(4, np.inf)
        q, _ = inverse_kinematics(x4, self._g, self._q.copy(), q_min=-inf, q_max=inf)
        _, J_e, _, _ = arm_kinematics(q, self._g)
        F, *_ = np.linalg.lstsq(J_e.T, -self.orthosis_gravity_torque(q), rcond=None)
        return F

    def body_jacobians_exact(self) -> np.ndarray:
        """Body Jacobians at the current q (kinematics), for checks."""
        return body_jacobians(self._q, self._g)

    def link_transforms_exact(self) -> np.ndarray:
        """Body transforms at the current q (kinematics), for checks."""
        return link_transforms(self._q, self._g)
