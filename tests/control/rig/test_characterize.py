"""Tests of ``pneuwrex characterize``: CSV checking, the Fig. 7 sweep, the fit, the JSON."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from control.clock import SimClock
from control.laws.valve import (
    PUBLISHED_FESTO_MPYE_LF,
    map_from_points,
    rms_voltage_error,
    spool_voltages,
)
from control.params.physical import KG_S_PER_SLPM, P_ATM_PA, P_SUPPLY_PA
from control.rig.base import MockRig, Reading, RigInfo, RigLostError, RigState
from control.rig.characterize import (
    CHARACTERIZED_MAP_PATH,
    SweepConfig,
    add_arguments,
    load_valve_map,
    main,
    read_points_csv,
    sweep_valve_bench,
)

DATA = Path(__file__).parent / "data"
TRAIN = DATA / "valve_train.csv"
TEST = DATA / "valve_test.csv"


def midpoints(offsets: tuple[float, ...]) -> tuple[float, ...]:
    """Geometric midpoints of a sweep's offsets: held-out voltages between its own."""
    a = np.asarray(offsets)
    return tuple(np.sqrt(a[1:] * a[:-1]))


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return main(parser.parse_args(argv))


# ------------------------------------------------------------------ a stand-in bench

RHO0, T0, B_CRIT, R_LAM = 1.185, 293.15, 0.3, 0.999
C_FULL = 1.45e-8  # m^3/(s Pa), ISO 6358 conductance at full opening
OVERLAP = 0.04  # dead band, fraction of the half stroke


def iso6358(C: float, p_up: float, p_down: float) -> float:
    """ISO 6358 mass flow, kg/s, with a linear segment for r above R_LAM."""
    if C <= 0.0 or p_up <= p_down:
        return 0.0
    r = p_down / p_up
    base = C * RHO0 * p_up

    def sub(r: float) -> float:
        return math.sqrt(max(0.0, 1.0 - ((r - B_CRIT) / (1.0 - B_CRIT)) ** 2))

    if r <= B_CRIT:
        return base
    if r <= R_LAM:
        return base * sub(r)
    return base * sub(R_LAM) * (1.0 - r) / (1.0 - R_LAM)


def opening(offset_v: float) -> float:
    x = abs(offset_v) / 5.0
    return min(max((x - OVERLAP) / (1.0 - OVERLAP), 0.0), 1.0)


class StandInBench:
    """Two ISO 6358 valves around one 100 cm^3 isothermal chamber, a 200 SLPM sensor.

    Valve 0 above 5 V fills from supply; valve 1 below 5 V vents through the sensor.
    """

    info = RigInfo("valve_bench", n_cylinders=0, n_chambers=2, n_joints=0, n_accel=0,
                   name="stand-in")

    def __init__(self, clock: SimClock, seed: int = 0, full_scale_slpm: float = 200.0):
        self.clock = clock
        self.rng = np.random.default_rng(seed)
        self.full_scale_slpm = full_scale_slpm
        self.V_m3 = 100e-6
        self.p = P_ATM_PA
        self.u = np.zeros(2)
        self.t = clock.now()
        self._state = RigState.UNCONFIGURED
        self.seq = 0
        self.m_out = 0.0

    @property
    def state(self) -> RigState:
        return self._state

    def configure(self) -> None:
        self._state = RigState.INACTIVE

    def activate(self) -> None:
        self._state = RigState.ACTIVE

    def flows(self, p: float) -> tuple[float, float]:
        m_in = iso6358(C_FULL * opening(self.u[0] - 5.0), P_SUPPLY_PA, p) if self.u[0] > 5 else 0.0
        m_out = iso6358(C_FULL * opening(self.u[1] - 5.0), p, P_ATM_PA) if self.u[1] < 5 else 0.0
        return m_in, m_out

    def _advance(self) -> None:
        k = 287.05 * 293.15 / self.V_m3
        dt = 5e-4  # explicit Euler: the fastest pole is about 800 1/s
        while self.t + dt <= self.clock.now() + 1e-12:
            m_in, m_out = self.flows(self.p)
            self.p = max(self.p + dt * k * (m_in - m_out), 1e3)
            self.m_out = m_out
            self.t += dt

    def read(self) -> Reading:
        self._advance()
        self.seq += 1
        slpm = self.m_out / KG_S_PER_SLPM + self.rng.normal(0.0, 0.2)
        p_meas = self.p + self.rng.normal(0.0, 300.0)
        return Reading(self.seq, self.t, np.zeros(0), np.zeros(0), np.array([p_meas, p_meas]),
                       P_SUPPLY_PA, flow_slpm=min(max(slpm, 0.0), self.full_scale_slpm))

    def write(self, command) -> None:
        self._advance()
        if self._state is RigState.ACTIVE:
            self.u = np.clip(np.asarray(command.u_spool_v, float), 0.0, 10.0)

    def safe_state(self) -> None:
        self.u = np.zeros(2)

    def deactivate(self) -> None:
        self.safe_state()
        self._state = RigState.INACTIVE

    def close(self) -> None:
        self._state = RigState.UNCONFIGURED


STAND_IN_SWEEP = SweepConfig(
    offsets_v=(0.3, 0.45, 0.7, 1.0, 1.5, 2.2, 3.2, 5.0),
    window_s=0.15,
    settle_min_s=0.05,
    timeout_s=3.0,
    p_rate_tol_pa_s=3000.0,
    flow_rate_tol_slpm_s=6.0,
)


@pytest.fixture(scope="module")
def stand_in_sweep():
    clock = SimClock()
    bench = StandInBench(clock, seed=1)
    bench.configure()
    bench.activate()
    return bench, sweep_valve_bench(bench, clock, STAND_IN_SWEEP, progress=False)


def test_sweep_records_steady_states_that_conserve_mass(stand_in_sweep):
    bench, result = stand_in_sweep
    assert result.n_steps == len(STAND_IN_SWEEP.offsets_v) ** 2
    assert len(result.steady) >= 20
    assert len(result.points) == 2 * len(result.steady)
    checked = 0
    # The steadiness test admits a pressure slope of p_rate_tol, i.e. a flow imbalance of
    # p_rate_tol V / (R T); the pressure is known to about 1 kPa (noise, averaging).
    tol_m = STAND_IN_SWEEP.p_rate_tol_pa_s * bench.V_m3 / (287.05 * 293.15)
    tol_m += 0.1 * KG_S_PER_SLPM
    dp = 1000.0
    for u0, u1, p_c, p_s, flow_slpm in result.steady:
        # At a steady state both valves pass the measured flow at the measured pressure.
        bench.u = np.array([u0, u1])
        m_meas = flow_slpm * KG_S_PER_SLPM
        m_in_hi, m_out_lo = bench.flows(p_c - dp)
        m_in_lo, m_out_hi = bench.flows(p_c + dp)
        assert m_in_lo - tol_m <= m_meas <= m_in_hi + tol_m
        assert m_out_lo - tol_m <= m_meas <= m_out_hi + tol_m
        checked += m_meas > 2.0 * KG_S_PER_SLPM
        assert p_s == P_SUPPLY_PA
    assert checked >= 20
    dirs = {p[0] for p in result.points}
    assert dirs == {"in", "out"}
    assert all(p[1] >= 5.0 for p in result.points if p[0] == "in")
    assert all(p[1] <= 5.0 for p in result.points if p[0] == "out")


def test_sweep_drops_saturated_flow_sensor_readings(stand_in_sweep):
    _, result = stand_in_sweep
    # Wide-open pairs pass far more than 200 SLPM through the stand-in's valves.
    assert result.n_saturated > 0
    assert max(s[4] for s in result.steady) < 200.0 * (1 - STAND_IN_SWEEP.saturation_margin)


def test_sweep_refuses_a_rig_that_is_not_a_valve_bench():
    with pytest.raises(ValueError, match="valve bench"):
        sweep_valve_bench(MockRig(), SimClock(), STAND_IN_SWEEP, progress=False)


def test_stand_in_map_predicts_held_out_steady_states(stand_in_sweep):
    _, result = stand_in_sweep
    vmap, report = map_from_points(result.points, min_dp_pa=20e3)
    assert report["in"]["converged"] and report["out"]["converged"]
    # Held out: steady states at voltages between those of the sweep, from the model.
    clock = SimClock()
    bench = StandInBench(clock, seed=2)
    bench.configure()
    bench.activate()
    held = sweep_valve_bench(
        bench, clock,
        SweepConfig(offsets_v=midpoints(STAND_IN_SWEEP.offsets_v), window_s=0.15,
                    settle_min_s=0.05, timeout_s=3.0, p_rate_tol_pa_s=3000.0,
                    flow_rate_tol_slpm_s=6.0),
        progress=False,
    )
    err = rms_voltage_error(vmap, held.points, min_dp_pa=20e3)
    assert err < 0.15


# ------------------------------------------------------------------ CSV


def test_fixture_csv_fits_and_writes_a_map_that_loads_back(tmp_path, capsys):
    out = tmp_path / "map.json"
    assert run(["--from-csv", str(TRAIN), "--check-csv", str(TEST), "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # The fixtures are points of the published surfaces with 0.02 V rms voltage noise.
    assert summary["check_rms_v"] < 0.03
    assert summary["rms_v"] < 0.03
    data = json.loads(out.read_text())
    assert data["metadata"]["check_rms_v"] == pytest.approx(summary["check_rms_v"])
    assert len(data["metadata"]["points"]) == len(read_points_csv(TRAIN))
    assert "--from-csv" in data["metadata"]["provenance"]["command"]
    vmap = load_valve_map(out)
    assert vmap.inflow.flow_unit == "g/s" and vmap.outflow.flow_unit == "SLPM"
    # The fitted map gives nearly the published voltages inside the data's range.
    m = np.array([0.5e-3, 1.0e-3, -60 * KG_S_PER_SLPM, -200 * KG_S_PER_SLPM])
    p_c = np.array([2e5, 4e5, 3e5, 6e5])
    np.testing.assert_allclose(
        spool_voltages(m, p_c, P_SUPPLY_PA, vmap.pack()),
        spool_voltages(m, p_c, P_SUPPLY_PA, PUBLISHED_FESTO_MPYE_LF.pack()),
        atol=0.05,
    )


def test_csv_points_are_converted_to_si():
    pts = read_points_csv(TRAIN)
    first = TRAIN.read_text().splitlines()[1].split(",")
    assert pts[0] == (
        first[0], float(first[1]), float(first[2]) * 1e3, float(first[3]) * 1e3,
        float(first[4]) * 1e-3,
    )


HEADER = "direction,u_v,p_chamber_kpa,p_supply_kpa,mdot_g_s"
GOOD = "in,6.0,300,791.325,0.7"


@pytest.mark.parametrize(
    ("lines", "line_no", "column", "what"),
    [
        (["direction,u_v,p_chamber_kpa,mdot_g_s", "in,6,300,0.7"], 1, "p_supply_kpa", "missing"),
        ([HEADER, GOOD, "in,six,300,791.325,0.7"], 3, "u_v", "not a number"),
        ([HEADER, GOOD, "in,6,300,791.325,nan"], 3, "mdot_g_s", "finite"),
        ([HEADER, GOOD, GOOD, "in,10.5,300,791.325,0.7"], 4, "u_v", "outside 0-10"),
        ([HEADER, "sideways,6,300,791.325,0.7"], 2, "direction", "'in' or 'out'"),
        ([HEADER, GOOD, "in,4.0,300,791.325,0.7"], 3, "direction", "u_v >= 5"),
        ([HEADER, "out,6.0,300,791.325,0.7"], 2, "direction", "u_v <= 5"),
        ([HEADER, GOOD, "out,4,300,791.325,-0.7"], 3, "mdot_g_s", "negative"),
        ([HEADER, "in,6,900,791.325,0.7"], 2, "p_chamber_kpa", "above 1"),
        ([HEADER, "out,4,50,791.325,0.7"], 2, "p_chamber_kpa", "p_atm/p_c"),
        ([HEADER, "out,4,-5,791.325,0.7"], 2, "p_chamber_kpa", "positive"),
        ([HEADER, "in,6,300,0,0.7"], 2, "p_supply_kpa", "positive"),
        ([HEADER, "in,6,300"], 2, "p_supply_kpa", "missing value"),
    ],
)
def test_malformed_csv_names_line_and_column(tmp_path, capsys, lines, line_no, column, what):
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert run(["--from-csv", str(bad), "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert f"line {line_no}" in err
    assert f"column '{column}'" in err
    assert what in err
    assert not (tmp_path / "m.json").exists()


def test_malformed_check_csv_is_refused(tmp_path, capsys):
    bad = tmp_path / "check.csv"
    bad.write_text(HEADER + "\n" + "in,6,300,791.325,-1\n")
    rc = run(["--from-csv", str(TRAIN), "--check-csv", str(bad), "--out", str(tmp_path / "m")])
    assert rc == 2
    assert "line 2, column 'mdot_g_s'" in capsys.readouterr().err


def test_too_few_points_is_bad_input(tmp_path, capsys):
    small = tmp_path / "small.csv"
    small.write_text(HEADER + "\n" + GOOD + "\n")
    assert run(["--from-csv", str(small), "--out", str(tmp_path / "m.json")]) == 2
    assert "cannot determine" in capsys.readouterr().err


def test_unknown_rig_is_bad_input(tmp_path, capsys):
    assert run(["--rig", "serial:/dev/ttyS0", "--out", str(tmp_path / "m.json")]) == 2
    assert "unknown rig" in capsys.readouterr().err
    assert run(["--rig", "udp://nohost", "--out", str(tmp_path / "m.json")]) == 2
    assert "udp://host:port" in capsys.readouterr().err


def test_udp_rig_is_wired_by_name():
    udp = pytest.importorskip("control.rig.udp")
    from control.rig.characterize import _open_rig

    rig, _clock = _open_rig("udp://127.0.0.1:9", 0)
    assert isinstance(rig, udp.UdpRig)
    assert (rig.host, rig.port) == ("127.0.0.1", 9)


# ------------------------------------------------------------------ named maps


def test_load_valve_map_by_name():
    assert load_valve_map("published") is PUBLISHED_FESTO_MPYE_LF
    if not CHARACTERIZED_MAP_PATH.exists():
        pytest.skip("control/data/valve_map_sim.json not written yet")
    vmap = load_valve_map("characterized")
    assert "--rig sim" in vmap.metadata["provenance"]["command"]
    u = spool_voltages(np.array([1e-3, -1e-3, 0.0]), np.full(3, 3e5), P_SUPPLY_PA, vmap.pack())
    assert u[0] > 5.0 > u[1] and u[2] == 5.0


# ------------------------------------------------------------------ the simulated bench


def test_characterizing_the_simulated_bench_predicts_held_out_points(tmp_path, capsys):
    sim = pytest.importorskip("control.rig.sim")
    if not hasattr(sim, "ValveBench"):
        pytest.skip("control.rig.sim has no ValveBench yet")
    out = tmp_path / "sim.json"
    assert run(["--rig", "sim", "--quick", "--seed", "3", "--no-progress", "--out",
                str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["converged"]
    assert summary["n_points"] > 40
    vmap = load_valve_map(out)
    # Held out: a second sweep of the same simulated valves at other voltages.
    clock = SimClock()
    bench = sim.ValveBench(clock, config=None, seed=3)
    bench.configure()
    bench.activate()
    held = sweep_valve_bench(
        bench, clock,
        SweepConfig(offsets_v=midpoints(SweepConfig.quick().offsets_v), window_s=0.2,
                    settle_min_s=0.05, timeout_s=3.0, p_rate_tol_pa_s=3000.0,
                    flow_rate_tol_slpm_s=6.0),
        progress=False,
    )
    assert len(held.points) >= 20
    assert rms_voltage_error(vmap, held.points, min_dp_pa=20e3) < 0.15


class LosingBench(StandInBench):
    """A stand-in bench that stops answering after a number of readings."""

    def __init__(self, clock: SimClock, reads_before_loss: int) -> None:
        super().__init__(clock)
        self.left = reads_before_loss

    def read(self) -> Reading:
        self.left -= 1
        if self.left < 0:
            self._state = RigState.LOST
            raise RigLostError("stand-in bench went silent")
        return super().read()

    def deactivate(self) -> None:
        if self._state is RigState.LOST:
            raise RuntimeError("deactivate() on a lost rig")
        super().deactivate()


def test_a_lost_rig_ends_in_the_safe_state_with_exit_code_1(tmp_path, capsys, monkeypatch):
    import control.rig.characterize as characterize

    clock = SimClock()
    bench = LosingBench(clock, reads_before_loss=500)
    monkeypatch.setattr(characterize, "_open_rig", lambda spec, seed: (bench, clock))
    out = tmp_path / "m.json"
    assert run(["--rig", "sim", "--quick", "--no-progress", "--out", str(out)]) == 1
    assert "rig failure" in capsys.readouterr().err
    assert np.all(bench.u == 0.0)  # vented
    assert bench.state is RigState.UNCONFIGURED
    assert not out.exists()
