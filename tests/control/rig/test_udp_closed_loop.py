"""The real-rig path end to end: the runtime drives ``UdpRig`` against ``pneuwrex
rig-emulator`` running in another process, on the wall clock, over 127.0.0.1.

Two things are shown here:

- a closed-loop force sine on the cylinder bench through UdpRig tracks like the same
  run (same seed, same task) on the in-process ``CylinderBench`` on the simulated clock;
- the valve sweep of ``control.rig.characterize`` over UDP gives a map that predicts
  held-out steady states of the in-process valve bench.

Both runs are on real sockets and a wall clock, so nothing here is bit-for-bit: the
comparisons have tolerances, stated with the reasons next to them. They are wide
enough for a loaded two-core machine (late ticks, an occasional stall) and narrow
enough that a broken wire path fails: commands that never reach the valves leave the
force flat, and late or frozen readings either lose the rig (the runtime trips) or add
a lag that the phase check sees.

The driver is built with longer silence limits than its defaults (``lost_after_s``,
``max_age_s``, ``watchdog_s``): a process stall on a loaded machine is not what these
tests are about (``test_emulator.py`` tests the limits themselves), and see the note
at :func:`lenient_rig` on ``max_age_s``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from control.clock import SimClock, WallClock
from control.compose import build_runtime, build_sim_runtime
from control.laws.valve import map_from_points, rms_voltage_error
from control.rig.characterize import MIN_DP_KPA_DEFAULT, SweepConfig, sweep_valve_bench
from control.rig.udp import UdpRig
from control.runtime.api import Mode, TaskSpec

sim = pytest.importorskip("control.rig.sim")

REPO = Path(__file__).resolve().parents[3]

#: The force sine of the comparison: 2 Hz, 50 N peak to peak (the paper's Fig. 13 range).
F_HZ = 2.0
AMPLITUDE_N = 25.0
#: Task length and the start-up transient left out of the metrics, s.
RUN_S = 2.5
SKIP_S = 0.5


@contextlib.contextmanager
def emulator_process(bench: str, seed: int = 0, timeout_s: float = 60.0) -> Iterator[int]:
    """``pneuwrex rig-emulator --bench BENCH`` in a subprocess; yields its UDP port.

    ``--realtime`` asks for a real-time priority (granted when the test runs as root or
    with CAP_SYS_NICE, else it runs as usual); ``--duration`` bounds the process even if
    this test dies without killing it.
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "control.cli", "rig-emulator", "--port", "0", "--bench",
         bench, "--seed", str(seed), "--realtime", "--spin-us", "100", "--duration", "120"],
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        assert ready, f"rig-emulator did not start within {timeout_s:g} s"
        line = proc.stdout.readline()
        assert line.startswith("rig-emulator listening on 127.0.0.1:"), line
        yield int(line.split(":")[1].split()[0])
    finally:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
        proc.stdout.close()
        proc.stderr.close()


class AgeRecordingRig(UdpRig):
    """A UdpRig that notes, at every ``read``, how old the reading it returns is.

    The age is the driver's clock minus the reading's bridge timestamp. In general the
    two clocks need not agree (docs/rig-protocol.md, 2.3), but here both ends are
    processes on one machine timing with ``time.perf_counter`` (CLOCK_MONOTONIC, one
    clock for the whole system), so the difference is the reading's true age.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ages_s: list[float] = []

    def read(self):
        r = super().read()
        self.ages_s.append(self.clock.now() - r.t_s)
        return r


def lenient_rig(port: int, clock: WallClock, cls: type[UdpRig] = UdpRig) -> UdpRig:
    """A configured driver with silence limits a loaded machine cannot trip by accident.

    ``max_age_s`` is raised too: the driver takes its arrival time before it drains the
    socket, so a host preempted between the two sees a reading "from the future", its
    delay floor drops by the length of the stall and later readings look too old (the
    report of this test's author has the details and the fix in ``udp.py``).
    """
    rig = cls("127.0.0.1", port, clock=clock, lost_after_s=0.25, max_age_s=0.25,
                 watchdog_s=0.5, handshake_timeout_s=10.0)
    rig.configure()
    return rig


def sine_fit(t_s: np.ndarray, y: np.ndarray, f_hz: float) -> complex:
    """Least-squares phasor of ``y`` at ``f_hz`` (with an offset): ``a sin + b cos`` as
    ``a + j b``."""
    w = 2.0 * np.pi * f_hz
    X = np.column_stack([np.sin(w * t_s), np.cos(w * t_s), np.ones_like(t_s)])
    c = np.linalg.lstsq(X, y, rcond=None)[0]
    return complex(c[0], c[1])


def force_metrics(tel: dict[str, np.ndarray], t0_s: float) -> dict[str, float]:
    """Amplitude ratio, phase lag (deg) and RMS error (N) of the measured cylinder force
    against the desired one, after the start-up transient."""
    t = tel["t_s"] - t0_s
    keep = t > SKIP_S
    t, f_des, f_meas = t[keep], tel["f_des"][keep, 0], tel["f_meas"][keep, 0]
    z_des, z_meas = sine_fit(t, f_des, F_HZ), sine_fit(t, f_meas, F_HZ)
    return {
        "n": float(t.shape[0]),
        "span_s": float(t[-1] - t[0]) if t.shape[0] else 0.0,
        "amp_des_n": abs(z_des),
        "amplitude_ratio": abs(z_meas) / abs(z_des),
        "lag_deg": float(np.degrees(np.angle(z_des / z_meas))),
        "rms_error_n": float(np.sqrt(np.mean((f_meas - f_des) ** 2))),
    }


def relax_timing(runtime) -> None:
    """The supervisor's loop-overrun rule off, and its stale-reading rule as lenient as
    the driver's silence limit (250 ticks, 0.25 s): the wall clock of a loaded machine
    runs late ticks in bursts and can starve the emulator's process for tens of
    milliseconds (20 stale ticks tripped here at a load average above 4), which is the
    machine's doing, not the wire's. Every other rule (rig lost, sensor checks, force
    and pressure limits) stays as it is."""
    sup = runtime.supervisor
    sup.limits = dataclasses.replace(sup.limits, max_lateness_s=1.0, overrun_burst=10**9,
                                     stale_ticks=250)


SPEC = TaskSpec("force_sine", {"force_amplitude_n": AMPLITUDE_N, "frequency_hz": F_HZ})


def run_in_process(seed: int = 0) -> dict[str, float]:
    clock = SimClock()
    runtime, _bench = build_sim_runtime(seed=seed, clock=clock, kind="cylinder")
    try:
        runtime.run_for(0.2)
        while not runtime.zeroing.done:  # the transducers are zeroed first
            runtime.tick()
        t0 = clock.now()
        runtime.start_task(SPEC)
        runtime.run_for(RUN_S)
        assert runtime.mode is Mode.ACTIVE and runtime.last_trip is None
        return force_metrics(runtime.telemetry_since(t0), t0)
    finally:
        runtime.close()


def run_over_udp(port: int) -> tuple[dict[str, float], UdpRig, object]:
    clock = WallClock(spin_s=0.0003)
    rig = lenient_rig(port, clock, AgeRecordingRig)
    assert rig.info.kind == "cylinder"
    runtime = build_runtime(rig, clock)  # params for the kind CONFIG reported
    relax_timing(runtime)
    try:
        runtime.start()
        # the transducers are zeroed over the wire, as on a real rig, before the task
        assert runtime.wait_for(lambda: runtime.loop_stats().ticks > 100
                                and runtime.zeroing.done, 10.0)
        assert runtime.zeroing.state.value == "done"
        t0 = clock.now()
        runtime.start_task(SPEC)
        # Bounded: the task has no end of its own; stop at RUN_S of the loop's time.
        t_end = time.monotonic() + RUN_S + 10.0
        while time.monotonic() < t_end and clock.now() - t0 < RUN_S + 0.01:
            time.sleep(0.02)
        trips = [e for e in runtime.events_since(0) if e.kind == "trip"]
        assert not trips, trips
        assert runtime.mode is Mode.ACTIVE
        ticks = runtime.loop_stats().ticks
        return force_metrics(runtime.telemetry_since(t0), t0), rig, ticks
    finally:
        runtime.close()


def test_force_sine_through_udp_tracks_like_the_in_process_bench():
    ref = run_in_process(seed=0)
    with emulator_process("cylinder", seed=0) as port:
        udp, rig, ticks = run_over_udp(port)
    # The desired force is the same sine in both runs (a check of the comparison itself).
    assert ref["amp_des_n"] == pytest.approx(AMPLITUDE_N, rel=1e-6)
    assert udp["amp_des_n"] == pytest.approx(AMPLITUDE_N, rel=1e-3)
    # Enough of the run to fit: the loop skips ticks after a stall but must have run
    # most of the 2 s window (one full sine period at the very least).
    assert udp["span_s"] > RUN_S - SKIP_S - 0.1
    assert udp["n"] > 0.5 * ref["n"]
    # The wire path was exercised: readings kept arriving and none went missing.
    st = rig.stats
    assert st.returned_new > 0.5 * ticks
    assert st.lost <= 0.01 * st.readings
    assert st.corrupt == 0 and st.wrong_version == 0
    # ... and they were fresh: the reading the controller used was typically under
    # 3 ms old (one bridge period, the loopback and the wait for the next tick come to
    # about 1 ms; a reading handed on again while nothing new came in ages by a tick).
    # A path that queues readings or hands on old ones fails here even when the loop,
    # which closes on what it is given, still tracks.
    assert np.median(rig.ages_s) < 0.003
    # Tracking. The wire adds up to one bridge sample period plus the loopback (about
    # 1.2 ms, 0.9 deg at 2 Hz) to the actuation delay, and a loaded wall clock adds late
    # ticks. Measured: the UDP runs came within 0.01 of the in-process amplitude ratio,
    # within 1 deg of its phase and within 0.2 N of its RMS error (docs/rig-protocol.md,
    # section 9). The tolerances allow about five times that; commands that are not
    # applied leave an amplitude ratio near 0.
    assert udp["amplitude_ratio"] == pytest.approx(ref["amplitude_ratio"], abs=0.05)
    assert abs(udp["lag_deg"] - ref["lag_deg"]) < 5.0
    assert udp["rms_error_n"] < 1.5 * ref["rms_error_n"]
    # And both track at all (the paper's Fig. 13 bounds), so the comparison is not
    # between two equally broken runs.
    for m in (ref, udp):
        assert 0.8 <= m["amplitude_ratio"] <= 1.2
        assert m["lag_deg"] <= 45.0


def midpoints(offsets: tuple[float, ...]) -> tuple[float, ...]:
    """Voltage offsets halfway (geometrically) between the sweep's, for held-out points."""
    a = np.asarray(offsets)
    return tuple(np.round(np.sqrt(a[:-1] * a[1:]), 4))


def test_valve_sweep_over_udp_gives_a_map_that_predicts_held_out_points():
    # The quick sweep's settings on five of its seven offsets (25 steps instead of 49),
    # so the wall-clock sweep fits this file's time budget.
    quick = SweepConfig.quick()
    cfg = dataclasses.replace(quick, offsets_v=tuple(np.round(np.geomspace(0.3, 5.0, 5), 4)))
    with emulator_process("valve", seed=0) as port:
        clock = WallClock(spin_s=0.0003)
        rig = lenient_rig(port, clock)
        assert rig.info.kind == "valve_bench"
        try:
            rig.activate()
            sweep = sweep_valve_bench(rig, clock, cfg, progress=False)
        finally:
            rig.close()
    # The same sweep of the same simulated valves (seed 0) in process, on the simulated
    # clock: steps that never settle or saturate the flow sensor are the plant's, so
    # the UDP sweep should drop about as many (one step either way for wall-clock noise
    # in the steadiness test).
    s_clock = SimClock()
    bench = sim.ValveBench(s_clock, config=None, seed=0)
    bench.configure()
    bench.activate()
    ref = sweep_valve_bench(bench, s_clock, cfg, progress=False)
    assert sweep.n_steps == ref.n_steps == 25
    assert abs(sweep.n_timeout - ref.n_timeout) <= 1
    assert abs(sweep.n_saturated - ref.n_saturated) <= 1
    assert len(sweep.points) >= len(ref.points) - 4
    assert rig.stats.lost <= 0.01 * rig.stats.readings
    min_dp_pa = MIN_DP_KPA_DEFAULT * 1e3
    vmap, report = map_from_points(sweep.points, min_dp_pa=min_dp_pa)
    # The wall clock makes the sweep's points differ from run to run: once, in CI on a
    # loaded machine, the alternating fit of one direction ran to its iteration cap
    # without meeting its 1e-7 step tolerance (it converges in about 20 iterations
    # here). Its residual is asserted instead (0.05 and 0.001 V measured), and what the
    # map is for is checked next, on held-out points.
    assert report["in"]["rms_v"] < 0.1 and report["out"]["rms_v"] < 0.1
    # Held out: the in-process bench swept at the voltages halfway between the quick
    # sweep's (the held-out set of tests/control/rig/test_characterize.py, which holds
    # the in-process map to 0.15 V; the same bound here). The map fitted from the
    # in-process sweep with these settings is the reference: the wire should add next
    # to nothing to its error (it measured 0.07 V).
    held = sweep_valve_bench(
        bench, s_clock, dataclasses.replace(quick, offsets_v=midpoints(quick.offsets_v)),
        progress=False,
    )
    assert len(held.points) >= 20
    ref_map, _ = map_from_points(ref.points, min_dp_pa=min_dp_pa)
    err_udp = rms_voltage_error(vmap, held.points, min_dp_pa)
    err_ref = rms_voltage_error(ref_map, held.points, min_dp_pa)
    assert err_udp < 0.15
    assert abs(err_udp - err_ref) < 0.05
