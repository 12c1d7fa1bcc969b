"""The paper's two benches as simulated rigs: one cylinder with its rod held, and the
valve bench of Fig. 7 (two valves in series around one chamber).

Both share the compiled valve/chamber network of :mod:`control.rig.sim.pneumatics` with
fixed chamber volumes.
"""

from __future__ import annotations

import math

import numpy as np

from control.clock import Clock
from control.params.physical import KG_S_PER_SLPM
from control.rig.base import Reading, RigInfo
from control.rig.sim.lifecycle import SimRigBase, leak_conductances
from control.rig.sim.params import SimConfig
from control.rig.sim.pneumatics import pack_pneumatic_params, run_fixed_volume
from control.rig.sim.sensors import FlowSensor, LoadCell, PressureSensors

__all__ = ["CYLINDER_BENCH_INFO", "VALVE_BENCH_INFO", "CylinderBench", "ValveBench"]

CYLINDER_BENCH_INFO = RigInfo("cylinder", n_cylinders=1, n_chambers=2, n_joints=0,
                              n_accel=0, name="sim cylinder bench")
VALVE_BENCH_INFO = RigInfo("valve_bench", n_cylinders=0, n_chambers=2, n_joints=0,
                           n_accel=0, name="sim valve bench")

_EMPTY = np.zeros(0)


class _FixedVolumeRig(SimRigBase):
    """Valves feeding fixed-volume chambers, integrated by ``run_fixed_volume``."""

    def _setup_network(self, V_m3: np.ndarray, valve_ch: np.ndarray, sup_scale: np.ndarray,
                       tube_length_m: float) -> None:
        cfg = self.config
        nv = valve_ch.shape[0]
        self._pp = pack_pneumatic_params(cfg.gas, cfg.valve)
        self._V = np.asarray(V_m3, dtype=np.float64)
        self._valve_ch = np.asarray(valve_ch, dtype=np.int64)
        self._sup_scale = np.asarray(sup_scale, dtype=np.float64)
        self.C_leak_s, self.C_leak_e = leak_conductances(cfg, nv, self.rng)
        self._n_delay = round(tube_length_m / cfg.gas.c_sound_m_s / self.dt_sub_s)
        self._delay_buf = np.zeros((nv, self._n_delay + 1))
        self._k_buf = 0
        self._spool = np.zeros((nv, 2))
        self._spool[:, 0] = -1.0  # at rest in the safe state (0 V)
        self._delay_buf[:] = -1.0
        self._p = np.full(self._V.shape[0], cfg.gas.p_atm_pa)
        self._m_leak = np.zeros(self._V.shape[0])
        self._m_exh = np.zeros(nv)
        self._m_exh_avg = np.zeros(nv)
        self._air_used_kg = 0.0

    def _advance(self, n_sub: int) -> None:
        self._k_buf, m_used = run_fixed_volume(
            n_sub, self.dt_sub_s, self._u, self._spool, self._delay_buf, self._k_buf,
            self._n_delay, self._p, self._V, self.p_supply_pa, self._sup_scale,
            self.C_leak_s, self.C_leak_e, self._leak_mult(), self._valve_ch, self._pp,
            self._m_leak, self._m_exh, self._m_exh_avg)
        self._air_used_kg += m_used

    def set_pressures(self, p_pa: np.ndarray) -> None:
        """Set the true chamber pressures, Pa abs (a test or experiment's initial state)."""
        p = np.asarray(p_pa, dtype=np.float64)
        if p.shape != self._p.shape or not np.all(p > 0):
            raise ValueError(f"expected {self._p.shape} positive pressures")
        self._p[:] = p

    def _pneumatic_state(self) -> dict[str, object]:
        return {
            "t_s": self.t_plant_s,
            "pressures_pa": self._p.copy(),
            "spool": self._spool[:, 0].copy(),
            "leak_kg_s": self._m_leak.copy(),
            "air_used_g": self._air_used_kg * 1e3,
            "u_spool_v": self._u.copy(),
        }


class CylinderBench(_FixedVolumeRig):
    """One cylinder with its rod held (paper, section 4.2): 2 chambers, a load cell.

    Chamber 0 is the cap side (157 cm^3 by default), chamber 1 the rod side (182 cm^3);
    both volumes include their tubing, and the tube adds its transport delay
    (``rig.tube_length_m``). ``reading.force_n`` is the load cell's measurement of
    ``f = p_A a_A - p_B a_B - p_atm a_rod`` (eq. 12).

    Parameters
    ----------
    clock
        Time source.
    config
        Plant parameters.
    seed
        Seed of leakage spread and sensor errors and noise.
    """

    def __init__(self, clock: Clock, config: SimConfig | None = None, seed: int = 0) -> None:
        super().__init__(clock, config, seed, CYLINDER_BENCH_INFO)
        bc = self.config.bench
        self.a_A_m2 = math.pi / 4.0 * bc.bore_m**2
        self.a_rod_m2 = math.pi / 4.0 * bc.rod_m**2
        self.a_B_m2 = self.a_A_m2 - self.a_rod_m2
        self._setup_network(np.array([bc.V_A_m3, bc.V_B_m3]), np.array([0, 1]),
                            np.ones(2), self.config.rig.tube_length_m)
        self._p_sensors = PressureSensors(3, self.config.sensor, self.config.rig, self.rng)
        self._load = LoadCell(bc, self.config.rig, self.rng)

    def force_n(self) -> float:
        """True rod force, eq. (12): ``p_A a_A - p_B a_B - p_atm a_rod``, N."""
        p_atm = self.config.gas.p_atm_pa
        return float(self._p[0] * self.a_A_m2 - self._p[1] * self.a_B_m2
                     - p_atm * self.a_rod_m2)

    def true_state(self) -> dict[str, object]:
        """Pressures, spool positions, rod force, leak rates, air used (g)."""
        s = self._pneumatic_state()
        s["cylinder_force_n"] = np.array([self.force_n()])
        return s

    def _sample(self, seq: int, t_s: float) -> Reading:
        p_meas = self._p_sensors.sample(np.array([self._p[0], self._p[1], self.p_supply_pa]))
        return Reading(seq=seq, t_s=t_s, pot_v=_EMPTY, accel_v=_EMPTY,
                       p_chamber_pa=p_meas[:2], p_supply_pa=float(p_meas[2]),
                       force_n=self._load.sample(self.force_n()))


class ValveBench(_FixedVolumeRig):
    """Two valves in series around one chamber (paper, Fig. 7) and an exhaust flow sensor.

    Valve 0 takes the supply and feeds the chamber (above 5 V it fills; below 5 V it also
    vents through its own exhaust port, unmeasured). Valve 1's supply port is plugged: its
    working port sits on the chamber and below 5 V it vents the chamber through the
    AWM720P1 (``reading.flow_slpm``, 0-200 SLPM, saturating). Both entries of
    ``reading.p_chamber_pa`` come from the one chamber transducer (valve ``i`` feeds
    "chamber" ``i``, and both are the same chamber).

    Parameters
    ----------
    clock
        Time source.
    config
        Plant parameters.
    seed
        Seed of leakage spread and sensor errors and noise.
    """

    def __init__(self, clock: Clock, config: SimConfig | None = None, seed: int = 0) -> None:
        super().__init__(clock, config, seed, VALVE_BENCH_INFO)
        bc = self.config.bench
        tube_v = 2.0 * math.pi / 4.0 * self.config.rig.tube_bore_m**2 * bc.valve_bench_tube_m
        self._setup_network(np.array([bc.V_valve_bench_m3 + tube_v]), np.array([0, 0]),
                            np.array([1.0, 0.0]), bc.valve_bench_tube_m)
        self._p_sensors = PressureSensors(2, self.config.sensor, self.config.rig, self.rng)
        self._flow = FlowSensor(bc, self.config.rig, self.config.integration.tick_s, self.rng)
        self._flow_last_kg_s = 0.0

    def _advance(self, n_sub: int) -> None:
        super()._advance(n_sub)
        self._flow_last_kg_s = float(self._m_exh_avg[1])

    def true_state(self) -> dict[str, object]:
        """Pressure, spool positions, exhaust flow (kg/s and SLPM), leak rates, air used."""
        s = self._pneumatic_state()
        s["exhaust_flow_kg_s"] = float(self._m_exh[1])
        s["exhaust_flow_slpm"] = float(self._m_exh[1]) / KG_S_PER_SLPM
        return s

    def _sample(self, seq: int, t_s: float) -> Reading:
        p_meas = self._p_sensors.sample(np.array([self._p[0], self.p_supply_pa]))
        pc = float(p_meas[0])
        return Reading(seq=seq, t_s=t_s, pot_v=_EMPTY, accel_v=_EMPTY,
                       p_chamber_pa=np.array([pc, pc]), p_supply_pa=float(p_meas[1]),
                       flow_slpm=self._flow.sample(self._flow_last_kg_s))
