"""The simulated benches: Rig lifecycle and safe state, flows, load cell, seeds, time."""

import math

import numpy as np
import pytest

from control.clock import SimClock
from control.params.physical import KG_S_PER_SLPM, P_ATM_PA
from control.rig.base import Command, Rig, RigState
from control.rig.sim import CylinderBench, SimConfig, ValveBench

RHO0, T0 = 1.185, 293.15


def iso_reference(C, b, p_up, p_dn):
    r = p_dn / p_up
    m_star = C * RHO0 * p_up
    if r <= b:
        return m_star
    return m_star * math.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)


def opening_reference(x, overlap, ramp):
    """Linear opening past the rounded edge (valid for |x| > overlap + ramp)."""
    return (abs(x) - overlap - ramp / 2) / (1 - overlap - ramp / 2)


def active(rig_cls, config=None, seed=0):
    clock = SimClock()
    rig = rig_cls(clock, config, seed)
    rig.configure()
    rig.activate()
    return clock, rig


def run(clock, rig, seconds, tick=1e-3):
    readings = []
    for _ in range(round(seconds / tick)):
        clock.sleep_until(clock.now() + tick)
        readings.append(rig.read())
    return readings


@pytest.mark.parametrize("rig_cls", [CylinderBench, ValveBench])
def test_lifecycle(rig_cls):
    clock = SimClock()
    rig = rig_cls(clock)
    assert isinstance(rig, Rig)
    assert rig.state is RigState.UNCONFIGURED
    with pytest.raises(RuntimeError):
        rig.read()
    with pytest.raises(RuntimeError):
        rig.activate()
    rig.configure()
    assert rig.state is RigState.INACTIVE
    rig.write(Command(1, np.full(2, 10.0)))  # ignored while INACTIVE
    assert np.all(rig.u_held_v == 0.0)
    r1 = rig.read()
    clock.sleep_until(0.001)
    r2 = rig.read()
    assert r2.seq == r1.seq + 1 and r2.t_s == pytest.approx(0.001)
    rig.activate()
    assert rig.state is RigState.ACTIVE
    rig.write(Command(2, np.array([10.0, 12.0])))
    assert np.all(rig.u_held_v == [10.0, 10.0])  # clipped to 0-10 V
    with pytest.raises(ValueError):
        rig.write(Command(3, np.full(3, 5.0)))
    rig.deactivate()
    assert rig.state is RigState.INACTIVE
    assert np.all(rig.u_held_v == 0.0)
    rig.close()
    assert rig.state is RigState.UNCONFIGURED


def test_kinds():
    assert CylinderBench(SimClock()).info.kind == "cylinder"
    assert ValveBench(SimClock()).info.kind == "valve_bench"


def test_safe_state_vents_every_chamber():
    clock, rig = active(CylinderBench)
    rig.write(Command(1, np.full(2, 10.0)))
    run(clock, rig, 0.3)
    p_sup = rig.p_supply_pa
    assert np.all(rig.true_state()["pressures_pa"] > 0.9 * p_sup)
    rig.safe_state()
    assert rig.state is RigState.ACTIVE  # safe_state keeps the lifecycle state
    run(clock, rig, 1.0)
    # Only the seeded supply-side leakage holds the chamber above atmosphere.
    assert np.all(np.abs(rig.true_state()["pressures_pa"] - P_ATM_PA) < 3e3)


def test_load_cell_reads_eq12_force():
    cfg = SimConfig()
    clock, rig = active(CylinderBench, cfg)
    rig.write(Command(1, np.array([7.0, 3.0])))
    readings = run(clock, rig, 0.2)
    s = rig.true_state()
    a_A = math.pi / 4 * cfg.bench.bore_m**2
    a_rod = math.pi / 4 * cfg.bench.rod_m**2
    pA, pB = s["pressures_pa"]
    f = pA * a_A - pB * (a_A - a_rod) - P_ATM_PA * a_rod
    assert s["cylinder_force_n"][0] == pytest.approx(f)
    assert f > 500.0  # cap side full, rod side vented
    assert readings[-1].force_n == pytest.approx(f, abs=3.0)
    assert readings[-1].p_chamber_pa == pytest.approx([pA, pB], abs=8e3)


def _valve_bench_at(p_c, u1, cfg):
    clock, rig = active(ValveBench, cfg)
    rig.write(Command(1, np.array([5.0, u1])))
    run(clock, rig, 0.02)  # spool settles (held pressure below)
    rig.set_pressures(np.array([p_c]))
    rig.advance(0.0002)
    return rig, rig.true_state()


@pytest.mark.parametrize("p_c", [5e5, 4e5, 2e5, 1.2e5])
def test_valve_bench_flow_follows_iso6358(p_c):
    """Exhaust flow through valve 1: choked for p_atm / p_c <= b, subsonic above."""
    cfg = SimConfig.from_overrides({"bench": {"V_valve_bench_m3": 1e-2}})
    u1 = 2.0
    rig, s = _valve_bench_at(p_c, u1, cfg)
    v = cfg.valve
    C = v.C_m3_s_pa * opening_reference((u1 - 5) / 5, v.overlap, v.ramp) + rig.C_leak_e[1]
    expected = iso_reference(C, v.b, s["pressures_pa"][0], P_ATM_PA)
    assert s["exhaust_flow_kg_s"] == pytest.approx(expected, rel=1e-3)
    if P_ATM_PA / p_c <= v.b:
        assert s["exhaust_flow_kg_s"] == pytest.approx(C * RHO0 * s["pressures_pa"][0],
                                                       rel=1e-3)
    else:
        assert s["exhaust_flow_kg_s"] < 0.99 * C * RHO0 * s["pressures_pa"][0]


def test_valve_bench_dead_band_passes_only_leakage():
    cfg = SimConfig.from_overrides({"bench": {"V_valve_bench_m3": 1e-2}})
    for u1 in (4.85, 5.0, 5.15):
        rig, s = _valve_bench_at(3e5, u1, cfg)
        expected = iso_reference(rig.C_leak_e[1], cfg.valve.b, s["pressures_pa"][0], P_ATM_PA)
        assert s["exhaust_flow_kg_s"] == pytest.approx(expected, rel=1e-3)
    # and the leakage scales with rig.leak_scale
    cfg2 = SimConfig.from_overrides({"bench": {"V_valve_bench_m3": 1e-2},
                                     "rig": {"leak_scale": 3.0}})
    _rig2, s2 = _valve_bench_at(3e5, 5.0, cfg2)
    assert s2["exhaust_flow_kg_s"] == pytest.approx(3.0 * expected, rel=2e-3)


def test_flow_sensor_tracks_flow_and_saturates_at_200_slpm():
    clock, rig = active(ValveBench)
    rig.write(Command(1, np.array([6.0, 4.6])))
    readings = run(clock, rig, 1.0)
    true_slpm = rig.true_state()["exhaust_flow_slpm"]
    assert 5.0 < true_slpm < 190.0
    meas = np.mean([r.flow_slpm for r in readings[-100:]])
    assert meas == pytest.approx(true_slpm, rel=0.03, abs=0.5)
    rig.write(Command(2, np.array([10.0, 0.0])))
    readings = run(clock, rig, 0.3)
    assert rig.true_state()["exhaust_flow_kg_s"] / KG_S_PER_SLPM > 250.0
    assert all(r.flow_slpm <= 200.0 for r in readings)
    assert readings[-1].flow_slpm > 198.0


def test_same_seed_same_trace_different_seed_different_noise():
    def trace(seed):
        clock, rig = active(CylinderBench, seed=seed)
        rig.write(Command(1, np.array([6.5, 4.0])))
        rs = run(clock, rig, 0.1)
        return np.array([np.r_[r.p_chamber_pa, r.force_n] for r in rs])

    a, b, c = trace(7), trace(7), trace(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # the noise differs, not the physics: both seeds fill the cap chamber alike
    assert np.abs(a[-1, 0] - c[-1, 0]) < 0.05 * a[-1, 0]


def test_stalled_clock_integrates_at_most_the_catch_up_cap():
    clock_a, a = active(CylinderBench)
    clock_b, b = active(CylinderBench)
    for rig in (a, b):
        rig.write(Command(1, np.full(2, 10.0)))
    clock_a.sleep_until(10.0)  # a 10 s stall
    a.read()
    run(clock_b, b, 0.05)  # 50 ms, the default cap
    assert a.true_state()["pressures_pa"] == pytest.approx(b.true_state()["pressures_pa"])


def test_tube_delays_the_command_by_length_over_sound_speed():
    cfg = SimConfig.from_overrides({"rig": {"tube_length_m": 3.43, "leak_scale": 0.0}})
    clock, rig = active(CylinderBench, cfg)  # delay 10 ms
    rig.write(Command(1, np.array([5.0, 5.0])))
    run(clock, rig, 0.05)  # spools centred, chambers at atmosphere
    p0 = rig.true_state()["pressures_pa"][0]
    rig.write(Command(2, np.array([10.0, 5.0])))
    run(clock, rig, 0.009)
    assert rig.true_state()["pressures_pa"][0] == p0
    run(clock, rig, 0.006)
    assert rig.true_state()["pressures_pa"][0] > p0 + 5e3


def test_supply_override_sets_supply_pressure():
    cfg = SimConfig.from_overrides({"rig": {"supply_kpa": 400}})
    clock, rig = active(CylinderBench, cfg)
    assert rig.p_supply_pa == pytest.approx(400e3 + P_ATM_PA)
    rig.write(Command(1, np.array([10.0, 5.0])))
    rs = run(clock, rig, 0.5)
    assert rs[-1].p_supply_pa == pytest.approx(400e3 + P_ATM_PA, abs=8e3)
    assert rig.true_state()["pressures_pa"][0] == pytest.approx(400e3 + P_ATM_PA, rel=0.01)


def test_air_used_counts_supply_flow():
    clock, rig = active(CylinderBench)
    rig.write(Command(1, np.array([10.0, 5.0])))
    run(clock, rig, 0.5)
    s = rig.true_state()
    # the air in the cap chamber came from the supply (plus a little leakage)
    V = SimConfig().bench.V_A_m3
    m_in_g = (s["pressures_pa"][0] - P_ATM_PA) * V / (287.05 * 293.15) * 1e3
    assert s["air_used_g"] >= 0.9 * m_in_g / 1.4  # adiabatic filling: k_fill = 1.4
    assert s["air_used_g"] < 1.5 * m_in_g


def test_set_leak_scale_and_wear_grow_the_leakage():
    cfg = SimConfig.from_overrides({"bench": {"V_valve_bench_m3": 1e-2}})
    rig, s = _valve_bench_at(3e5, 5.0, cfg)
    base = s["exhaust_flow_kg_s"]
    rig.set_leak_scale(2.0)
    rig.set_pressures(np.array([3e5]))
    rig.advance(0.0002)
    assert rig.true_state()["exhaust_flow_kg_s"] == pytest.approx(2.0 * base, rel=2e-3)
    with pytest.raises(ValueError):
        rig.set_leak_scale(-1.0)
    worn = SimConfig.from_overrides({"bench": {"V_valve_bench_m3": 1e-2},
                                     "valve": {"wear_per_hour": 100.0}})
    rig_w, _ = _valve_bench_at(3e5, 5.0, worn)
    rig_w.advance(36.0)  # 1 % of an hour at 100 / h: leakage doubles
    rig_w.set_pressures(np.array([3e5]))
    rig_w.advance(0.0002)
    assert rig_w.true_state()["exhaust_flow_kg_s"] == pytest.approx(2.0 * base, rel=5e-3)
